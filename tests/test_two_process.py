"""Two processes closed-loop: `boom-sim serve` (plant + emulators) and `boomctl run` (HAL + core, real time).

Over python-can-remote (a `virtual` backend behind a websocket server on 127.0.0.1, as on CI) and, where
the kernel has it, SocketCAN vcan0. The IMU goes over a real pty. The controller runs the lab reference
for 8 s of its loop, is stopped with SIGTERM (so the safe-state path runs) and the plant with SIGINT.

The assertions are functional, not timing: the controller went ACTIVE and stayed out of SAFE, its measured
tracking error is a fraction of the reference amplitude, the valve saw valid commands with no E2E errors,
and the last command the valve received was neutral with the enable dropped. This shared 2-core box
cannot hold the production freshness budget (10 ms stroke) through a websocket relay, so the test gives
both sides generous timeouts (a "loose timing" calibration); the real budget is for a real bus on a
PREEMPT_RT host, where `boomctl` reports its overruns and lateness.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time

import pytest
from conftest import VCAN_RT
from rt_diagnosis import (
    CPU_SHARE_MAX,
    PERIOD_US,
    busy_share,
    cpu_busy,
    host_cpu,
    host_share,
    own_cpu_per_tick,
)

from firmware.calibration import save
from hal import protocol as P
from host_tools.sim.soak import free_port, stop_process
from sim_target.params import load_plant, nominal_calibration

PY = sys.executable
RUN_S = 8.0  # of the controller's loop (from its seam log's opening)
A_DEG = 2.865  # the lab reference amplitude, 0.05 rad
LAB_MACHINE = load_plant("lab").machine
LOOSE = {  # freshness and monitor windows for a loaded box and a websocket relay (see module doc)
    "timeout_stroke_us": 200_000.0, "timeout_pressure_us": 200_000.0, "timeout_imu_us": 250_000.0,
    "timeout_valve_us": 300_000.0, "timeout_tip_us": 1_000_000.0, "overrun_max_cycles": 100.0,
    "stuck_window_us": 500_000.0, "plaus_window_us": 300_000.0,
    "timeout_operator_us": 1_000_000.0, "mon_window_us": 300_000.0, "track_window_us": 1_000_000.0, "track_err_max_rad": 0.2, "mon_spool_tol": 0.8, "late_tick_us": 20_000.0, "late_share_max": 0.2,
    # a poll that stops at the HAL's receive budget counts as a receive overrun (an error frame): inside
    # UML the controller is held tens of ms at a time (one CPU for every process), and under the flood
    # each hold leaves a backlog that takes a few polls; timing, like the freshness windows above
    "error_frames_max": 50.0,
}


def _stop(proc: subprocess.Popen, sig=signal.SIGTERM, wait_s: float = 15.0) -> None:
    stop_process(proc, sig, wait_s)


_free_port = free_port


def _last_json(text: str) -> dict:
    for line in reversed(text.strip().splitlines()):
        line = line.strip()
        if line.startswith("{"):
            return json.loads(line)
    raise AssertionError(f"no JSON summary in output:\n{text[-3000:]}")


def _wait_port(port: int, proc: subprocess.Popen, limit_s: float = 30.0) -> None:
    end = time.monotonic() + limit_s
    while time.monotonic() < end:
        if proc.poll() is not None:
            raise AssertionError(f"can_remote server exited early: rc {proc.returncode}")
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.05)
    raise AssertionError(f"can_remote server not listening on 127.0.0.1:{port}")


def _wait_link(path: str, proc: subprocess.Popen, limit_s: float = 30.0) -> None:
    end = time.monotonic() + limit_s
    while time.monotonic() < end:
        if proc.poll() is not None:
            out, err = proc.communicate()
            raise AssertionError(f"boom-sim serve exited early (rc {proc.returncode}):\n{out}\n{err}")
        if os.path.islink(path):
            return
        time.sleep(0.05)
    raise AssertionError(f"boom-sim serve did not create {path}")


def _wait_line(proc: subprocess.Popen, prefix: str) -> str:
    """The rest of the first stdout line of ``proc`` that starts with ``prefix``."""
    while True:
        line = proc.stdout.readline()
        if not line:
            out, err = proc.communicate()
            raise AssertionError(f"boom-sim serve ended before printing {prefix!r} (rc {proc.returncode}):\n{err}")
        if line.startswith(prefix):
            return line[len(prefix):].strip()


@pytest.fixture
def procs():
    """Every child started through this fixture is stopped and reaped, whatever the test did."""
    started: list[subprocess.Popen] = []

    def start(argv, **kw) -> subprocess.Popen:
        p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)
        started.append(p)
        return p

    yield start
    for p in reversed(started):
        _stop(p, signal.SIGKILL if p.poll() is None else signal.SIGTERM, 5.0)
        for f in (p.stdout, p.stderr):
            if f is not None:
                f.close()


def _closed_loop(start, can_config: str, tmp_path, during=None, rt: int = 0) -> tuple[dict, dict, str]:
    cal = nominal_calibration(load_plant("lab").nominal)
    cal.update(LOOSE)
    cal_path = tmp_path / "cal.toml"
    # the lab machine's identity, as a user's calibration carries it: a calibration bound to no machine is refused
    # at ARM once the I/O node's NODE_INFO (every 1 s) has named the machine, so an unnamed one armed only when
    # the ARM at 0.3 s came first (a race a slow start-up on a busy box lost)
    save(cal_path, cal, comment="lab nominal set, loose timing for the two-process test", machine=LAB_MACHINE)
    link = str(tmp_path / "imu")
    stats_path = tmp_path / "ctl.json"
    busy0, host0 = cpu_busy(), host_cpu()
    # The IMU over loopback TCP, not the pty: a pty hands the bytes to the reader from a kernel worker
    # (flush_to_ldisc, an ordinary-priority kworker), which a busy box holds back by hundreds of ms: the
    # controller then sees IMU_STALE with nothing wrong in either process (the cause of the busy-box
    # failures; the pty path keeps its own tests: test_sbg_pty_overflow, test_durability, test_realtime_cli).
    # the chassis still (--excitation none): the controller starts seconds after the plant on a busy box, and
    # its first ARM's test stroke then judged a boom swinging with the rolling platform (the lab roll from
    # plant time 0, whatever phase the ARM met: INVERTED_STROKE or HARD_OVER by chance); the operator arms a
    # parked machine, and the loop's disturbance rejection is proven in lockstep (test_sil, compare)
    plant = start([PY, "-m", "host_tools.sim.cli", "serve", "--can", can_config, "--scenario", "lab",
                   "--excitation", "none", "--seed", "1", "--pty-link", link, "--imu-tcp", "0", "--valve-timeout-ms", "200",
                   "--spin-us", "0", "--rt-priority", str(rt)])
    _wait_link(link, plant)
    imu_url = _wait_line(plant, "imu tcp: ")
    ctl = start([PY, "-m", "hal.boomctl", "run", "--can", can_config, "--serial", imu_url, "--law", "nrcdc",
                 "--calibration", str(cal_path), "--scenario", "lab", "--arm", "--json", str(stats_path),
                 "--spin-us", "0", "--rt-priority", str(rt), "--log", str(tmp_path / "log")])
    # RUN_S of the controller's loop, not of its start-up: the imports take seconds on a busy box (4.6 s of
    # the old 9 s wall at load 10, which left too little ACTIVE time); the log's seam file opens just before
    # the loop starts
    seam_file = tmp_path / "log" / "seam.bin"
    end = time.monotonic() + 60.0
    while not seam_file.exists() and ctl.poll() is None and time.monotonic() < end:
        time.sleep(0.02)
    extra = during(ctl) if during is not None else None  # e.g. a third node flooding the bus
    try:
        ctl.wait(RUN_S)
    except subprocess.TimeoutExpired:
        pass
    if extra is not None:
        extra.send_signal(signal.SIGINT)
    assert ctl.poll() is None, f"boomctl exited early (rc {ctl.returncode}):\n{ctl.communicate()}"
    busy = busy_share(busy0, cpu_busy())  # the machine's load over the run (all of it, the test's own nodes too)
    share = host_share(host0, host_cpu())  # inside UML: the share of its host CPU the guest got
    ctl.send_signal(signal.SIGTERM)  # the operator's stop: safe state, then exit
    c_out, c_err = ctl.communicate(timeout=30)
    # 3: the run ended in SAFE; _check says whether the host or the controller failed
    assert ctl.returncode in (0, 3), f"boomctl rc {ctl.returncode}:\n{c_out}\n{c_err[-3000:]}"
    time.sleep(0.5)  # longer than the valve timeout: a missing safe-state command would show as a timeout
    plant.send_signal(signal.SIGINT)
    p_out, p_err = plant.communicate(timeout=30)
    assert plant.returncode == 0, f"boom-sim serve rc {plant.returncode}:\n{p_out}\n{p_err[-3000:]}"
    assert not os.path.lexists(link), "serve left its pty symlink behind"
    doc = json.loads(stats_path.read_text())
    assert doc == _last_json(c_out)
    doc["machine_busy"] = busy  # the test's, for _Info
    doc["uml_host_share"] = share
    p_doc = _last_json(p_out)
    want = f"fifo:{rt}" if rt else "default"
    assert doc["sched"] == p_doc["sched"] == want, (doc["sched"], p_doc["sched"])
    meta = json.loads((tmp_path / "log" / "meta.json").read_text())
    assert meta["complete"] and meta["ticks"] > 1000 and meta["frames"] > 1000, meta
    # the real-time run is reproducible offline: a fresh core over the seam log gives every command again
    rp = subprocess.run([PY, "-m", "host_tools.bench.cli", "replay", str(tmp_path / "log"), "--json",
                         str(tmp_path / "replay.json")], capture_output=True, text=True, timeout=300)
    assert rp.returncode == 0, rp.stdout[-2000:] + rp.stderr[-2000:]
    assert json.loads((tmp_path / "replay.json").read_text())["exact"]
    return doc, p_doc, c_err + p_err


class _Info:
    """The failure message: the run's figures and whether the host or the controller failed (rt_diagnosis)."""

    def __init__(self, ctl: dict, plant: dict, seam: str | None) -> None:
        self.ctl, self.plant, self.seam = ctl, plant, seam

    def __str__(self) -> str:
        from rt_diagnosis import diagnose
        ctl = self.ctl
        return (f"\n{diagnose(ctl, self.plant, self.seam, LOOSE, ctl.get('machine_busy'), ctl.get('uml_host_share'))}"
                f"\ncontroller: {json.dumps({k: ctl[k] for k in ctl if k != 'hal'})}\nplant: {json.dumps(self.plant)}")

    __repr__ = __str__  # pytest shows an assertion message with repr

    def __add__(self, other: str) -> str:
        return str(self) + other


def _check(ctl: dict, plant: dict, log: str, seam: str | None = None) -> None:
    # a str, built now (a fraction of a second): pytest shows an object's repr cut at 240 characters
    info = str(_Info(ctl, plant, seam))
    assert ctl["stopped_by_signal"], info
    assert ctl["went_active"] and ctl["armed"], info
    assert ctl["modes_ms"].get("ACTIVE", 0) >= 3000, info
    assert "SAFE" not in ctl["modes_ms"], info + "\n" + log[-3000:]
    assert ctl["mode_at_end"] == "STANDBY", info
    tr = ctl["tracking"]
    assert tr["samples"] >= 1000, info
    assert tr["rms_deg"] < 0.35 * A_DEG, info  # a boom that does not follow has ~0.7 A rms
    assert ctl["hal"]["ionode"]["ok"] > 1000 and ctl["hal"]["sbg"]["euler"] > 200, info
    v = plant["valve"]
    assert v["cmd_frames"] > 1000 and v["cmd_errors"] == 0, info
    assert v["enabled_ms"] >= 3000, info
    # the safe state came over the wire: the valve's enable was last dropped by a command, not its timeout
    assert not v["enable_at_end"] and v["last_disabled_by"] == "command", info
    b = plant["beta_deg_last_5s"]
    assert b["max"] - b["min"] > 0.5 * A_DEG, info  # the boom really moved (peak-to-peak)
    # the controller's own work fits its period (its CPU time per tick, whatever the host did around it): on
    # its own CPU, the target, it would keep every deadline. boomctl-c reports no CPU time: its loop spins to
    # each deadline (--spin-us), so its process time is not its tick's work
    if ctl.get("controller") != "boomctl-c":
        assert own_cpu_per_tick(ctl["loop"], ctl.get("uml_host_share")) <= CPU_SHARE_MAX * PERIOD_US, info


@pytest.mark.sil
@pytest.mark.slow
@pytest.mark.parametrize("transport", ["python-can-remote", pytest.param("vcan0", marks=pytest.mark.vcan)])
def test_two_process_closed_loop(procs, tmp_path, transport):
    server = None
    # as root: the loops SCHED_FIFO, as on the target (both sleep between ticks: --spin-us 0); BOOM_TEST_RT=0
    # measures without (at load 12-16 the default scheduler gave the controller ~20 % of its periods: OVERRUN)
    rt = int(os.environ.get("BOOM_TEST_RT", VCAN_RT))
    if transport == "vcan0":
        config = "interface=socketcan,channel=vcan0"
    else:
        port = _free_port()
        # the relay is the bus's wire: as root it runs SCHED_FIFO too, below the loops
        chrt = ["chrt", "-f", str(max(1, rt - 1))] if rt and shutil.which("chrt") else []
        server = procs([*chrt, PY, "-m", "can_remote", "--interface", "virtual", "--channel", f"sil-{port}",
                        "-H", "127.0.0.1", "-p", str(port)])
        _wait_port(port, server)
        config = f"interface=remote,channel=ws://127.0.0.1:{port}/"
    ctl, plant, log = _closed_loop(procs, config, tmp_path, rt=rt)
    _check(ctl, plant, log, str(tmp_path / "log" / "seam.bin"))
    if server is not None:
        _stop(server)


# A babbling third node on the kernel bus: standard IDs no device of the DBC uses, at the most frames a real
# bus could carry for it. vcan has no bit rate; a 500 kbit/s bus does: the babbler's IDs lose every
# arbitration, so it gets only the time the DBC's rate plan leaves (worst case 45.9 % load), here filled
# with 8-byte frames at their shortest (111 bits, no stuffing): FLOOD_HZ ~2400 frames/s, 100 % of the
# bus with the DBC's traffic. (The earlier 4000 frames/s was over 1.5x what the bus could deliver.)
# The third process hands the frames to the kernel's cyclic sender (CAN_BCM TX_SETUP), which puts them on
# vcan0 itself: a babbling node is its own hardware, and inside UML a Python send loop at this rate took
# ~40 % of the one CPU the controller under test shares with it (measured). FLOOD_TASKS jobs, each every
# FLOOD_TASKS / FLOOD_HZ s: each job's timer is a (costly) UML timer interrupt. Measured in the guest:
# 70-77 % busy with no flood, the same with 2 jobs at 0.82 ms, 82-90 % with the old 4 at 1 ms.
# The flooder starts (imports, opens its bus) before the plant and controller and floods on SIGUSR1: a
# Python process's start-up is most of a second of the guest's one CPU, not part of a babbling node.
# The kernel counts what it sent (/proc/net/can-bcm), so the test knows the flood exactly.
FLOOD_ID = 0x7F0
FLOOD_TASKS = 2
FLOOD_HZ = (1 - P.bus_load_pct(P.BITRATE) / 100) * P.BITRATE / P.frame_bits(8, stuffing=False)
_FLOODER = """
import os, re, signal, sys, time
import can
stop, go = [], []
signal.signal(signal.SIGINT, lambda *a: stop.append(1))
signal.signal(signal.SIGUSR1, lambda *a: go.append(1))
bus = can.Bus(interface="socketcan", channel="vcan0")
base, tasks, period = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
print("ready", flush=True)
while not go and not stop:
    time.sleep(0.01)
jobs = [bus.send_periodic(can.Message(arbitration_id=base + i, data=bytes(8), is_extended_id=False), period)
        for i in range(tasks)]
t0 = time.monotonic()
while not stop:
    time.sleep(0.05)
secs = time.monotonic() - t0
procs = {f"/proc/net/can-bcm/{os.fstat(j.bcm_socket.fileno()).st_ino}" for j in jobs}
sent = sum(int(n) for f in procs for n in re.findall(r"# sent (\\d+)", open(f).read()))
for j in jobs:
    j.stop()
bus.shutdown()
print(sent, secs, flush=True)
"""


@pytest.mark.sil
@pytest.mark.slow
@pytest.mark.vcan
@pytest.mark.flood
def test_two_process_survives_a_flooding_node_on_vcan(procs, tmp_path):
    flooder = procs([PY, "-c", _FLOODER, str(FLOOD_ID), str(FLOOD_TASKS), str(FLOOD_TASKS / FLOOD_HZ)])
    assert flooder.stdout.readline().strip() == "ready", flooder.communicate(timeout=15)

    def start_flood(_ctl):
        time.sleep(2.0)  # flood once the controller is armed and tracking
        flooder.send_signal(signal.SIGUSR1)
        return flooder

    ctl, plant, log = _closed_loop(procs, "interface=socketcan,channel=vcan0", tmp_path, during=start_flood,
                                   rt=VCAN_RT)
    _check(ctl, plant, log, str(tmp_path / "log" / "seam.bin"))  # still ACTIVE, tracking, never SAFE, safe state on the wire at the end
    out, err = flooder.communicate(timeout=15)
    sent, secs = (float(x) for x in out.split())
    print(f"flood: {sent:.0f} frames in {secs:.1f} s ({sent / secs:.0f}/s of {FLOOD_HZ:.0f}); controller loop "
          f"{ctl['loop']['missed_periods']} missed periods, late p99 <= {ctl['loop']['late_p99_le_us']} us, "
          f"{ctl['loop']['cpu_us'] / max(1, ctl['loop']['ticks']):.0f} us of CPU per tick; machine "
          f"{100 * (ctl.get('machine_busy') or 0):.0f} % busy")
    # UML's timers fire a little late: 2197-2258/s on an idle host, 1935/s with the host's cores busy
    assert sent > 0.7 * FLOOD_HZ * secs, f"the flooder sent only {sent:.0f} frames in {secs:.1f} s: {err}"
    # the controller drained the flood as it came (its socket buffer never overflowed) and dropped every
    # flood frame as unknown, counted, none reaching a driver; no poll handled more than its budget
    unknown = ctl["hal"]["bus"]["unknown_ids"]
    assert unknown >= 0.95 * sent, f"controller counted {unknown} unknown frames of {sent:.0f} sent"
    rx = ctl["hal"]["rx"]
    assert 0 < rx["max_per_poll"] <= rx["budget"], rx
    assert ctl["hal"]["ionode"]["ok"] > 1000, ctl["hal"]
