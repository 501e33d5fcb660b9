"""The campaign runner's distributed promises (issue 27), on tiny real cells (2 s lab lockstep runs):
a run SIGKILLed half-way (the runner and its workers: the process group) resumes to the uninterrupted
run's table; a LocalCluster run and a run on a separately started `dask scheduler` + `dask worker` give
identical tables. About a minute and a half here: `make campaign-proof` runs them (CI), not make test."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from host_tools.sim import campaign as C

pytestmark = [pytest.mark.slow, pytest.mark.skipif(
    not os.environ.get("OPENBOOM_CAMPAIGN_PROOF"), reason="make campaign-proof runs these (about 1.5 min)")]

BIN = Path(sys.executable).parent
SPEC = """kind = "compare"
[fixed]
scenario = "lab"
duration_s = 3.0  # 2 s: the window (1-2 s) ends before the laws part (every cell the same Me since the test stroke)
[axes]
law = ["nrcdc", "flc"]
seed = [1, 2]
[figures]
keep = ["Me_deg", "sat_pct", "verdict", "active_ticks"]
[run]
batch = 1
"""


def _rows(d) -> list[dict]:
    t = C.load_table(d)
    return [{k: v for k, v in r.items() if k not in C.WALL_CLOCK} for r in t.to_pylist()]


def _campaign(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([str(BIN / "boom-sim"), "campaign", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, **kw)


@pytest.fixture(scope="module")
def spec(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("spec") / "tiny.toml"
    p.write_text(SPEC, encoding="utf-8")
    return p


@pytest.fixture(scope="module")
def reference(spec, tmp_path_factory) -> list[dict]:
    d = tmp_path_factory.mktemp("ref") / "out"
    p = _campaign(str(spec), "--out", str(d), "--workers", "2")
    out, _ = p.communicate(timeout=600)
    assert p.returncode == 0, out
    rows = _rows(d)
    assert [r["cell"] for r in rows] == list(range(4))
    assert all(r["status"] == "ok" and r["active_ticks"] > 0 for r in rows), rows  # the cells ran
    assert len({r["Me_deg"] for r in rows}) == 4
    return rows


def test_sigkill_half_way_then_resume_equals_uninterrupted(spec, reference, tmp_path):
    d = tmp_path / "out"
    p = _campaign(str(spec), "--out", str(d), "--workers", "1", start_new_session=True)
    deadline = time.monotonic() + 400
    listed = 0
    while time.monotonic() < deadline and p.poll() is None:
        if (d / C.MANIFEST).exists():
            listed = sum(len(x["cell_ids"]) for x in json.loads((d / C.MANIFEST).read_text())["parts"])
            if listed >= 2:
                break
        time.sleep(0.2)
    assert p.poll() is None, "the run ended before it could be killed"
    os.killpg(p.pid, signal.SIGKILL)  # the runner, its scheduler and its workers
    p.wait(timeout=30)
    part = C.load_table(d)  # whatever was listed reads back whole
    assert 2 <= part.num_rows < 4
    assert _rows(d) == [r for r in reference if r["cell"] in set(part.column("cell").to_pylist())]
    q = _campaign(str(spec), "--out", str(d), "--resume", "--workers", "2")
    out, _ = q.communicate(timeout=600)
    assert q.returncode == 0, out
    assert "resuming" in out and f"{4 - part.num_rows} to run" in out
    assert _rows(d) == reference
    assert (d / C.RESULTS).exists()
    # a resume of a finished campaign runs nothing and changes nothing
    r = _campaign(str(spec), "--out", str(d), "--resume")
    out, _ = r.communicate(timeout=120)
    assert r.returncode == 0 and "(0 run now" in out, out
    assert _rows(d) == reference


def test_external_scheduler_and_workers_give_the_same_table(spec, reference, tmp_path):
    sf = tmp_path / "scheduler.json"
    sched = subprocess.Popen([str(BIN / "dask"), "scheduler", "--scheduler-file", str(sf), "--port", "0",
                              "--no-dashboard", "--host", "127.0.0.1"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    work = None
    try:
        deadline = time.monotonic() + 120
        while not sf.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        addr = json.loads(sf.read_text())["address"]
        work = subprocess.Popen([str(BIN / "dask"), "worker", addr, "--nthreads", "1", "--nworkers", "2",
                                 "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True)
        d = tmp_path / "out"
        p = _campaign(str(spec), "--out", str(d), "--scheduler", addr)
        out, _ = p.communicate(timeout=600)
        assert p.returncode == 0, out
        assert addr in out or "worker(s)" in out
        assert _rows(d) == reference
    finally:
        for proc in (work, sched):
            if proc is not None:
                os.killpg(proc.pid, signal.SIGTERM)
                try:
                    proc.wait(timeout=30)
                except subprocess.TimeoutExpired:
                    os.killpg(proc.pid, signal.SIGKILL)
