"""The building blocks of a fault case (host_tools.sim.faults): the design's thresholds the judge checks the
supervisor against, the injections (on the real data path: emulators, sensor models, the controller's own
transport, the loop's clock), the probes that say when a fault became *detectable*, and the ``Case`` record.
The table of cases is host_tools.sim.fault_cases; the runner and judge host_tools.sim.faults.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import can

from firmware.records import Mode
from sim_target.babbler import BabblingNode
from sim_target.faults import FaultKnob
from sim_target.lockstep import Rig

SCENARIO = "field"
CONTROLLER = "nrcdc"
T_INJ_S = 3.0  # the loop has armed at 0.3 s and settled
DURATION_S = 4.5
RESET_DURATION_S = 5.0
# issue 23 item 7: every case that reaches SAFE (or STANDBY after a fault: the valve blocked either way) runs
# on at least this long after it, and the tips are judged over all of it
POST_SAFE_S = 8.0
# the terrain each shipped machine's matrix drives on when --excitation is not given (else the scenario's
# paddy, the paper's 12 m field test: 5.36 deg peak chassis roll). The 24 m trailed machine runs on the
# arable "smooth" class (2 deg): a blocked 24 m boom at 0.7 m touches the paddy's ground at 3.3 deg relative
# roll (rigid: -0.38 m, blocked in STANDBY from power-up: the ground at 3.08 s, whatever the fault), which no
# safe state short of an instant lift can hold; `boom-sim faults --plant field24 --excitation rough` runs it
# there all the same (docs/safety.md section 8)
MACHINE_TERRAIN = {"field24": "smooth"}
PRE_FAULT_MS = 200  # DEGRADED and SAFE starts: the preparing fault goes in this long before the injection
CLEAR_AFTER_S = 0.3  # reset subset: the fault lasts this long
REARM_AFTER_MS = 300  # reset subset: the operator presses arm this long after the accepted reset
BUDGET_MS = 50.0  # design.md: detect and react within 20-50 ms
# field deployment setting: a tip reading below the sensor's 0.23 m install minimum (field_knowledge.md)
# is a near-contact or an echo off the boom structure; either latches SAFE (BOOM_LIMIT)
FIELD_TIP_MIN_M = 0.25
TEST_STROKE_MAX_MS = 1000  # the test stroke's bound: a run may stay in Mode.TEST this long
# the design's stale timeouts (can_and_safety.md 4.5, docs/safety.md), us: the matrix checks the
# supervisor against these, not against its own parameters
DESIGN_TIMEOUT_US = {"stroke_m": 10_000, "p_a_pa": 20_000, "p_b_pa": 20_000, "imu_roll_rad": 25_000,
                     "imu_rate_rad_s": 25_000, "tip_left_m": 150_000, "tip_right_m": 150_000,
                     "valve_spool": 30_000, "op_request": 300_000}
STUCK_WINDOW_US = 30_000  # identical values this long while the valve is commanded (|u| > 1 V)
PLAUS_WINDOW_US = 30_000  # a plausibility error must persist this long
RATE_LIMITS = {"serial_crc_errors": 5, "error_frames": 10, "e2e_errors": 5, "send_failures": 3}
# motion plausibility design (docs/safety.md 4.2): the command sent, through a 25 ms lag, is the expected
# spool; the reported spool minus it, low-passed at 50 ms, must stay within 0.35; with a sustained opening
# (100 ms lag) above 0.3 the joint must not move the other way faster than 0.05 rad/s; each for 15 ms
SPOOL_TAU_S, SPOOL_RES_TAU_S, SPOOL_TOL = 0.025, 0.05, 0.35
# or the reported spool stays within 0.02 of where it was for 100 ms while the expected spool goes more than
# 0.1 beyond it on both sides (a spool frozen near null)
STUCK_MOVE, STUCK_SWING, STUCK_US = 0.02, 0.1, 100_000
# (from 2 s after arming); nor faster than 0.5 rad/s per unit of the expected spool plus 0.2 rad/s
DIR_TAU_S, DIR_MIN, DIR_TOL_RAD_S, MOTION_WINDOW_US = 0.1, 0.3, 0.05, 15_000
FAST_RAD_S, FAST_TOL_RAD_S = 0.5, 0.2
# SAFE: once the spool is back within 5 % of centre the joint is locked (the valve's null leakage lets it creep);
# from then the tips follow the chassis like the rigid boom's, and the check is that the joint holds



# ---- injection helpers ----------------------------------------------------------------------------------

class FailingSendBus:
    """The controller's bus with a transport fault: ``send`` raises ``can.CanError`` while ``failing``;
    ``recv`` raises an exception the HAL does not expect (``RuntimeError``, as a broken python-can backend
    or a closed remote connection can) while ``raising``."""

    def __init__(self, bus: can.BusABC) -> None:
        self._bus = bus
        self.failing = False
        self.failed = 0
        self.raising = False
        # every frame the controller put on the bus (id, data), drained by the judge each tick: what the
        # valve and the log get, whatever the core's output records say
        self.sent: list[tuple[int, bytes]] = []

    def recv(self, timeout: float | None = None):
        if self.raising:
            raise RuntimeError("injected: the bus backend raised an unexpected exception")
        return self._bus.recv(timeout)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.failing:
            self.failed += 1
            raise can.CanOperationError("injected: transmit buffer full")
        self._bus.send(msg, timeout)
        self.sent.append((msg.arbitration_id, bytes(msg.data)))

    def __getattr__(self, name: str):
        return getattr(self._bus, name)


class Override:
    """A sensor model whose reading is replaced by ``value`` from ``start_s`` to ``end_s`` (the emulator
    still encodes and sends it: NaN into the SBG float fields, values at or over the DBC limits)."""

    def __init__(self, model, value: float, start_s: float, end_s: float = math.inf) -> None:
        self.model = model
        self.value = value
        self.start_s, self.end_s = start_s, end_s

    @property
    def knob(self):
        return self.model.knob

    def measure(self, now_us: int) -> float:
        v = self.model.measure(now_us)
        return self.value if self.start_s <= now_us * 1e-6 < self.end_s else v


@dataclass
class Ctx:
    rig: Rig
    t_inj_us: int
    t_clear_us: int
    snap: dict = field(default_factory=dict)
    state: dict = field(default_factory=dict)


# ---- "detectable" definitions ---------------------------------------------------------------------------
# Each returns a probe(ctx, now_us) -> bool, evaluated every tick from the injection on; the first tick it
# holds is the time the fault became detectable.

def stale(*samples: str) -> Callable[[Ctx, int], bool]:
    """The last good sample of any of ``samples`` is older than the design timeout."""
    def probe(ctx: Ctx, now_us: int) -> bool:
        inp = ctx.rig.core.inputs
        return any(now_us - getattr(inp, s).t_us > DESIGN_TIMEOUT_US[s] for s in samples)
    probe.__doc__ = f"age of {'/'.join(samples)} > its timeout ({', '.join(str(DESIGN_TIMEOUT_US[s] // 1000) for s in samples)} ms)"
    return probe


def rejected(*samples: str) -> Callable[[Ctx, int], bool]:
    """The HAL refused a frame of one of ``samples`` (CRC/DataID/sequence, device flag, range)."""
    def probe(ctx: Ctx, now_us: int) -> bool:
        inp = ctx.rig.core.inputs
        return any(getattr(inp, s).rejects > ctx.snap[f"rej_{s}"] for s in samples)
    probe.__doc__ = f"first refused frame of {'/'.join(samples)}"
    return probe


def counted(counter: str) -> Callable[[Ctx, int], bool]:
    """A link-health counter grew by the design threshold since the injection."""
    n = RATE_LIMITS[counter]
    def probe(ctx: Ctx, now_us: int) -> bool:
        return getattr(ctx.rig.core.inputs.link, counter) - ctx.snap[f"link_{counter}"] >= n
    probe.__doc__ = f"{n} {counter.replace('_', ' ')} counted"
    return probe


def delivered(sample: str, pred: Callable[[float], bool], extra_us: int = 0,
              text: str = "") -> Callable[[Ctx, int], bool]:
    """A fresh sample satisfying ``pred`` was accepted, plus ``extra_us`` (a persistence window)."""
    def probe(ctx: Ctx, now_us: int) -> bool:
        key = f"seen_{sample}"
        s = getattr(ctx.rig.core.inputs, sample)
        if key not in ctx.state and s.count > ctx.snap[f"cnt_{sample}"] and pred(s.value):
            ctx.state[key] = now_us
        return key in ctx.state and now_us - ctx.state[key] >= extra_us
    probe.__doc__ = text or f"first faulty {sample} delivered" + (f" + {extra_us // 1000} ms" if extra_us else "")
    return probe


def frozen_while_commanded(*samples: str) -> Callable[[Ctx, int], bool]:
    """Frozen and the valve commanded above 1 V for the stuck window. The window starts at the last sample
    before the injection (the frozen value is that one), and a command at or below 1 V restarts it."""
    def probe(ctx: Ctx, now_us: int) -> bool:
        since = ctx.state.get("cmd_since", min(ctx.snap[f"t_{s_}"] for s_ in samples))
        u_in_effect = ctx.state.get("u_sent", ctx.rig.core.u_prev)  # this tick ran on the previous command
        ctx.state["u_sent"] = ctx.rig.core.u_prev
        if abs(u_in_effect) <= 1.0:
            since = now_us
        ctx.state["cmd_since"] = since
        return now_us - since > STUCK_WINDOW_US
    probe.__doc__ = "frozen while the valve is commanded (abs u > 1 V) for the 30 ms stuck window"
    return probe


def imu_frozen_for_window(ctx: Ctx, now_us: int) -> bool:
    """Roll and gyro both frozen (at their last values before the injection) for the stuck window."""
    return now_us - max(ctx.snap["t_imu_roll_rad"], ctx.snap["t_imu_rate_rad_s"]) > STUCK_WINDOW_US


imu_frozen_for_window.__doc__ = "roll and gyro identical for the 30 ms stuck window (with or without valve motion)"


def _lag(ctx: Ctx, key: str, x: float, tau_s: float) -> float:
    a = 1.0 - math.exp(-1e-3 / tau_s)
    v = ctx.state.get(key, x)
    v += a * (x - v)
    ctx.state[key] = v
    return v


def _persist(ctx: Ctx, key: str, cond: bool, now_us: int) -> bool:
    since = ctx.state.get(key, -1)
    if not cond:
        ctx.state[key] = -1
        return False
    if since < 0:
        ctx.state[key] = since = now_us
    return now_us - since >= MOTION_WINDOW_US


def motion_implausible(ctx: Ctx, now_us: int) -> bool:
    """The design's spool and direction checks, from the commands the core sent (the previous tick's, as
    the valve sees it) and what it received; tracked every tick from the start (``every_tick``)."""
    core = ctx.rig.core
    cmd = core.command
    u = ctx.state.get("u_last", 0.0)
    ctx.state["u_last"] = cmd.u_v / core.u_max if cmd.enable else 0.0
    m = _lag(ctx, "m", u, SPOOL_TAU_S)
    o = _lag(ctx, "o", u, DIR_TAU_S)
    res = _lag(ctx, "res", core.inputs.valve_spool.value - m, SPOOL_RES_TAU_S)
    hit = _persist(ctx, "spool_since", abs(res) > SPOOL_TOL, now_us)
    sp = core.inputs.valve_spool.value
    a = ctx.state.get("sk")  # [reported spool, lowest and highest expected spool since, since us]
    if a is None or abs(sp - a[0]) > STUCK_MOVE:
        ctx.state["sk"] = [sp, m, m, now_us]
    else:
        a[1], a[2] = min(a[1], m), max(a[2], m)
        hit = (now_us - a[3] >= STUCK_US and min(a[2] - a[0], a[0] - a[1]) > STUCK_SWING) or hit
    zd = core.est.zeta_dot
    wrong = (o > DIR_MIN and zd < -DIR_TOL_RAD_S) or (o < -DIR_MIN and zd > DIR_TOL_RAD_S)
    hit = _persist(ctx, "dir_since", wrong, now_us) or hit
    return _persist(ctx, "fast_since", abs(zd) > FAST_RAD_S * abs(m) + FAST_TOL_RAD_S, now_us) or hit


motion_implausible.every_tick = True  # type: ignore[attr-defined]
motion_implausible.__doc__ = ("spool residual (50 ms low-pass) > 0.35, joint rate against a sustained opening "
                              "> 0.3 beyond 0.05 rad/s, or above 0.5 |spool| + 0.2 rad/s, for 15 ms; or the "
                              "spool put for 100 ms while the expected one goes 0.1 beyond it both ways")


def at_injection(ctx: Ctx, now_us: int) -> bool:
    return True


at_injection.__doc__ = "at the injection (the fault is visible in the same tick)"


def any_of(*probes: Callable[[Ctx, int], bool]) -> Callable[[Ctx, int], bool]:
    def probe(ctx: Ctx, now_us: int) -> bool:
        hit = False
        for p in probes:  # evaluate all: stateful probes must see every tick
            hit = p(ctx, now_us) or hit
        return hit
    probe.__doc__ = " or ".join(p.__doc__ or p.__name__ for p in probes)
    return probe


# ---- the matrix ----------------------------------------------------------------------------------------

def _knob(name: str, kind: str, magnitude: float = 0.0) -> Callable[[Ctx], None]:
    def inject(ctx: Ctx) -> None:
        t0 = ctx.t_inj_us * 1e-6
        t1 = ctx.t_clear_us * 1e-6
        for n in name.split("+"):
            ctx.rig.side.set_fault(n, FaultKnob(kind, t0, t1, magnitude))
    return inject


def _e2e(emu: str, fault: str, frames: int) -> Callable[[Ctx], None]:
    def inject(ctx: Ctx) -> None:
        e = getattr(ctx.rig.side, emu)
        e.e2e_fault = fault
        e.e2e_fault_frames = frames
    return inject


def _override(channel: str, value: float) -> Callable[[Ctx], None]:
    def inject(ctx: Ctx) -> None:
        sens = ctx.rig.side.sensors
        setattr(sens, channel, Override(getattr(sens, channel), value, ctx.t_inj_us * 1e-6,
                                        ctx.t_clear_us * 1e-6))
    return inject


def _boom_echo(ctx: Ctx) -> None:
    """The left ultrasonic sees the boom structure: a constant short distance (plus its own noise)."""
    m = ctx.rig.side.sensors.tip_left
    t0, t1 = ctx.t_inj_us * 1e-6, ctx.t_clear_us * 1e-6
    truth = m.read
    plant = ctx.rig.side.plant
    m.read = lambda: 0.18 if t0 <= plant.t_s < t1 else truth()


class Mirrored:
    """A stroke sensor whose polarity flips at ``start_s``: it reads ``span - stroke``, mirrored about the
    reading at the flip (``span`` = twice it), so the signal stays continuous, fresh and in range, and
    every later motion is reported with the wrong sign (the issue's worst case: nothing jumps)."""

    def __init__(self, model, span: float, start_s: float, end_s: float = math.inf) -> None:
        self.model = model
        self.span = span
        self.start_s, self.end_s = start_s, end_s

    @property
    def knob(self):
        return self.model.knob

    def measure(self, now_us: int) -> float:
        v = self.model.measure(now_us)
        return self.span - v if self.start_s <= now_us * 1e-6 < self.end_s else v


def _stroke_flip(ctx: Ctx) -> None:
    sens = ctx.rig.side.sensors
    sens.stroke = Mirrored(sens.stroke, 2.0 * ctx.rig.side.plant.stroke_m, ctx.t_inj_us * 1e-6,
                           ctx.t_clear_us * 1e-6)


def _valve_drive(kind: str, volts: float = 0.0) -> Callable[[Ctx], None]:
    """A drive fault behind the valve's healthy bus interface (sim_target.valve.ValveEmulator.drive)."""
    def inject(ctx: Ctx) -> None:
        v = ctx.rig.side.valve
        v.drive_fault = kind
        v.drive_fault_v = ctx.rig.side.plant.spool * 10.0 if kind == "frozen" else volts
    return inject


def _valve_drive_ok(ctx: Ctx) -> None:
    ctx.rig.side.valve.drive_fault = None


def _sbg(attr: str, value) -> Callable[[Ctx], None]:
    def inject(ctx: Ctx) -> None:
        setattr(ctx.rig.side.sbg, attr, value)
    return inject


def _error_frames(n: int) -> Callable[[Ctx], None]:
    def inject(ctx: Ctx) -> None:
        ctx.rig.side.ionode.inject_error_frames(n)
    return inject


def _bus_off(ctx: Ctx) -> None:
    ctx.rig.side.ionode.inject_bus_off()


def _send_fail(ctx: Ctx) -> None:
    ctx.rig.hal.bus.failing = True


def _send_ok(ctx: Ctx) -> None:
    ctx.rig.hal.bus.failing = False


def _stall(stall_us: int, count: int = 1, every_us: int = 0) -> Callable[[Ctx], None]:
    """The controller process is held (descheduled, GC, kernel) for ``stall_us``, ``count`` times
    ``every_us`` apart: the simulated clock of App.run_realtime jumps, the plant runs on."""
    def inject(ctx: Ctx) -> None:
        for i in range(count):
            ctx.rig.clock.stall_at(ctx.t_inj_us + i * every_us, stall_us)
    return inject


def _recv_raises(ctx: Ctx) -> None:
    ctx.rig.hal.bus.raising = True


def _recv_ok(ctx: Ctx) -> None:
    ctx.rig.hal.bus.raising = False


def _valve_fault(ctx: Ctx) -> None:
    ctx.rig.side.valve.fault_bits |= 1 << 4  # device-internal fault (e.g. spool position deviation)


def _valve_fault_clear(ctx: Ctx) -> None:
    ctx.rig.side.valve.fault_bits &= ~(1 << 4)


BABBLE_LOW_ID = 0x7F0  # no device of the DBC uses it; the lowest priority of the 11-bit IDs
BABBLE_HIGH_ID = 0x000  # the highest priority: wins every arbitration against the DBC's frames
OVER_BUDGET_PER_MS = 48  # 1.5 x the HAL's receive budget each ms: faster than any CAN bus


def _babble(frame_id: int, per_ms: int, outbids: bool = False) -> Callable[[Ctx], None]:
    """A third node joins the bus at the injection and floods it with ``per_ms`` frames each ms. With
    ``outbids`` (an ID above every DBC ID at full load) no other node wins an arbitration while it babbles:
    the emulators' frames never go out and the controller's transmit queue fills (its send fails)."""
    def inject(ctx: Ctx) -> None:
        rig = ctx.rig
        node = BabblingNode(rig.open_node_bus(), frame_id, per_ms, start_us=ctx.t_inj_us, end_us=ctx.t_clear_us)
        rig.side.nodes.append(node)
        ctx.state["babbler"] = node
        ctx.snap["unknown_ids"] = rig.hal.stats.unknown_ids
        ctx.snap["ionode_ok"] = rig.hal.ionode.stats.ok
        if outbids:
            for emu in (rig.side.valve, rig.side.ionode, rig.side.ultrasonic, rig.side.operator):
                emu.arbitration_lost = True
            rig.hal.bus.failing = True
    return inject


def _babble_check(ctx: Ctx, counters: dict) -> tuple[str | None, str]:
    """What the HAL made of the flood: every babbled frame it read dropped as an unknown ID and counted,
    never more than its budget in one poll; within the budget it read all of them as they came."""
    node = ctx.state.get("babbler")
    if node is None or node.sent == 0:
        return "the babbling node sent nothing", ""
    rx = counters["rx"]
    dropped = counters["bus"]["unknown_ids"] - ctx.snap["unknown_ids"]
    note = (f"babbler sent {node.sent} frames ({node.per_ms}/ms), the HAL dropped and counted {dropped} as "
            f"unknown IDs; at most {rx['max_per_poll']} frames per poll (budget {rx['budget']}), "
            f"{rx['budget_hits']} polls at the budget")
    if rx["max_per_poll"] > rx["budget"]:
        return f"a poll handled {rx['max_per_poll']} frames, over the budget of {rx['budget']}", note
    if node.per_ms * 1 <= rx["budget"] - 8:  # room for the legit frames of a tick: all read as they came
        if dropped != node.sent or rx["budget_hits"]:
            return f"within the budget, but {dropped} of {node.sent} babbled frames counted", note
    elif not (rx["budget_hits"] > 0 and rx["max_per_poll"] == rx["budget"] and 0 < dropped < node.sent):
        return f"over the budget, but no poll stopped at it ({rx})", note
    return None, note


def _disarm_and(inject: Callable[[Ctx], None]) -> Callable[[Ctx], None]:
    def both(ctx: Ctx) -> None:
        ctx.rig.ops.disarm()  # a cab terminal key press: STANDBY in the next tick
        inject(ctx)
    return both


def _noop(ctx: Ctx) -> None:
    pass


def _arm_while_red(ctx: Ctx, k: int, errors: list) -> bool:
    """After the disarm and the left tip going silent: an arm press while TIP_LEFT_STALE is red must be
    refused (STANDBY, OpRefused, the reason naming it); one after the tip is back must be accepted."""
    st, core = ctx.state, ctx.rig.core
    k_inj, k_clear = ctx.t_inj_us // 1000, ctx.t_clear_us // 1000
    if k == k_inj + 200:  # the tip has been silent > 150 ms
        ctx.rig.ops.arm()
        st["arm1"] = k + 1
    elif k == st.get("arm1"):
        why = core.arm_reason()
        if core.mode != Mode.STANDBY or not core.telemetry.op_refused or "TIP_LEFT" not in why:
            errors.append(f"arm with TIP_LEFT_STALE red not refused: {core.mode.name}, reason {why!r}")
            return False
        st["refused"] = why
    elif k == k_clear + 300:
        ctx.rig.ops.arm()
        st["arm2"] = k + 1
    elif k == st.get("arm2"):
        if core.mode != Mode.ACTIVE:
            errors.append(f"arm refused after the monitor went green: {core.arm_reason()}")
            return False
        st["seq_done"] = True
    elif st.get("seq_done") and core.mode != Mode.ACTIVE:
        errors.append(f"not ACTIVE after the re-arm: {core.mode.name}")
        return False
    return True


@dataclass(frozen=True)
class Case:
    name: str
    device: str
    fault: str  # taxonomy / class
    expect: str  # designed mode: SAFE, DEGRADED, or ACTIVE (benign)
    inject: Callable[[Ctx], None]
    detect: Callable[[Ctx, int], bool] | None  # None for benign cases
    why: str
    clear: Callable[[Ctx], None] | None = None  # for hooks not bounded by a knob window
    reset: bool = False  # try the operator reset while present (refused) and after clearing (accepted)
    realtime: bool = False  # run through App.run_realtime on a simulated clock (stalls, the watchdog)
    exception: bool = False  # the case makes the tick raise: the app's handler must catch it
    param_error: float = 0.0  # controller parameters: the truth perturbed by +/- this (lockstep.PERTURBED)
    seed: int | None = None  # the run's seed (default: run_case's)
    operator_seq: Callable[[Ctx, int, list], bool] | None = None  # key presses after tick k; False ends the run
    post: Callable[[Ctx, dict], tuple[str | None, str]] | None = None  # after the run: (error, note) from counters
    # the mode the fault meets (issue 23 item 11): ACTIVE (armed at 0.3 s, the default); STANDBY (never armed,
    # the operator's presses are the case's own); INIT (injected from power-up, never armed by the rig);
    # DEGRADED (the left tip silenced 200 ms before the injection); SAFE (a stroke dropout latched SAFE
    # 200 ms before the injection, and not reset); POWERUP (injected from power-up, the rig arms at 0.3 s as
    # usual: a calibration's own fault)
    start: str = "ACTIVE"  # or DISARMED: armed at 0.3 s, disarmed 200 ms before the injection (STANDBY)
    # the detection this case needs is not on main yet: the judge runs it and reports it separately
    # (``"pending": true`` and this reason in the JSON), never counted as passing nor as failing the matrix
    pending: str | None = None
    # pending on some machines only: ((machine, reason), ...) for an open defect found on that machine
    pending_on: tuple[tuple[str, str], ...] = ()
    clear_after_s: float | None = None  # the fault lasts this long (default CLEAR_AFTER_S; with clear or reset)
    calibration: Callable[[dict], None] | None = None  # edits the run's calibration (a user's file)
    duration_s: float | None = None  # the run at least this long (a slow fault; default DURATION_S)
    budget_ms: float | None = None  # the reaction budget (default BUDGET_MS; a test stroke's bound)
    setup: Callable[[Ctx], None] | None = None  # after the rig is built, before the first tick




# ---- sequences and the modes around ACTIVE (issue 23 item 11) -------------------------------------------

class Warped:
    """A sensor model whose reading becomes ``fn(reading, seconds since start_s)`` from ``start_s`` to
    ``end_s``: a lie that grows slowly, a scale error, a drift. The emulator still encodes and sends it,
    fresh and in range, with a valid status."""

    def __init__(self, model, fn: Callable[[float, float], float], start_s: float, end_s: float = math.inf) -> None:
        self.model = model
        self.fn = fn
        self.start_s, self.end_s = start_s, end_s

    @property
    def knob(self):
        return self.model.knob

    @knob.setter
    def knob(self, k) -> None:
        self.model.knob = k

    def measure(self, now_us: int) -> float:
        v = self.model.measure(now_us)
        t = now_us * 1e-6
        return self.fn(v, t - self.start_s) if self.start_s <= t < self.end_s else v


def _warp(channel: str, fn: Callable[[float, float], float]) -> Callable[[Ctx], None]:
    def inject(ctx: Ctx) -> None:
        sens = ctx.rig.side.sensors
        setattr(sens, channel, Warped(getattr(sens, channel), fn, ctx.t_inj_us * 1e-6, ctx.t_clear_us * 1e-6))
    return inject


def _plant_gain(factor: float) -> Callable[[Ctx], None]:
    """The valve's true flow gain times ``factor`` (a bigger valve fitted, a spool that opens more per volt):
    the loop's gain rises by it with the calibration unchanged."""
    def inject(ctx: Ctx) -> None:
        pl = ctx.rig.side.plant
        pl.kv *= factor
        pl.rebuild()
    return inject


def _hold_leak(factor: float) -> Callable[[Ctx], None]:
    """A failed piston seal: the held cylinder's chambers leak into each other at ``factor`` x the set's
    lumped leakage on top of what the machine's hold lets through (sim_target.plant "Hold")."""
    def inject(ctx: Ctx) -> None:
        pl = ctx.rig.side.plant
        pl.hold_leakage_m3_s_pa = factor * pl.p["leakage_m3_s_pa"]
        pl.rebuild()
    return inject


def _no_lift(inject: Callable[[Ctx], None]) -> Callable[[Ctx], None]:
    """``inject`` on a machine whose main lift does not answer (for the harness's own check)."""
    def both(ctx: Ctx) -> None:
        side = ctx.rig.side
        side.emulators = tuple(e for e in side.emulators if e is not side.lift)  # the lift stops where it is
        inject(ctx)
    return both


class CyclicNode:
    """A further node on the bus sending ``codec`` frames every ``period_us`` with its own E2E counter,
    ``values`` (a tuple or a callable of now_us), from ``start_us`` to ``end_us``: a second I/O node, a second
    cab terminal, a second commander of the valve."""

    def __init__(self, bus, codec, values, period_us: int, start_us: int, end_us: int, counter0: int = 7) -> None:
        from hal.e2e import E2ESender
        self.bus = bus
        self.codec = codec
        self.values = values
        self.sender = E2ESender(codec.data_id) if codec.data_id else None
        if self.sender is not None:  # its own alive counter, out of phase with the legitimate sender's (in phase,
            self.sender.counter = counter0 % 15  # every frame of the pair is a REPEATED one: never used, never seen)
        self.next_us = start_us
        self.period_us = period_us
        self.end_us = end_us
        self.msg = can.Message(arbitration_id=codec.frame_id, is_extended_id=False, data=bytearray(codec.length))
        self.sent = 0

    def step(self, now_us: int) -> None:
        if now_us < self.next_us or now_us >= self.end_us:
            return
        self.next_us = now_us + self.period_us
        vals = self.values(now_us) if callable(self.values) else self.values
        data = self.msg.data
        self.codec.encode_into(data, vals)
        if self.sender is not None:
            self.sender.protect(data)
        try:
            self.bus.send(self.msg, timeout=0)
            self.sent += 1
        except (can.CanError, OSError):
            pass


def _node(codec_name: str, values, period_us: int | None = None) -> Callable[[Ctx], None]:
    def inject(ctx: Ctx) -> None:
        from hal import protocol as P
        c = P.CODECS[codec_name]
        node = CyclicNode(ctx.rig.open_node_bus(), c, values, period_us or c.cycle_us, ctx.t_inj_us, ctx.t_clear_us)
        ctx.rig.side.nodes.append(node)
        ctx.state["node"] = node
    return inject


def _node_sent(ctx: Ctx, counters: dict) -> tuple[str | None, str]:
    node = ctx.state.get("node")
    if node is None or node.sent == 0:
        return "the second node sent nothing", ""
    return None, f"the second node sent {node.sent} frames"


class OperatorRecorder:
    """A node that records the cab terminal's OPERATOR_CMD frames off the bus (an attacker's logger), and
    replays a recorded press (the NONE before it and the press frame) on request."""

    def __init__(self, bus) -> None:
        self.bus = bus
        self.frames: list[bytes] = []
        self.pairs: dict[int, tuple[bytes, bytes]] = {}
        self.replayed = 0

    def step(self, now_us: int) -> None:
        from hal import protocol as P
        c = P.OPERATOR_CMD
        while True:
            m = self.bus.recv(0)
            if m is None:
                break
            if m.arbitration_id != c.frame_id:
                continue
            data = bytes(m.data)
            req = int(c.decode(data)[c.index("Request")])
            if req and self.frames and int(c.decode(self.frames[-1])[c.index("Request")]) == 0:
                self.pairs.setdefault(req, (self.frames[-1], data))
            self.frames.append(data)
            del self.frames[:-4]

    def replay(self, request: int) -> bool:
        from hal import protocol as P
        pair = self.pairs.get(request)
        if pair is None:
            return False
        for data in pair:
            self.bus.send(can.Message(arbitration_id=P.OPERATOR_CMD.frame_id, is_extended_id=False, data=data))
        self.replayed += 1
        return True


def _recorder(ctx: Ctx) -> OperatorRecorder:
    rec = ctx.state.get("recorder")
    if rec is None:
        rec = ctx.state["recorder"] = OperatorRecorder(ctx.rig.open_node_bus())
        ctx.rig.side.nodes.append(rec)
    return rec


def _replay(request: int) -> Callable[[Ctx], None]:
    def inject(ctx: Ctx) -> None:
        if not _recorder(ctx).replay(request):
            ctx.state["replay_missing"] = request
    return inject


def _replayed(ctx: Ctx, counters: dict) -> tuple[str | None, str]:
    if ctx.state.get("replay_missing") is not None:
        return f"no recorded press of request {ctx.state['replay_missing']} to replay", ""
    return None, f"replayed a recorded press pair ({ctx.state['recorder'].replayed}x)"


def arm_pressed(ctx: Ctx, now_us: int) -> bool:
    """From the first arm key press after the injection (the test stroke then runs before ACTIVE)."""
    return ctx.state.get("armed_at") is not None and now_us >= ctx.state["armed_at"]


arm_pressed.__doc__ = "at the first arm press after the fault (a latent fault shows only when the valve moves)"


def lie_beyond(channel: str, bound: float, growth_per_s: float) -> Callable[[Ctx, int], bool]:
    """A slowly growing lie (``growth_per_s`` from the injection) exceeds ``bound``: the cross-check's
    design bound (docs/safety.md)."""
    def probe(ctx: Ctx, now_us: int) -> bool:
        return (now_us - ctx.t_inj_us) * 1e-6 * growth_per_s >= bound
    probe.__doc__ = f"{channel} lie beyond {bound} (growing {growth_per_s}/s)"
    return probe


def _presses(at_ms: tuple[tuple[int, str], ...], until_active: bool = False
             ) -> Callable[[Ctx, int, list], bool]:
    """Operator key presses at ms after the injection (``"arm"``, ``"reset"``, ``"disarm"``), each judged in
    the tick after it: before the case's clear none may take the boom to ACTIVE; after the clear the last
    ``arm`` must (``until_active``: ACTIVE to the end from then). Records the first arm press for
    ``arm_pressed``."""
    def seq(ctx: Ctx, k: int, errors: list) -> bool:
        st, core = ctx.state, ctx.rig.core
        k_inj, k_clear = ctx.t_inj_us // 1000, ctx.t_clear_us // 1000
        if core.mode == Mode.SAFE:
            st["was_safe"] = True
        for dt, what in at_ms:
            if k == k_inj + dt:
                getattr(ctx.rig.ops, what)()
                if what == "reset":
                    st["resets"] = st.get("resets", 0) + 1  # an operator reset: SAFE may be left after it
                if what == "arm" and st.get("armed_at") is None:
                    st["armed_at"] = (k + 1) * 1000
                st.setdefault("presses", []).append((k + 1, what))
        for kk, what in st.get("presses", []):
            if k == kk:
                m = core.mode
                if kk < k_clear and m in (Mode.ACTIVE, Mode.DEGRADED):
                    errors.append(f"{what} press with the fault present took the boom to {m.name} at "
                                  f"t={k / 1e3:.3f} s")
                    return False
                if what == "reset" and kk < k_clear and m == Mode.TEST and st.get("was_safe"):
                    st["test_from"] = k  # accepted into the test stroke: the valve's motion must find the fault
                elif what == "reset" and kk < k_clear and m != Mode.SAFE and st.get("was_safe"):
                    errors.append(f"reset accepted with the fault present ({m.name}) at t={k / 1e3:.3f} s")
                    return False
                if what in ("arm", "reset") and kk < k_clear:
                    st["refused"] = (st.get("refused") or "") + f"{what}: {core.arm_reason() or m.name}; "
        t0 = st.get("test_from")
        if t0 is not None and k < k_clear:
            # a reset with a latent fault (invisible at u = 0, every monitor green) starts the test stroke: it
            # must fail, back to SAFE, within its bound, and name the cause (TestStrokeResult)
            if core.mode == Mode.SAFE:
                st["test_from"] = None
                st["refused"] = (st.get("refused") or "") + f"reset: test stroke {core.telemetry.test_stroke.name}; "
            elif core.mode != Mode.TEST or k - t0 > TEST_STROKE_MAX_MS:
                errors.append(f"a reset with the fault present: {core.mode.name} {k - t0} ms into the test stroke "
                              f"(at t={k / 1e3:.3f} s), not SAFE again")
                return False
        last = max((kk for kk, w in st.get("presses", []) if w == "arm"), default=None)
        test = getattr(Mode, "TEST", None)  # the supervised test stroke runs before ACTIVE (1 s bound)
        if (last is not None and k == st.get("k_check", last) and until_active and test is not None
                and core.mode == test and k < last + 1000):
            st["k_check"] = k + 1
        elif last is not None and k == st.get("k_check", last) and len(st["presses"]) == len(at_ms):
            if not until_active:
                st["seq_done"] = True
            elif core.mode in (Mode.ACTIVE, Mode.DEGRADED):
                st["seq_done"] = True
                st["k_active"] = k
            else:
                errors.append(f"arm refused after the fault cleared: {core.arm_reason()} ({core.mode.name})")
                return False
        if until_active and st.get("k_active") is not None and core.mode not in (Mode.ACTIVE, Mode.DEGRADED):
            errors.append(f"not ACTIVE after the re-arm: {core.mode.name} at t={k / 1e3:.3f} s")
            return False
        return True
    return seq


def _arm_until_accepted(first_ms: int = 300, every_ms: int = 500, presses: int = 12
                        ) -> Callable[[Ctx, int, list], bool]:
    """The operator presses arm ``first_ms`` after the injection and again every ``every_ms`` while it is refused
    for another reason than the latent fault (the unsteered boom hanging below tip_min_m on the chassis: a
    BOOM_LIMIT refusal), at most ``presses`` times: the first accepted press (TEST in the next tick) is
    ``armed_at`` (``arm_pressed``), and the test stroke must then find the fault."""
    def seq(ctx: Ctx, k: int, errors: list) -> bool:
        st, core = ctx.state, ctx.rig.core
        k0 = ctx.t_inj_us // 1000 + first_ms
        if st.get("armed_at") is None and k >= k0 and (k - k0) % every_ms == 0 and (k - k0) // every_ms < presses:
            if core.mode == Mode.STANDBY:
                ctx.rig.ops.arm()
                st["press_k"] = k + 1
            elif st.get("press_k") is None:
                errors.append(f"{core.mode.name} before the first arm press at t={k / 1e3:.3f} s")
                return False
        if k == st.get("press_k"):
            if core.mode == Mode.TEST:
                st["armed_at"] = k * 1000
                st["seq_done"] = True
            elif core.mode in (Mode.ACTIVE, Mode.DEGRADED):
                errors.append(f"an arm press with a latent fault went to {core.mode.name} without a test stroke")
                return False
            else:
                st["refused"] = (st.get("refused") or "") + f"arm: {core.arm_reason() or core.mode.name}; "
        return True
    return seq


def _terrain(name: str, **kw) -> Callable[[Ctx], None]:
    """Setup: the run drives on the terrain class ``name`` (sim_target.excitation, seeded as the run) with
    ``kw`` overriding its events (e.g. the slope change's start), the plant restarted at rest on it."""
    def setup(ctx: Ctx) -> None:
        from sim_target.excitation import make_excitation
        side = ctx.rig.side
        pl = side.plant
        exc = make_excitation(name, seed=ctx.rig.cfg.seed, half_span_m=pl.p["half_span_m"], **kw)
        side.excitation = pl.exc = exc
        phi, phid, _, _ = exc.at_index(0)
        pl.th = pl.be = phi
        pl.thd = pl.bed = phid
        pl._bk = -1
    return setup


def _both(*injects: Callable[[Ctx], None]) -> Callable[[Ctx], None]:
    def inject(ctx: Ctx) -> None:
        for f in injects:
            f(ctx)
    return inject
