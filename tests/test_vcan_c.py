"""The C controller `boomctl-c` (make lib: firmware/c/platform/linux) against the SIL plant on vcan0.

The same two processes and pass criteria as tests/test_two_process.py's vcan case, with the Python
controller swapped for the C one: `boom-sim serve` (plant + emulators) on vcan0 with the IMU on a pty, and
`boomctl-c run --arm` (SocketCAN raw sockets, the termios port, the whole C application) for RUN_S, stopped
with SIGTERM. Plus a fault: a calibration image cut short is refused with its reason, and the controller
never leaves STANDBY (the valve never enabled). Runs where vcan0 exists (make test-vcan: inside UML).
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time

import pytest
from conftest import VCAN_RT
from test_two_process import LOOSE, RUN_S, _check, _last_json, _stop, _wait_link, procs  # noqa: F401

from firmware import calimage
from firmware.calibration import save
from sim_target.params import load_plant, nominal_calibration

pytestmark = [pytest.mark.vcan]
PY = sys.executable
VCAN = "interface=socketcan,channel=vcan0"


@pytest.fixture(scope="module")
def boomctl_c(tmp_path_factory) -> str:
    from host_tools.dev import build_lib
    out = str(tmp_path_factory.mktemp("lib"))
    assert build_lib.main(["--out", out, "--host-only"]) == 0
    exe = os.path.join(out, "host", "boomctl-c")
    assert os.access(exe, os.X_OK)
    return exe


def _plant(start, link: str, rt: int):
    plant = start([PY, "-m", "host_tools.sim.cli", "serve", "--can", VCAN, "--scenario", "lab", "--seed", "1",
                   "--excitation", "none",  # a parked machine: the test stroke at ARM (test_two_process says why)
                   "--pty-link", link, "--valve-timeout-ms", "200", "--spin-us", "0", "--rt-priority", str(rt)])
    _wait_link(link, plant)
    return plant


def _finish(ctl, plant, link: str) -> tuple[dict, dict, str]:
    assert ctl.poll() is None, f"boomctl-c exited early (rc {ctl.returncode}):\n{ctl.communicate()}"
    ctl.send_signal(signal.SIGTERM)
    c_out, c_err = ctl.communicate(timeout=30)
    assert ctl.returncode == 0, f"boomctl-c rc {ctl.returncode}:\n{c_out}\n{c_err[-3000:]}"
    time.sleep(0.5)  # longer than the valve timeout: a missing safe-state command would show as a timeout
    plant.send_signal(signal.SIGINT)
    p_out, p_err = plant.communicate(timeout=30)
    assert plant.returncode == 0, f"boom-sim serve rc {plant.returncode}:\n{p_out}\n{p_err[-3000:]}"
    assert not os.path.lexists(link)
    return _last_json(c_out), _last_json(p_out), c_err + p_err


def test_boomctl_c_closed_loop_on_vcan(procs, tmp_path, boomctl_c):  # noqa: F811
    cal = nominal_calibration(load_plant("lab").nominal)
    cal.update(LOOSE)
    toml = tmp_path / "cal.toml"
    save(toml, cal, comment="lab nominal set, loose timing for the two-process test",
         machine=load_plant("lab").machine)  # named: an unnamed calibration is refused once NODE_INFO came
    # exported before the plant starts: the plant runs SCHED_FIFO on the guest's one CPU, and a converter
    # at the default priority (boomctl-c runs `python -m firmware.calimage` for a TOML) would crawl behind it
    cal_path = tmp_path / "cal.bin"
    assert calimage.main([str(toml), "--out", str(cal_path)]) == 0
    link = str(tmp_path / "imu")
    stats_path = tmp_path / "ctl.json"
    plant = _plant(procs, link, VCAN_RT)
    ctl = procs([boomctl_c, "run", "--can", VCAN, "--serial", link, "--law", "nrcdc", "--calibration",
                 str(cal_path), "--scenario", "lab", "--arm", "--stats-json", str(stats_path), "--spin-us", "0",
                 "--rt-priority", str(VCAN_RT)])
    try:
        ctl.wait(RUN_S)
    except Exception:
        pass
    doc, p_doc, log = _finish(ctl, plant, link)
    assert json.loads(stats_path.read_text()) == doc
    assert doc["controller"] == "boomctl-c" and doc["calibration"] == "OK"
    want = f"fifo:{VCAN_RT}" if VCAN_RT else "default"
    assert doc["sched"] == p_doc["sched"] == want
    assert doc["loop"]["ticks"] > 1000  # (inside UML most ticks start late: overruns, the watchdog rarely kicked)
    _check(doc, p_doc, log)


def test_boomctl_c_refuses_a_cut_image_and_stays_out_of_active(procs, tmp_path, boomctl_c):  # noqa: F811
    cal = nominal_calibration(load_plant("lab").nominal)
    cal.update(LOOSE)
    img = bytearray(calimage.to_image(cal, machine="lab"))
    img = img[:-40] + bytes(40)  # the last octets never written
    img_path = tmp_path / "cal.bin"
    img_path.write_bytes(bytes(img))
    link = str(tmp_path / "imu")
    plant = _plant(procs, link, 0)
    ctl = procs([boomctl_c, "run", "--can", VCAN, "--serial", link, "--calibration", str(img_path), "--arm",
                 "--spin-us", "0"])
    time.sleep(3.0)
    doc, p_doc, log = _finish(ctl, plant, link)
    assert doc["calibration"] == "CRC", doc
    assert "calibration refused" in log and "CRC" in log
    # the --arm terminal never presses while a fault is red (PARAMS_INVALID): STANDBY throughout
    assert not doc["went_active"] and doc["arm_requests"] == 0 and "ACTIVE" not in doc["modes_ms"]
    assert doc["faults_at_end"] & (1 << 16)  # PARAMS_INVALID
    assert p_doc["valve"]["enabled_ms"] == 0
    assert doc["hal"]["ionode"]["ok"] > 500  # it ran: the sensors' frames came through its drivers
