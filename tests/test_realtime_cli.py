"""`boomctl run` and `boom-sim serve` argument and error paths, a short in-process serve, and `make bench`'s JSON."""

from __future__ import annotations

import json
import os

import pytest

from hal import boomctl
from host_tools import bench, sim_cli


def test_boomctl_rejects_a_bad_bus_config(capsys):
    rc = boomctl.main(["run", "--can", "interface", "--serial", "/nonexistent/tty"])
    assert rc == 2
    assert "bad bus config token" in capsys.readouterr().err


def test_boomctl_rejects_a_missing_serial_port_and_closes_the_bus(capsys):
    rc = boomctl.main(["run", "--can", "interface=virtual,channel=boomctl-t", "--serial", "/nonexistent/tty"])
    assert rc == 2
    assert "cannot open serial port" in capsys.readouterr().err  # the leak fixture checks the bus closed


def test_boomctl_rejects_a_bad_calibration(tmp_path, capsys):
    cal = tmp_path / "cal.toml"
    cal.write_text('schema = "something else"\n')
    rc = boomctl.main(["run", "--can", "interface=virtual,channel=boomctl-t", "--serial", "/dev/null",
                       "--calibration", str(cal)])
    assert rc == 2
    assert capsys.readouterr().err.startswith("boomctl:")


def test_serve_runs_for_its_duration_and_cleans_up(tmp_path, capsys):
    link = str(tmp_path / "imu")
    rc = sim_cli.main(["serve", "--can", "interface=virtual,channel=serve-t", "--duration", "0.3",
                       "--pty-link", link, "--spin-us", "0"])
    assert rc == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert out[0].startswith("imu pty: /dev/")
    doc = json.loads(out[-1])
    assert doc["sim_s"] == 0.3 and doc["loop"]["ticks"] == 300
    assert doc["frames_sent"]["ionode"] > 100 and doc["sbg"]["frames"] > 50
    assert doc["valve"]["cmd_frames"] == 0 and not doc["valve"]["enable_at_end"]  # nobody commanded it
    assert not os.path.lexists(link)


def test_serve_rejects_a_bad_bus_config(capsys):
    assert sim_cli.main(["serve", "--can", "nonsense"]) == 2
    assert "bad bus config token" in capsys.readouterr().err


@pytest.mark.slow
def test_bench_writes_the_design_keys(tmp_path, capsys):
    path = tmp_path / "bench.json"
    assert bench.main(["--json", str(path), "--laws", "nrcdc", "--sil-seconds", "1"]) == 0
    doc = json.loads(path.read_text())
    assert set(doc["tick_us"]["nrcdc"]) == {"median", "p99", "max"}
    assert isinstance(doc["tick_alloc_bytes"]["nrcdc"], int)
    for k in ("hal_poll_us", "plant_realtime_factor", "sil_realtime_factor"):
        assert doc[k] > 0, k
    assert set(doc["missed"]) <= set(bench.TARGETS)
    assert "SIL realtime factor" in capsys.readouterr().out
