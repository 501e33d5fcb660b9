"""`make soak`, CI-short: the two-process setup in real time for 12 s, as a functional check (no timing
assertions: this shared box's lateness is reported, not judged)."""

from __future__ import annotations

import json

import pytest
from conftest import VCAN_RT

from host_tools.sim import soak


@pytest.mark.sil
@pytest.mark.slow
def test_soak_short_functional(tmp_path):
    # as root the loops run SCHED_FIFO (as test_two_process: the default scheduler on a busy box gave the
    # controller a fraction of its periods and the run went SAFE on OVERRUN)
    doc = soak.soak(12.0, str(tmp_path / "work"), sample_every_s=1.0, rt_priority=VCAN_RT)
    assert doc["exit"] == {"boomctl_rc": 0, "serve_rc": 0, "traceback": {"boomctl": False, "serve": False}}, doc
    lp = doc["loop"]
    assert lp["ticks"] > 5000 and lp["deadline_misses"] is not None and lp["max_late_us"] is not None
    assert sum(lp["late_hist_us"].values()) == lp["ticks"] and "p99_le_us" in lp
    assert doc["modes_ms"].get("ACTIVE", 0) > 5000 and "SAFE" not in doc["modes_ms"], (doc["modes_ms"],
                                                                                       doc["transitions"], lp)
    seq = [t["mode"] for t in doc["transitions"] if t["mode"] != "INIT"]  # INIT may end inside the first tick
    # the first ARM runs the supervised test stroke (TEST) before ACTIVE (issue 23)
    assert seq[:3] == ["STANDBY", "TEST", "ACTIVE"] and "SAFE" not in seq, doc["transitions"]
    assert doc["mode_at_end"] == "STANDBY"  # SIGTERM took the controller to its safe state
    for name in ("boomctl", "serve"):
        r = doc["rss_kb"][name]
        assert r["samples"] >= 5 and r["first_kb"] > 1000
    c = doc["counters"]
    assert c["hal"]["ionode"]["ok"] > 1000 and c["valve"]["cmd_frames"] > 1000 and c["valve"]["cmd_errors"] == 0
    json.dumps(doc)  # the report is JSON-serialisable
    assert "deadline misses" in soak.summary(doc)


def test_soak_cli_rejects_a_bad_duration(capsys):
    assert soak.main(["--duration", "0"]) == 2
    assert "positive" in capsys.readouterr().err
