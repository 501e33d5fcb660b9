"""`boom-sim serve`: the plant process. Plant, sensor models and device emulators in real time.

    boom-sim serve --can interface=remote,channel=ws://127.0.0.1:54701/ --pty-link /tmp/boom-imu

The CAN side is any python-can config string (``hal.bus.open_bus``); the IMU is an SBG Ellipse emulator
on a fresh pseudo-terminal whose slave path is printed first (``imu pty: /dev/pts/N``) and optionally
symlinked to ``--pty-link``; the controller opens it with pyserial like ``/dev/ttyUSB0``.

Pacing: one ``PlantSide.step`` per millisecond on absolute deadlines (``t_next += 1 ms`` on the monotonic
clock; sleep, then spin the last 150 us). A step that starts more than a period late is an overrun; the
plant does not catch up (simulated time follows wall time), so a stalled host shows as overruns, not as
a burst of frames. SIGINT/SIGTERM stop the loop; the last line on stdout is a one-line JSON summary.
A status line goes to stderr every second.

``--imu-tcp PORT`` also offers the IMU stream on 127.0.0.1:PORT (printed as ``imu tcp: socket://...``;
the controller's ``--serial socket://127.0.0.1:PORT``). Soak finding: a pty hands the written bytes to
the reader's side from a kernel worker thread, and on a CPU-starved host that worker fell hundreds of
ms to seconds behind (IMU_STALE with a 250 ms timeout, then the pty's buffers full and frames dropped)
while both processes kept their deadlines. Loopback TCP is delivered inside the writer's ``send``. The
newest client gets the stream (checked every 100 ms); until one connects the bytes go to the pty.
"""

from __future__ import annotations

import contextlib
import gc
import json
import math
import os
import signal
import socket
import sys
import time

from firmware.app import LoopStats
from hal import protocol as P
from hal.bus import BusConfigError, accept_only, open_bus
from hal.cliutil import check_rt_priority, set_rt_priority
from sim_target.lockstep import PlantSide
from sim_target.sbg import Pty
from sim_target.scenarios import SCENARIOS

PERIOD_NS = 1_000_000
SPIN_NS = 150_000
STATUS_EVERY_MS = 1000
ACCEPT_EVERY_MS = 100
WINDOW_MS = 5000  # the summary's beta range covers the last WINDOW_MS of the run


class Server:
    """The plant process proper; ``run`` returns the summary dict."""

    def __init__(self, bus, scenario: str, seed: int, pty_link: str | None = None, status=sys.stderr,
                 valve_timeout_ms: float = 10.0, spin_us: int = SPIN_NS // 1000,
                 imu_tcp: int | None = None, plant_file: str | None = None, excitation: str | None = None) -> None:
        self.bus = bus
        self.listener: socket.socket | None = None
        self.conn: socket.socket | None = None
        self.imu_url: str | None = None
        self.imu_clients = 0
        self.scenario = SCENARIOS[scenario]
        self.seed = seed
        self.pty = Pty()
        self.pty_link = pty_link
        self.status = status
        try:
            if pty_link:
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(pty_link)
                os.symlink(self.pty.path, pty_link)
            # no cab terminal here: the controller process brings its own (boomctl --arm) or one runs on the
            # bus (boom-bench operator); two would break the E2E stream
            self.side = PlantSide(bus, self.pty.master, self.scenario, seed, "nrcdc", plant_file=plant_file,
                                  excitation=excitation, cab=False)
            self.side.valve.timeout_us = int(valve_timeout_ms * 1000)
            # the controller's hardware watchdog is another process's here, with no wire to this one: the
            # valve's stage supply stays on (SilWatchdog starts it off until a kick that never comes, which
            # held the spool centred: every test stroke NO_RESPONSE, SAFE); the valve's own command timeout
            # still drops the enable when the controller stops
            self.side.valve.power_ok = True
            if imu_tcp is not None:
                ls = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
                ls.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                self.listener = ls
                ls.bind(("127.0.0.1", int(imu_tcp)))
                ls.listen(1)
                ls.setblocking(False)
                self.imu_url = f"socket://127.0.0.1:{ls.getsockname()[1]}"
        except BaseException:
            self.close()
            raise
        self.spin_ns = max(0, int(spin_us)) * 1000
        self.stats = LoopStats()
        self.stop_requested = False
        n = WINDOW_MS
        self._beta_ring = [0.0] * n  # last WINDOW_MS of truth beta (preallocated, fixed size)
        self._enabled_ms = 0
        self._last_drop = ""
        self._drops = [0, 0]  # enable True -> False: [by a command, by the valve's command timeout]

    def accept_imu(self) -> bool:
        """Take a new IMU client if one is waiting (the newest wins); True if the stream moved."""
        if self.listener is None:
            return False
        try:
            conn, _addr = self.listener.accept()
        except (BlockingIOError, InterruptedError):
            return False
        except OSError:
            return False
        conn.setblocking(False)
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # one small frame batch per ms
        old = self.conn
        self.conn = conn
        self.side.sbg.retarget(conn.fileno())
        self.imu_clients += 1
        if old is not None:
            with contextlib.suppress(OSError):
                old.close()
        return True

    def request_stop(self, *_args) -> None:
        self.stop_requested = True

    def _status_line(self, k: int) -> None:
        v = self.side.valve
        line = (f"t={k / 1000:7.1f} s  beta={math.degrees(self.side.plant.beta_rad):+6.2f} deg  "
                f"valve cmd={v.cmd_frames} err={v.cmd_errors} timeouts={v.timeouts} "
                f"enable={int(v.enable)}  overruns={self.stats.overruns} max_late={self.stats.max_late_us} us")
        try:
            self.status.write(line + "\n")
            self.status.flush()
        except (OSError, ValueError):
            pass

    def run(self, duration_s: float | None = None, clock_ns=time.monotonic_ns, sleep=time.sleep) -> dict:
        side = self.side
        plant = side.plant
        n_max = None if duration_s is None else int(round(duration_s * 1000))
        if n_max is not None:
            plant.exc.prefetch(n_max + 2)  # precompute the excitation outside the paced loop
        ring = self._beta_ring
        nr = len(ring)
        stats = self.stats
        spin_ns = self.spin_ns
        valve = side.valve
        prev_en = False
        prev_timeouts = valve.timeouts
        gc.collect()
        gc.freeze()
        cpu0 = time.process_time_ns()
        t0 = clock_ns()
        t_next = t0 + PERIOD_NS
        k = 0
        while not self.stop_requested and (n_max is None or k < n_max):
            wait = t_next - clock_ns()
            if wait > spin_ns:
                sleep((wait - spin_ns) / 1e9)
                if self.stop_requested:
                    break
            while clock_ns() < t_next:
                pass
            start = clock_ns()
            late_us = (start - t_next) // 1000
            if late_us > 1000:
                stats.overruns += 1
                t_next += ((start - t_next) // PERIOD_NS) * PERIOD_NS  # skip the missed slots
            k += 1
            side.step(k * 1000)
            ring[k % nr] = plant.beta_rad
            en = valve.enable
            if en:
                self._enabled_ms += 1
            elif prev_en:  # enable dropped this step: by a command, or by the valve's own timeout
                by_timeout = valve.timeouts != prev_timeouts
                self._drops[by_timeout] += 1
                self._last_drop = "timeout" if by_timeout else "command"
            prev_en = en
            prev_timeouts = valve.timeouts
            stats.note(late_us, (clock_ns() - start) // 1000)
            t_next += PERIOD_NS
            if k % STATUS_EVERY_MS == 0:
                self._status_line(k)
            if k % ACCEPT_EVERY_MS == 0 and self.listener is not None:
                self.accept_imu()
        wall_s = (clock_ns() - t0) / 1e9
        stats.cpu_us += (time.process_time_ns() - cpu0) // 1000
        gc.unfreeze()
        return self.summary(k, wall_s)

    def summary(self, k: int, wall_s: float) -> dict:
        side = self.side
        v = side.valve
        nr = len(self._beta_ring)
        last = [self._beta_ring[(k - i) % nr] for i in range(min(k, nr))]
        beta = {"min": math.degrees(min(last)), "max": math.degrees(max(last))} if last else {}
        return {
            "scenario": self.scenario.name, "seed": self.seed, "sim_s": k / 1000, "wall_s": round(wall_s, 3),
            "pty": self.pty.path, "imu_tcp": self.imu_url, "imu_tcp_clients": self.imu_clients,
            "loop": self.stats.as_dict(),
            "valve": {"cmd_frames": v.cmd_frames, "cmd_errors": v.cmd_errors, "cmd_repeated": v.cmd_repeated,
                      "timeouts": v.timeouts, "timeout_ms": v.timeout_us / 1000, "enabled_ms": self._enabled_ms, "enable_at_end": v.enable,
                      "disabled_by_command": self._drops[0], "disabled_by_timeout": self._drops[1],
                      "last_disabled_by": self._last_drop},
            "frames_sent": {e: getattr(side, e).sent for e in ("valve", "ionode", "ultrasonic")},
            "send_failures": sum(getattr(side, e).send_failures for e in ("valve", "ionode", "ultrasonic")),
            "sbg": {"frames": side.sbg.frames, "bytes_written": side.sbg.bytes_written,
                    "overflow_bytes": side.sbg.overflow_bytes, "pending_bytes": side.sbg.pending_bytes,
                    "commands": side.sbg.commands},
            f"beta_deg_last_{WINDOW_MS // 1000}s": beta,
            "roll_deg_at_end": math.degrees(side.plant.phi_rad),
        }

    def close(self) -> None:
        for sk in (self.conn, self.listener):
            if sk is not None:
                with contextlib.suppress(OSError):
                    sk.close()
        self.conn = self.listener = None
        if self.pty_link:
            with contextlib.suppress(OSError):
                if os.path.islink(self.pty_link) and os.readlink(self.pty_link) == self.pty.path:
                    os.unlink(self.pty_link)
        self.pty.close()


def main(args) -> int:
    rt = getattr(args, "rt_priority", 0)
    check_rt_priority(rt)
    try:
        bus = open_bus(args.can)
    except BusConfigError as exc:
        print(f"boom-sim serve: {exc}", file=sys.stderr)
        return 2
    accept_only(bus, (P.VALVE_CMD.frame_id,))  # the one ID the plant side receives (the valve's)
    server = None
    old = {}
    try:
        server = Server(bus, args.scenario, args.seed, args.pty_link,
                        valve_timeout_ms=getattr(args, "valve_timeout_ms", 10.0),
                        spin_us=getattr(args, "spin_us", SPIN_NS // 1000),
                        imu_tcp=getattr(args, "imu_tcp", None), plant_file=getattr(args, "plant", None),
                        excitation=getattr(args, "excitation", None))
        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, server.request_stop)
        print(f"imu pty: {server.pty.path}", flush=True)
        if args.pty_link:
            print(f"imu link: {args.pty_link} -> {server.pty.path}", flush=True)
        if server.imu_url:
            print(f"imu tcp: {server.imu_url}", flush=True)
        print(f"plant: scenario {args.scenario}, set {getattr(args, 'plant', None) or server.scenario.plant}, "
              f"excitation {server.side.excitation.name}, seed {args.seed}, CAN {args.can!r}; "
              f"{'until SIGINT/SIGTERM' if args.duration is None else f'{args.duration:g} s'}", flush=True)
        sched = set_rt_priority(rt)  # the paced loop only (the set-up above ran at the caller's priority)
        doc = server.run(args.duration)
        doc["sched"] = sched
        print(json.dumps(doc, sort_keys=True), flush=True)
        return 0
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)
        if server is not None:
            server.close()
        bus.shutdown()
