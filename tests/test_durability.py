"""Durable files: a SIGKILLed controller leaves logs that decode up to its last second; calibration files
are versioned, written atomically, and a corrupt or mismatched one is a clear error that refuses ACTIVE.

The kill test runs the real two-process setup (`boom-sim serve` + `boomctl run --log DIR` over
python-can-remote on 127.0.0.1) and kills the controller with SIGKILL, so no Python cleanup runs: what is on
disk is what the recorder flushed on its own (at least once a second of controller time).
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time

import pytest

from firmware import calibration as cal_mod
from firmware import seamlog
from firmware.calibration import CalibrationError
from firmware.core import Core
from firmware.params import defaults
from firmware.records import Mode
from hal.logdir import SEAM_NAME
from host_tools.bench.cli import decode_can_log, decode_sbg_file
from sim_target.params import load_plant, nominal_calibration

PY = sys.executable
KILL_AT_S = 4.0  # controller time at which the kill happens (from its own status line)

sys.path.insert(0, os.path.dirname(__file__))
from conftest import VCAN_RT  # noqa: E402
from test_two_process import LOOSE, _free_port, _wait_line, _wait_link, _wait_port, procs  # noqa: E402,F401


class _Lines:
    """Collect a pipe's lines in a thread (so the child never blocks on a full pipe)."""

    def __init__(self, fh) -> None:
        self.lines: list[str] = []
        self.t = threading.Thread(target=self._run, args=(fh,), daemon=True)
        self.t.start()

    def _run(self, fh) -> None:
        for line in fh:
            self.lines.append(line)

    def last_time_s(self) -> float:
        for line in reversed(self.lines):
            m = re.match(r"\s*t=\s*([0-9.]+) s", line)
            if m:
                return float(m.group(1))
        return -1.0


@pytest.mark.sil
@pytest.mark.slow
def test_sigkill_leaves_logs_that_decode_to_the_last_second(procs, tmp_path):  # noqa: F811
    port = _free_port()
    # as test_two_process: as root the relay and both loops SCHED_FIFO, the IMU over loopback TCP (a busy box
    # otherwise starves the loops into OVERRUN before the arm, and the pty's kernel worker into IMU_STALE)
    rt = VCAN_RT
    import shutil
    chrt = ["chrt", "-f", str(max(1, rt - 1))] if rt and shutil.which("chrt") else []
    server = procs([*chrt, PY, "-m", "can_remote", "--interface", "virtual", "--channel", f"kill-{port}",
                    "-H", "127.0.0.1", "-p", str(port)])
    _wait_port(port, server)
    can_cfg = f"interface=remote,channel=ws://127.0.0.1:{port}/"
    cal = nominal_calibration(load_plant("lab").nominal)
    cal.update(LOOSE)
    cal_mod.save(tmp_path / "cal.toml", cal, machine=load_plant("lab").machine)  # unnamed: refused once NODE_INFO came
    link = str(tmp_path / "imu")
    plant = procs([PY, "-m", "host_tools.sim.cli", "serve", "--can", can_cfg, "--scenario", "lab", "--seed", "1",
                   "--excitation", "none",  # a parked machine: the test stroke at ARM (test_two_process says why)
                   "--pty-link", link, "--imu-tcp", "0", "--valve-timeout-ms", "200", "--spin-us", "0",
                   "--rt-priority", str(rt)])
    _wait_link(link, plant)
    imu_url = _wait_line(plant, "imu tcp: ")
    log = tmp_path / "log"
    ctl = procs([PY, "-m", "hal.boomctl", "run", "--can", can_cfg, "--serial", imu_url, "--calibration",
                 str(tmp_path / "cal.toml"), "--scenario", "lab", "--arm", "--spin-us", "0", "--log", str(log),
                 "--status", "--rt-priority", str(rt)])
    err = _Lines(ctl.stderr)
    end = time.monotonic() + 60
    while err.last_time_s() < KILL_AT_S and time.monotonic() < end:
        assert ctl.poll() is None, f"boomctl exited early: rc {ctl.returncode}\n{''.join(err.lines)[-3000:]}"
        time.sleep(0.02)
    t_seen = err.last_time_s()
    assert t_seen >= KILL_AT_S, "".join(err.lines)[-3000:]
    ctl.send_signal(signal.SIGKILL)
    ctl.wait(10)
    assert ctl.returncode == -signal.SIGKILL
    plant.send_signal(signal.SIGINT)
    plant.communicate(timeout=30)

    # seam log: parses, ends inside or at a record, and reaches the last flushed second
    s = seamlog.read(log / SEAM_NAME)
    ticks = s.ticks
    assert ticks, "no tick records survived"
    last_s = ticks[-1][0] * 1e-6
    assert last_s >= t_seen - 1.0 - 0.01, (last_s, t_seen)
    now = [t[0] for t in ticks]
    assert now == sorted(now) and len(set(now)) == len(now)
    modes = {t[seamlog.TICK_FIELDS.index("mode")] for t in ticks}
    assert int(Mode.ACTIVE) in modes  # a real run, not just start-up
    # CAN log (candump text): decodes with python-can's reader up to the same second
    frames = [rec for rec, kind in decode_can_log(str(log / "can.log")) if kind == "ok"]
    # (ts_us on the controller clock: the file holds wall-clock stamps, meta.json's can_clock maps them back)
    assert frames and t_seen - 1.0 - 0.01 <= frames[-1]["fields"]["ts_us"] * 1e-6 <= t_seen + 1.0
    assert {"VALVE_CMD", "CYL_POS", "VALVE_STATUS"} <= {f["name"] for f in frames}
    # raw IMU bytes: the sbgECom parser finds about 200 frames per second of the run up to there
    st: dict = {}
    sbg = decode_sbg_file(str(log / "imu.sbg"), st)
    assert len([f for f in sbg if f["name"] == "EKF_EULER"]) >= 150 * (t_seen - 1.0), st
    # meta.json was written atomically at start and says the run did not complete
    meta = json.loads((log / "meta.json").read_text())
    assert meta["complete"] is False and meta["source"] == "boomctl"
    assert abs(meta["can_clock"]["t0_unix_us"] * 1e-6 - meta["started_unix_s"]) < 30


# ---- calibration files ------------------------------------------------------------------------------

def _good(tmp_path):
    path = tmp_path / "cal.toml"
    cal_mod.save(path, defaults(), comment="test")
    return path


def test_calibration_round_trip_carries_schema_version(tmp_path):
    path = _good(tmp_path)
    text = path.read_text()
    assert 'schema = "openboom.calibration"' in text and "schema_version = 1" in text
    assert cal_mod.load(path) == defaults()
    assert [p for p in os.listdir(tmp_path) if p.startswith(".tmp-")] == []  # no temp file left


def test_calibration_save_is_atomic(tmp_path, monkeypatch):
    """A failure mid-write leaves the old file intact and no temporary behind (temp + os.replace)."""
    path = _good(tmp_path)
    before = path.read_bytes()
    p2 = dict(defaults(), k1=77.0)

    def boom(*a, **k):
        raise OSError("disk full (injected)")

    monkeypatch.setattr(os, "fsync", boom)
    with pytest.raises(OSError, match="disk full"):
        cal_mod.save(path, p2)
    assert path.read_bytes() == before
    assert [p for p in os.listdir(tmp_path) if p.startswith(".tmp-")] == []
    monkeypatch.undo()
    cal_mod.save(path, p2)
    assert cal_mod.load(path)["k1"] == 77.0


@pytest.mark.parametrize("mutate, words", [
    (lambda t: t[: len(t) // 2] + "\x00\x01garbage = [", "not valid TOML"),
    (lambda t: t.replace("schema_version = 1", "schema_version = 2"), "schema_version"),
    (lambda t: t.replace('schema = "openboom.calibration"', 'schema = "other.tool"'), "schema"),
    (lambda t: t.replace("schema_version = 1\n", ""), "schema_version"),
    (lambda t: t.replace("k1 = 35.0", "k1 = -3.0"), "k1"),
    (lambda t: t.replace("k1 = 35.0", 'k1 = "fast"'), "k1"),
    (lambda t: t.replace("[params]", "[parameters]"), "[params]"),
])
def test_corrupt_or_mismatched_calibration_is_a_clear_error(tmp_path, mutate, words):
    path = _good(tmp_path)
    path.write_text(mutate(path.read_text()))
    with pytest.raises(CalibrationError) as e:
        cal_mod.load(path)
    assert words in str(e.value) and str(path) in str(e.value)


def test_truncated_or_binary_calibration_is_a_clear_error(tmp_path):
    path = _good(tmp_path)
    data = path.read_bytes()
    path.write_bytes(data[:20])
    with pytest.raises(CalibrationError):
        cal_mod.load(path)
    path.write_bytes(b"\xff\xfe\x00binary")
    with pytest.raises(CalibrationError, match="UTF-8"):
        cal_mod.load(path)
    with pytest.raises(CalibrationError, match="cannot read"):
        cal_mod.load(tmp_path / "missing.toml")


def test_boomctl_refuses_to_start_on_a_corrupt_calibration(tmp_path):
    path = _good(tmp_path)
    path.write_text(path.read_text().replace("schema_version = 1", "schema_version = 9"))
    r = subprocess.run([PY, "-m", "hal.boomctl", "run", "--can", "interface=virtual,channel=x", "--serial",
                        "/dev/null", "--calibration", str(path), "--arm", "--duration", "1"],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert "schema_version" in r.stderr and str(path) in r.stderr


def test_firmware_refuses_active_on_invalid_parameters():
    """An out-of-range value that reaches the core (e.g. hand-edited dict) keeps defaults and refuses arming."""
    c = Core(dict(defaults(), k1=-1.0))
    assert c.param_error and "k1" in c.param_error
    for k in range(1, 40):
        inp = c.inputs
        d = 1e-6 * (k % 5)
        for name, v in (("stroke_m", 0.09 + d), ("p_a_pa", 3.5e6 + d), ("p_b_pa", 5e6 + d),
                        ("tip_left_m", 0.8 + d), ("tip_right_m", 0.8 + d), ("imu_roll_rad", d),
                        ("imu_rate_rad_s", d), ("valve_spool", 0.0)):
            getattr(inp, name).update(v, k * 1000)
        c.tick(k * 1000)
    assert not c.arm()
    assert "invalid parameters" in c.arm_reason() and c.mode != Mode.ACTIVE
