"""`boomctl`: the controller process. The real HAL and the core on a real-time 1 ms loop.

    boomctl run --can interface=socketcan,channel=can0 --serial /dev/ttyUSB0 --calibration cal.toml --arm
    boomctl run --can interface=remote,channel=ws://127.0.0.1:54701/ --serial /tmp/boom-imu --duration 10 --arm

The loop is ``firmware.app.App.run_realtime``: absolute deadlines on the monotonic clock, sleep then spin,
overrun and lateness counters; overruns of more than two periods are reported to the supervisor. The
status (CTRL_STATUS, and DTC frames on fault changes) goes out on the CAN bus at the DBC's rates.

Operator requests come only as OPERATOR_CMD frames from a cab terminal on the bus (``hal.operator``; the
core acts on them in its tick: arm and reset with every monitor green, disarm, the height mode). ``--arm``
makes this process that cab terminal as well: it opens a second handle on the same bus (``open_bus``),
sends the terminal's cyclic frame for the whole run and one arm key press once the controller is in
STANDBY with no fault (from 0.3 s on); a refusal is reported (``arm_reason``), never retried, and a later
SAFE stays latched (reset: ``boom-bench operator --can ... reset``, with the terminal's link). Without
``--arm`` the controller sits in STANDBY with the valve neutral and disabled until a cab terminal arms it
(``boom-bench operator --can ... arm``): one terminal per bus.

An exception in a tick (HAL poll, core, HAL send) does not stop the loop: the core latches SAFE with
TICK_EXCEPTION and the neutral, disabled command still goes out every cycle (``App.step``). Should the
loop itself fail, the valve is sent neutral and disabled as below and the process exits 3 (as it does when
the run ends in SAFE).

SIGINT / SIGTERM: the loop stops, the core is disarmed and the valve is sent neutral with its enable
dropped for 10 ms (five commands through the normal E2E path), then the process exits 0. The valve's own
command timeout is the independent layer if this process dies without that.

The end of the run prints a one-line JSON summary (loop figures, modes, HAL counters, the measured
tracking error) on stdout; ``--json PATH`` also writes it atomically to PATH. ``--log DIR`` records
the run with ``hal.logdir.LogDir`` (CAN log, raw IMU bytes, the core-seam log; ``boom-bench replay DIR``).
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import os
import signal
import sys
import time
from typing import Any

from firmware.app import App
from firmware.calibration import CalibrationError, load_identity
from firmware.ccore import make_core
from firmware.core import Core
from firmware.laws import LAW_NAMES
from firmware.records import OP_ARM, Mode, ValveCommand, fault_names
from hal import protocol as P
from hal.bus import BusConfigError, accept_only, open_bus
from hal.cliutil import add_common, check_rt_priority, emit_json, progress_enabled, retire, set_rt_priority
from hal.hal import Hal
from hal.logdir import CAN_FORMATS, LogDir, can_name, write_json_atomic
from hal.operator import CabTerminal
from hal.watchdog import LinuxWatchdog

REFERENCES = {  # the SIL scenarios' references (sim_target.scenarios), so a bench run matches `serve`
    "lab": ("sine", {"amplitude_rad": 0.05, "freq_rad_s": 1.0}),
    "field": ("terrain", {}),
}
ARM_FROM_US = 300_000
SETTLE_US = 2_000_000  # tracking figures start this long after ACTIVE
MAX_TRANSITIONS = 32  # bounded: a flapping mode must not grow the report
SAFE_TICKS = 5


class Monitor:
    """The off-tick hook: the --arm cab terminal, mode counts, measured tracking error and a status line."""

    __slots__ = ("core", "ops", "want_arm", "armed", "arm_requests", "arm_refusals", "mode_ms", "active_since_us",
                 "n_err", "sum_e2", "max_e", "status", "status_every_us", "next_status_us", "app",
                 "last_reason", "cab", "pressed_us", "last_mode", "transitions")

    def __init__(self, core: Core, want_arm: bool, status=None, status_every_s: float = 1.0,
                 cab: CabTerminal | None = None) -> None:
        self.core = core
        self.ops: Any = core  # in-process calls (the stop's disarm): the core, or the seam writer (--log)
        self.app: Any = None
        self.cab = cab  # with --arm: this process's cab terminal (OPERATOR_CMD on its own bus handle)
        self.pressed_us = -1
        self.want_arm = want_arm
        self.armed = False
        self.arm_requests = 0
        self.arm_refusals = 0
        self.mode_ms = [0] * len(Mode)
        self.active_since_us = -1
        self.n_err = 0
        self.sum_e2 = 0.0
        self.max_e = 0.0
        self.status = status
        self.status_every_us = int(status_every_s * 1e6)
        self.next_status_us = self.status_every_us
        self.last_reason = ""
        self.last_mode = -1
        self.transitions: list[dict] = []  # the first MAX_TRANSITIONS mode changes: when, to what, why

    def __call__(self, now_us: int) -> None:
        core = self.core
        mode = core.sup.mode
        self.mode_ms[mode] += 1
        if mode != self.last_mode:
            self.last_mode = mode
            if len(self.transitions) < MAX_TRANSITIONS:
                bits = int(core.telemetry.faults)
                self.transitions.append({"t_s": now_us / 1e6, "mode": Mode(mode).name,
                                         "faults": fault_names(bits)})
        active = mode == Mode.ACTIVE or mode == Mode.DEGRADED
        if active:
            if self.active_since_us < 0:
                self.active_since_us = now_us
            elif now_us - self.active_since_us >= SETTLE_US:
                tm = core.telemetry
                e = tm.beta_rad - tm.x1d_rad
                self.n_err += 1
                self.sum_e2 += e * e
                if abs(e) > self.max_e:
                    self.max_e = abs(e)
        cab = self.cab
        if cab is not None:
            if self.want_arm and not self.armed:
                if active:
                    self.armed = True
                elif self.pressed_us < 0:
                    sup = getattr(core, "sup", None)
                    if (now_us >= ARM_FROM_US and mode == Mode.STANDBY and not core.telemetry.faults
                            and cab.status2_seen  # the terminal has read the controller's nonce
                            # a bound calibration: the I/O node has named the machine (NODE_INFO, every 1 s);
                            # pressed before that, the ARM is refused (MACHINE_MISMATCH, "no NODE_INFO yet")
                            and (sup is None or not sup.machine_bound or sup.machine_seen != 0)):
                        self.arm_requests += 1
                        self.pressed_us = now_us
                        cab.now_us = now_us
                        cab.press(OP_ARM)  # one key press: acted on in the controller's next tick
                elif now_us - self.pressed_us >= 50_000 and mode != Mode.TEST:  # TEST: the accepted press's
                    self.want_arm = False  # test stroke runs; refused (or lost): reported, not retried
                    self.arm_refusals += 1
                    self.last_reason = core.arm_reason() or f"not armed: mode {core.mode.name}"
            cab.step(now_us)
        if self.status is not None and now_us >= self.next_status_us:
            self.next_status_us += self.status_every_us
            self._status_line(now_us)

    def _status_line(self, now_us: int) -> None:
        core = self.core
        tm = core.telemetry
        st = self.app.stats if self.app is not None else None
        line = (f"t={now_us / 1e6:7.1f} s  {core.mode.name:8s} beta={math.degrees(tm.beta_rad):+6.2f} deg "
                f"x1d={math.degrees(tm.x1d_rad):+6.2f} deg u={tm.u_law_v:+6.2f} V faults={int(tm.faults):#x}")
        if st is not None:
            line += f"  overruns={st.overruns} max_late={st.max_late_us} us"
        try:
            self.status.write(line + "\n")
            self.status.flush()
        except (OSError, ValueError):
            pass

    def as_dict(self) -> dict:
        d = {"modes_ms": {m.name: self.mode_ms[m] for m in Mode if self.mode_ms[m]},
             "armed": self.armed, "arm_requests": self.arm_requests, "arm_refusals": self.arm_refusals,
             "went_active": self.active_since_us >= 0, "transitions": self.transitions,
             "active_since_s": self.active_since_us / 1e6 if self.active_since_us >= 0 else None,
             "tracking": {"samples": self.n_err,
                          "rms_deg": math.degrees(math.sqrt(self.sum_e2 / self.n_err)) if self.n_err else None,
                          "max_deg": math.degrees(self.max_e) if self.n_err else None}}
        if self.arm_refusals and not self.armed:
            d["arm_reason"] = self.last_reason
        return d


def safe_state(app: App, ops=None, sleep=time.sleep) -> None:
    """Disarm, then send the valve neutral with its enable dropped for SAFE_TICKS commands (2 ms apart)."""
    core, hal = app.core, app.hal
    (ops or core).disarm()
    now_us = core.last_now_us
    for _ in range(SAFE_TICKS):
        now_us += 2000
        app.step(now_us)  # the core is no longer ACTIVE: u = 0, enable False; hal.send sends VALVE_CMD
        sleep(0.002)
    cmd = ValveCommand()  # belt and braces: one more explicit neutral, disabled command
    hal.valve.send_command(hal.bus, cmd, now_us + 2000)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="boomctl", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run the controller in real time on a CAN bus and the IMU serial port")
    r.add_argument("--can", required=True, help="python-can config string, e.g. interface=socketcan,channel=can0")
    r.add_argument("--serial", required=True, metavar="PORT", help="the SBG Ellipse port, e.g. /dev/ttyUSB0, or any pyserial URL "
                   "(socket://127.0.0.1:PORT: `boom-sim serve --imu-tcp PORT`)")
    r.add_argument("--baud", type=int, default=115200)
    r.add_argument("--law", choices=LAW_NAMES, default="nrcdc")
    r.add_argument("--core", choices=("py", "c"), default="py",
                   help="controller core: py (firmware.core) or c (the C99 core, firmware/c, built on first use)")
    r.add_argument("--calibration", metavar="FILE", help="calibration TOML (required: boomctl does not run on the "
                   "built-in defaults; a first one: `boom-bench calibration from-plant PLANT --out FILE`)")
    r.add_argument("--scenario", choices=tuple(REFERENCES), default="lab",
                   help="reference: lab = 0.05 sin(t) rad bench trajectory, field = terrain following")
    r.add_argument("--duration", type=float, default=None, help="seconds (default: until SIGINT/SIGTERM)")
    r.add_argument("--arm", action="store_true", help="be the cab terminal too: OPERATOR_CMD frames on a second "
                   "handle of the bus, one arm key press once STANDBY with no fault (refusal reported, not retried)")
    r.add_argument("--log", metavar="DIR", help="record the run: can.log, imu.sbg, seam.bin, meta.json "
                   "(hal.logdir; `boom-bench replay DIR` re-runs the core over it)")
    r.add_argument("--can-format", choices=tuple(CAN_FORMATS), default="log",
                   help="CAN log format with --log: candump text (log, default), Vector ASC or BLF")
    r.add_argument("--json", dest="stats_json", metavar="PATH",
                   help="also write the end-of-run summary here ('-': only on stdout, the other lines on stderr)")
    retire(r, "--stats-json", "--json")
    r.add_argument("--spin-us", type=int, default=200,
                   help="busy-wait this long before each deadline (0: sleep only, less CPU, more jitter)")
    r.add_argument("--rt-priority", type=int, default=0, metavar="N",
                   help="run the loop under SCHED_FIFO at priority N (1-99; needs root or CAP_SYS_NICE). On a "
                        "shared CPU the default scheduler makes the 1 ms loop wait behind any runnable task")
    r.add_argument("-q", "--quiet", action="count", default=argparse.SUPPRESS,
                   help="no status line on stderr (it is on only when stderr is a terminal)")
    r.add_argument("--status", action="store_true",
                   help="the once-a-second status line on stderr even when it is not a terminal (a log file)")
    r.add_argument("--watchdog", metavar="DEV", help="service this Linux watchdog device (e.g. /dev/watchdog) at "
                   "the end of every clean, on-time tick while the supervisor allows it (not in INIT/SAFE, "
                   "no critical monitor red); disarmed with the magic close only on a clean stop")
    add_common(p, "boomctl")
    return p


def run(args) -> int:
    params: dict[str, float] = {}
    machine_id = 0
    if args.calibration:
        try:
            params, _machine, machine_id = load_identity(args.calibration)
        except (CalibrationError, OSError) as exc:
            print(f"boomctl: {exc}", file=sys.stderr)
            return 2
    if args.duration is not None and not args.duration > 0:
        print(f"boomctl: --duration {args.duration} must be positive", file=sys.stderr)
        return 2
    check_rt_priority(args.rt_priority)
    import serial  # pyserial: imported here so `boomctl --help` works without it

    try:
        bus = open_bus(args.can)
    except BusConfigError as exc:
        print(f"boomctl: {exc}", file=sys.stderr)
        return 2
    port = None
    logdir = None
    wdog = None
    clean_stop = [False]
    old = {}
    closers: list = []
    try:
        try:
            port = serial.serial_for_url(args.serial, baudrate=args.baud, timeout=0)
        except (serial.SerialException, OSError, ValueError) as exc:
            print(f"boomctl: cannot open serial port {args.serial!r}: {exc}", file=sys.stderr)
            return 2
        if not args.calibration:
            print("boomctl: refusing to start without --calibration FILE: the built-in defaults are the lab "
                  "bench's data-sheet values with the ground-clearance monitor off, not a machine's "
                  "calibration (a first one from the data sheet: `boom-bench calibration from-plant PLANT --out "
                  "cal.toml`; then `boom-bench zero` and `identify`)",
                  file=sys.stderr)
            return 2
        core = make_core(params, law=args.law, core=args.core)
        core.set_machine(machine_id)  # ARM needs the I/O node's NODE_INFO to name the calibration's machine
        if core.param_error:
            print(f"boomctl: calibration refused: {core.param_error}", file=sys.stderr)
        kind, ref_args = REFERENCES[args.scenario]
        core.set_reference(kind, **ref_args)
        hal = Hal(bus, port, core.inputs)
        # the valve's command echo may be as late as the status freshness budget allows (hal/valve.py)
        hal.valve.set_echo_tolerance(int(core.p["timeout_valve_us"]) // 2)
        cab = None
        if args.arm:
            cab_bus = open_bus(args.can)  # the cab terminal is another node: its own handle on the bus
            # it reads nothing: only another terminal's OPERATOR_CMD reaches its handle (kernel filter on
            # SocketCAN), so a flood is not drained twice in this process (the HAL counts it)
            accept_only(cab_bus, (P.OPERATOR_CMD.frame_id, P.CTRL_STATUS2.frame_id))  # + the operator nonce
            closers.append(cab_bus.shutdown)
            cab = CabTerminal(cab_bus)
        show = args.status or progress_enabled(args)
        mon = Monitor(core, args.arm, sys.stderr if show else None, cab=cab)
        # before the watchdog opens, so a refusal cannot leave it armed; the imports and set-up above ran
        # at the caller's priority
        sched = set_rt_priority(args.rt_priority)
        if args.watchdog:
            try:
                wdog = LinuxWatchdog(args.watchdog)
            except OSError as exc:
                print(f"boomctl: cannot open watchdog {args.watchdog!r}: {exc}", file=sys.stderr)
                return 2
        # a fresh operator nonce sequence per boot (firmware/nonce.py): a recording from an earlier run replays
        # nonces this one never publishes; the seed goes into the seam log (--log) for boom-bench replay
        app = App(hal, core, on_tick=mon, watchdog=wdog, nonce_seed=int.from_bytes(os.urandom(4), "little"))
        mon.app = app
        if args.log:
            logdir = LogDir(args.log, can_name=can_name(args.can_format),
                            meta={"source": "boomctl", "can": args.can, "serial": args.serial})
            app.on_tick = None
            mon.ops = logdir.attach(app, hal, core, law=args.law, params=params,
                                    reference={"kind": kind, "args": dict(ref_args)})
            app.ops = mon.ops  # overrun notes are recorded too, so a replay sees them between the same ticks
            record = app.on_tick

            def on_tick(now_us: int, record=record, mon=mon) -> None:
                record(now_us)  # the tick's record first, then the operator calls it led to (arm)
                mon(now_us)

            app.on_tick = on_tick
        stop = [False]

        def on_signal(signum, _frame) -> None:
            stop[0] = True

        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, on_signal)
        print(f"controller: law {args.law}, reference {kind}, CAN {args.can!r}, IMU {args.serial}; "
              f"{'until SIGINT/SIGTERM' if args.duration is None else f'{args.duration:g} s'}", flush=True)
        gc.collect()
        gc.freeze()  # start-up objects out of future collections; the tick allocates nothing retained
        loop_error = None
        try:
            stats = app.run_realtime(args.duration, should_stop=lambda: stop[0], spin_us=max(0, args.spin_us))
        except Exception as exc:  # noqa: BLE001 - the loop itself failed (App.step catches the tick's own)
            loop_error = f"{type(exc).__name__}: {exc}"
            print(f"boomctl: the control loop failed: {loop_error}; valve to neutral, disabled", file=sys.stderr)
            core.note_exception(core.last_now_us)
            stats = app.stats
        safe_state(app, mon.ops)
        clean_stop[0] = loop_error is None
        gc.unfreeze()
        doc = {"law": args.law, "reference": kind, "stopped_by_signal": stop[0],
               "mode_at_end": core.mode.name, "faults_at_end": int(core.telemetry.faults),
               "loop": stats.as_dict(), **mon.as_dict(), "hal": hal.counters(), "loop_error": loop_error,
               "sched": sched}
        if args.stats_json == "-":
            emit_json(doc, "-", indent=None, sort_keys=True)  # the summary alone on stdout
        else:
            print(json.dumps(doc, sort_keys=True), flush=True)
            if args.stats_json:
                write_json_atomic(args.stats_json, doc)
        if logdir is not None:
            logdir.close(loop=stats.as_dict(), stopped_by_signal=stop[0])
            print(f"wrote {args.log}", flush=True)
        # exit codes (hal.cliutil): 3 when the run ended on a fault (SAFE latched, or the loop failed)
        return 3 if loop_error is not None or core.mode == Mode.SAFE else 0
    finally:
        if logdir is not None:
            logdir.close()
        for sig, h in old.items():
            signal.signal(sig, h)
        if port is not None:
            port.close()
        if wdog is not None:
            wdog.close(disarm=clean_stop[0])
        for close in closers:
            close()
        bus.shutdown()


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from hal.cliutil import run_cli, setup_logging
    setup_logging(args)
    return run_cli("boomctl", lambda: run(args) if args.cmd == "run" else 2,
                   json_path=getattr(args, "stats_json", None))


if __name__ == "__main__":
    sys.exit(main())
