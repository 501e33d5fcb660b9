"""Real kernel SocketCAN (vcan0): the listen-only monitor, CAN FD frames, and a bench excitation logged and
decoded. The two-process closed loop and the flooding node are in test_two_process.py.

These run where vcan0 exists: on a Linux box after `make vcan`, and here (a kernel without CAN) inside
user-mode Linux through `make test-vcan` (tools/uml/run-in-uml.sh), which CI runs on every submission.
Timing inside UML is about 10x worse in the tail than on the host, so the real-time parts use the relaxed
freshness timeouts of test_two_process.py (LOOSE), and its overrun allowance: overrun_max_cycles at 100, the
top of its range (firmware/params.py), where the production value is 2: inside UML the plant and the
controller share one CPU, so a tick that starts tens of periods late is expected there, and these tests are
about SocketCAN, not timing (`make bench` measures that). Both loops sleep rather than spin (--spin-us 0), and
tools/uml/run-in-uml.sh preloads a TSC clock (fastclock.c: a guest clock read is otherwise a trapped system
call), so the loops keep their period most of the time.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import can
import pytest
from conftest import VCAN_RT

from firmware.calibration import save
from firmware.records import Inputs, SampleStatus
from hal import protocol as P
from hal.bus import open_bus
from hal.hal import Hal
from sim_target.params import load_plant, nominal_calibration

pytestmark = [pytest.mark.vcan]
PY = sys.executable
VCAN = "interface=socketcan,channel=vcan0"


def _us_frame(codec, distance_m: float, counter: int) -> can.Message:
    v = [0] * len(codec.names)
    v[codec.index("Distance")] = distance_m
    v[codec.index("EchoStatus")] = P.ECHO_OK
    v[codec.index("Counter")] = counter
    return can.Message(arbitration_id=codec.frame_id, data=bytes(codec.encode(v)), is_extended_id=False)


def _drain(bus) -> list[can.Message]:
    out = []
    while (m := bus.recv(timeout=0.2)) is not None:
        out.append(m)
    return out


def test_monitor_is_listen_only_on_vcan(tmp_path):
    """Every frame a separate socket sees on vcan0 while `boom-bench monitor` runs is one this test sent."""
    listener = open_bus(VCAN)
    sender = open_bus(VCAN)
    out = tmp_path / "m.json"
    mon = subprocess.Popen([PY, "-m", "host_tools.bench.cli", "monitor", "--can", VCAN, "--once", "--duration", "3",
                            "--nominal-height", "1.0", "--json", str(out)],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    sent: list[tuple[int, bytes]] = []
    seen: list[tuple[int, bytes]] = []
    try:
        k = 0
        while mon.poll() is None and k < 3000:  # 50 Hz per tip, as the sensors send
            for codec, d in ((P.US_LEFT, 1.0 + 0.01 * (k % 10)), (P.US_RIGHT, 0.9)):
                m = _us_frame(codec, d, k % 16)
                sender.send(m)
                sent.append((m.arbitration_id, bytes(m.data)))
            k += 1
            time.sleep(0.02)
            while (m := listener.recv(timeout=0)) is not None:  # drain as we go: a socket buffer is finite
                seen.append((m.arbitration_id, bytes(m.data)))
        o, e = mon.communicate(timeout=60)
        assert mon.returncode == 0, o + e
        seen += [(m.arbitration_id, bytes(m.data)) for m in _drain(listener)]
    finally:
        if mon.poll() is None:
            mon.kill()
            mon.communicate()
        listener.shutdown()
        sender.shutdown()
    assert seen == sent, f"the monitor put {len(seen) - len(sent)} frame(s) on the bus"
    snap = json.loads(out.read_text())
    left = snap["tips"]["left"]
    assert left["n"] > 10 and 1.0 - 1e-3 <= left["distance_m"] <= 1.09 + 1e-3, left
    assert snap["tips"]["right"]["distance_m"] == pytest.approx(0.9, abs=1e-3)
    assert snap["per_frame"]["US_LEFT"]["bad_length"] == 0


@pytest.mark.parametrize("hal_fd", [False, True], ids=["classic-socket", "fd-socket"])
def test_can_fd_frames_are_refused_cleanly(hal_fd):
    """An FD frame with a known ID never reaches a driver: the kernel withholds it from a classic socket,
    and the HAL counts it as unknown on an FD-enabled one; the classic frames around it still count."""
    bus = open_bus(VCAN + (",fd=true" if hal_fd else ""))
    fd_sender = open_bus(VCAN + ",fd=true")
    inputs = Inputs()
    hal = Hal(bus, None, inputs)
    try:
        good = _us_frame(P.US_LEFT, 1.23, 1)
        fd = can.Message(arbitration_id=P.US_LEFT.frame_id, is_extended_id=False, is_fd=True, bitrate_switch=True,
                         data=bytes(_us_frame(P.US_LEFT, 0.42, 2).data) + bytes(60))
        fd_sender.send(good)
        fd_sender.send(fd)
        fd_sender.send(_us_frame(P.US_LEFT, 1.25, 3))
        time.sleep(0.2)
        n = 0
        for i in range(20):
            n += hal.poll(10_000 + 1000 * i)
        tip = inputs.tip_left_m
        assert tip.status == SampleStatus.OK and tip.value == pytest.approx(1.25, abs=1e-3)
        assert tip.count == 2, "the FD frame's 0.42 m reading must not have been taken"
        st = hal.stats.as_dict()
        assert n == (3 if hal_fd else 2), st
        assert st["unknown_ids"] == (1 if hal_fd else 0), st
    finally:
        bus.shutdown()
        fd_sender.shutdown()


def test_one_commander_on_socketcan():
    """SocketCAN's defaults (CAN_RAW_RECV_OWN_MSGS off, local loopback on): the controller's socket never reads
    back its own VALVE_CMD / CTRL_STATUS, while another socket on vcan0 reads them all; a VALVE_CMD from that
    other socket is foreign (FOREIGN_SENDER). A socket opened with receive_own_messages is refused."""
    from firmware.records import Telemetry, ValveCommand
    bus = open_bus(VCAN)
    other = open_bus(VCAN)
    inputs = Inputs()
    hal = Hal(bus, None, inputs)
    try:
        cmd, tm = ValveCommand(), Telemetry()
        for k in range(50):
            hal.poll(k * 2000)
            hal.send(cmd, tm, k * 2000)
            time.sleep(0.002)
        time.sleep(0.2)
        for k in range(20):
            hal.poll(100_000 + k * 1000)
        assert hal.foreign == 0 and not inputs.link.foreign_sender, hal.counters()
        seen = [m.arbitration_id for m in _drain(other)]
        assert seen.count(P.VALVE_CMD.frame_id) >= 45 and P.CTRL_STATUS.frame_id in seen
        other.send(can.Message(arbitration_id=P.VALVE_CMD.frame_id, is_extended_id=False, data=bytes(8)))
        time.sleep(0.2)
        for k in range(20):
            hal.poll(200_000 + k * 1000)
        assert hal.foreign == 1 and inputs.link.foreign_sender and inputs.link.foreign_frames == 1
    finally:
        bus.shutdown()
        other.shutdown()
    loop = open_bus(VCAN + ",receive_own_messages=True")
    try:
        with pytest.raises(ValueError, match="receive_own_messages"):
            Hal(loop, None, Inputs())
    finally:
        loop.shutdown()


LOOSE = {"timeout_stroke_us": 200_000.0, "timeout_pressure_us": 200_000.0, "timeout_imu_us": 250_000.0,
         "timeout_valve_us": 300_000.0, "timeout_tip_us": 1_000_000.0, "overrun_max_cycles": 100.0,
         "stuck_window_us": 500_000.0, "plaus_window_us": 300_000.0,
         "mon_window_us": 300_000.0, "track_window_us": 1_000_000.0, "track_err_max_rad": 0.2, "mon_spool_tol": 0.8, "late_tick_us": 20_000.0, "late_share_max": 0.2}


@pytest.mark.sil
@pytest.mark.slow
def test_excite_on_vcan_logs_and_decodes(tmp_path):
    """`boom-bench excite` against `boom-sim serve` on vcan0, with --log-dir; `decode` reads the CAN log back."""
    cal = nominal_calibration(load_plant("lab").nominal)
    cal.update(LOOSE)
    cal_path = tmp_path / "cal.toml"
    save(cal_path, cal, comment="lab nominal set, loose timing for vcan inside UML",
         machine=load_plant("lab").machine)  # named: an unnamed calibration is refused once NODE_INFO came
    link = str(tmp_path / "imu")
    # the IMU over loopback TCP: in UML the pty's kernel worker (ordinary priority) waits behind the two
    # SCHED_FIFO loops on the guest's one CPU and the pty overflowed (test_two_process says more)
    # the machine parked (--excitation none), as in test_two_process: the first ARM's test stroke judges the
    # valve against a still boom, not one swinging with the lab roll at whatever phase the start-up met
    plant = subprocess.Popen([PY, "-m", "host_tools.sim.cli", "serve", "--can", VCAN, "--scenario", "lab",
                              "--excitation", "none",
                              "--seed", "1", "--pty-link", link, "--imu-tcp", "0", "--valve-timeout-ms", "200",
                              "--spin-us", "0", "--rt-priority", str(VCAN_RT)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        end = time.monotonic() + 60
        import os
        while not os.path.islink(link):
            assert plant.poll() is None and time.monotonic() < end, "serve did not start"
            time.sleep(0.05)
        imu_url = ""
        while not imu_url:
            line = plant.stdout.readline()
            assert line, f"serve ended before its IMU TCP line: {plant.communicate()}"
            if line.startswith("imu tcp: "):
                imu_url = line.split(": ", 1)[1].strip()
        logd = tmp_path / "log"
        ex = subprocess.run([PY, "-m", "host_tools.bench.cli", "excite", "--can", VCAN, "--serial", imu_url, "--arm",
                             "--calibration", str(cal_path), "--duration", "2", "--log-dir", str(logd),
                             "--spin-us", "0", "--rt-priority", str(VCAN_RT)],
                            capture_output=True, text=True, timeout=180)
        assert ex.returncode == 0, ex.stdout[-2000:] + ex.stderr[-2000:]
        want = f"fifo:{VCAN_RT}" if VCAN_RT else "default"
        assert json.loads(ex.stdout.strip().splitlines()[-1])["sched"] == want, ex.stdout[-2000:]
    finally:
        plant.send_signal(signal.SIGINT)
        try:
            plant.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            plant.kill()
            plant.communicate()
    logs = sorted(p for p in logd.iterdir() if p.name.startswith("can."))
    assert logs, list(logd.iterdir())
    dec = subprocess.run([PY, "-m", "host_tools.bench.cli", "decode", str(logs[0]), "--json", str(tmp_path / "d.json")],
                         capture_output=True, text=True, timeout=120)
    assert dec.returncode == 0, dec.stderr[-2000:]
    frames = json.loads((tmp_path / "d.json").read_text())["frames"]
    names = {f["name"] for f in frames}
    assert {"VALVE_CMD", "CYL_POS", "PRESS", "VALVE_STATUS"} <= names, names
    cmds = [f for f in frames if f["name"] == "VALVE_CMD"]
    assert len(cmds) > 500  # 2 s of excitation at 500 Hz, plus settle
    assert any(abs(next(v for k, v in f["fields"].items() if k.startswith("spool_cmd") or k.endswith("_v"))) > 0.1
               for f in cmds), cmds[:3]
