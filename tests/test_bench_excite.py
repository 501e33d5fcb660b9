"""boom-bench excite (issue 7): nothing moves without --arm; Ctrl-C mid-run leaves the valve safe and a
readable, replayable log; a completed SIL run is recorded and replays bit-for-bit."""

from __future__ import annotations

import dataclasses
import os
import signal

import can
import pytest

from firmware import seamlog
from host_tools.bench import excite_cli as B
from host_tools.bench import sil_ident
from host_tools.bench.cli import main
from host_tools.bench.replay import replay


def test_without_arm_nothing_runs(tmp_path, capsys):
    d = tmp_path / "log"
    assert main(["excite", "--sil", "lab", "--log-dir", str(d), "--duration", "5"]) == 2
    out = capsys.readouterr()
    assert "excite on SIL lab" in out.out and "--arm" in out.err
    assert not d.exists()


def test_invalid_plan_named(tmp_path, capsys):
    assert main(["excite", "--sil", "lab", "--arm", "--amplitude", "50", "--log-dir", str(tmp_path)]) == 2
    assert "amplitude_v" in capsys.readouterr().err


def test_ctrl_c_mid_excitation_leaves_valve_safe_and_log_readable(tmp_path):
    plan = dataclasses.replace(sil_ident.default_plan("lab", 1, duration_s=6.0), settle_s=0.5)
    d = str(tmp_path / "run")
    fired = []

    def progress(frac):  # a real SIGINT through the real handler, part-way through the excitation
        if frac > 0.3 and not fired:
            fired.append(frac)
            signal.raise_signal(signal.SIGINT)

    s = B.run_sil("lab", plan, d, seed=1, progress=progress)
    assert fired and not s["completed"] and "Ctrl-C" in s["reason"]
    assert s["valve_enable"] is False and s["valve_u_v"] == 0.0  # the valve emulator saw neutral + disabled
    log = seamlog.read(os.path.join(d, "seam.bin"))
    ops = [e["op"] for k, e in log.items if k == "event"]
    assert ops == ["set_excitation", "arm", "disarm"]
    arr = log.arrays()
    assert arr["enable"].max() == 1 and arr["enable"][-20:].max() == 0 and (arr["u_v"][-20:] == 0).all()
    assert replay(log)["exact"]
    from hal import protocol as P
    cmds = [dict(zip(P.VALVE_CMD.names, P.VALVE_CMD.decode(bytes(m.data))))
            for m in can.LogReader(os.path.join(d, "can.log")) if m.arbitration_id == P.VALVE_CMD.frame_id]
    assert any(c["Enable"] for c in cmds)
    assert not any(c["Enable"] or c["SpoolSetpoint"] for c in cmds[-10:])  # the last commands on the wire


def test_completed_run_replays_exactly(tmp_path):
    plan = dataclasses.replace(sil_ident.default_plan("field", 2, duration_s=3.0), settle_s=0.5, kind="chirp",
                               f0_hz=0.5, f1_hz=3.0)
    d = str(tmp_path / "run")
    s = B.run_sil("field", plan, d, seed=2)
    assert s["completed"], s
    log = seamlog.read(os.path.join(d, "seam.bin"))
    arr = log.arrays()
    assert abs(arr["u_v"]).max() > 0.5 * plan.amplitude_v
    r = replay(log)
    assert r["exact"], r["first_mismatches"]


@pytest.mark.parametrize("fmt", ["asc", "blf"])
def test_can_log_format_is_chosen_and_decodes(fmt, tmp_path, capsys):
    from host_tools.bench.cli import decode_file
    d = tmp_path / "run"
    assert main(["excite", "--sil", "lab", "--arm", "--duration", "1.5", "--log-dir", str(d), "--can-format", fmt,
                 "--json", str(tmp_path / "s.json")]) == 0
    path = d / f"can.{fmt}"
    assert path.exists() and not (d / "can.log").exists()
    stats = decode_file(str(path))["stats"]
    assert stats["decoded"] > 1000 and stats["unknown"] == 0, stats
