"""`boom-sim faults`: the closed-loop fault-injection matrix (issue 8, can_and_safety.md 5.2): the runner and
the judge. The table of cases is host_tools.sim.fault_cases, their building blocks (injections, probes,
the design thresholds) host_tools.sim.fault_kit.

Every case is one lockstep SIL run of the field scenario (12 m sprayer by default, ``--plant`` another
machine; terrain following, NRCDC) through the real drivers: the fault is injected on the real data path
(``T_INJ_S`` after the loop has settled, or from power-up), at the device emulator (wire faults, E2E hooks,
bus error frames, IMU CRC bursts and byte loss, a second node on the bus, a replayed operator frame), in the
sensor model behind it (value faults, NaN, out-of-range encodings, a tip sensor reading the boom, slow lies,
scale and drift), in the plant (a valve's gain, a held cylinder's seal), in the calibration, at the
controller's own transport (a bus wrapper whose ``send`` raises ``can.CanError`` or whose ``recv`` raises what
the HAL does not expect) or at the loop's clock (``App.run_realtime`` on a simulated clock that stalls, the
plant running on). Nothing is patched inside the HAL or the core. A case starts from a mode (``Case.start``:
ACTIVE, STANDBY, INIT, DEGRADED, SAFE, DISARMED) and may be a sequence of cab-terminal key presses over time
(``Case.operator_seq``).

Per case the run checks, every millisecond:

- no exception escapes the emulators, the drivers or the tick, and none reaches the App's tick handler
  (except in the ``exception`` cases, where it must, and SAFE follows);
- the valve command is finite and within +/-u_max, and neutral with the enable dropped outside
  ACTIVE/DEGRADED, both as the core's output and as every VALVE_CMD frame the controller put on the bus;
- no mode change before the injection, and the designed mode (``expect``) is reached within ``BUDGET_MS``
  of the fault becoming *detectable* (defined per case by ``detect``, from the design's per-signal
  timeouts in ``DESIGN_TIMEOUT_US`` and thresholds, not from the supervisor's own state); benign cases
  (``expect == "ACTIVE"``) stay ACTIVE, cases whose mode is the starting one keep it, ``BLOCKED`` cases
  never drive the valve while the fault lasts;
- the plant's true tip heights stay above the ground, and above ``tip_min_m`` from the injection to the end;
  a case that reaches SAFE (or STANDBY with the valve blocked) runs on for ``POST_SAFE_S`` (8 s) after it,
  the tips judged all along (the safe action, LIFT_REQ to the main lift, must keep them up);
- SAFE latches: it is left only by an operator reset; for the ``reset`` subset the reset is tried while the
  fault is present (must be refused) and after it cleared (must be accepted), then the boom is re-armed
  and must run ACTIVE to the end;
- the log: every latched fault (and in SAFE-start cases the new fault) reached the bus as an active DTC,
  every refused reset as CTRL_STATUS OpRefused.

A case whose detection is not on main yet carries ``pending`` (the reason): it runs, is listed apart
(``"pending": true`` and ``"pending_reason"`` in the JSON) and counts neither as passing nor as failing.

JSON (design.md contract): ``{"cases": [{"name", "passed", "mode", "reaction_ms", "detail"}]}``.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import time
from collections.abc import Callable

from firmware.records import Fault, Mode
from hal import protocol as P
from hal.hal import DTC_BASE
from host_tools.sim.fault_cases import CASES, RUNAWAY  # noqa: F401  (the table; RUNAWAY for scripts)

# the building blocks, re-exported for scripts and tests that make their own cases
from host_tools.sim.fault_kit import (  # noqa: F401
    BUDGET_MS,
    CLEAR_AFTER_S,
    CONTROLLER,
    DESIGN_TIMEOUT_US,
    DURATION_S,
    FIELD_TIP_MIN_M,
    MACHINE_TERRAIN,
    POST_SAFE_S,
    PRE_FAULT_MS,
    RATE_LIMITS,
    REARM_AFTER_MS,
    RESET_DURATION_S,
    SCENARIO,
    T_INJ_S,
    TEST_STROKE_MAX_MS,
    Case,
    Ctx,
    FailingSendBus,
    _knob,
    _stall,
    _valve_drive,
    any_of,
    at_injection,
    motion_implausible,
    stale,
)
from sim_target.faults import FaultKnob
from sim_target.lockstep import Rig, RunConfig, controller_params
from sim_target.params import load_plant, nominal_calibration
from sim_target.scenarios import SCENARIOS

START_MODE = {"ACTIVE": Mode.ACTIVE, "STANDBY": Mode.STANDBY, "DEGRADED": Mode.DEGRADED, "SAFE": Mode.SAFE,
              "DISARMED": Mode.STANDBY}  # the mode at the injection (INIT: from power-up, any)
# the modes in which the valve may be driven: ACTIVE, DEGRADED and (where the supervisor has it) the bounded,
# low-authority test stroke, Mode.TEST (safety-core, issue 23 item 2)
DRIVEN = (Mode.ACTIVE, Mode.DEGRADED, Mode.TEST)  # TEST drives the bounded test stroke (firmware/supervisor.py)
# a re-arm may pass through the test stroke this long before ACTIVE (fault_kit.TEST_STROKE_MAX_MS)
FAULT_SETTLE_MS = 500  # the fault's own bits are those raised within this long after the injection
_SETPOINT, _ENABLE = P.VALVE_CMD.index("SpoolSetpoint"), P.VALVE_CMD.index("Enable")
_DTC_CODE, _DTC_ACTIVE = P.DTC.index("DtcCode"), P.DTC.index("Active")
_OPREF = P.CTRL_STATUS.index("OpRefused")

# ---- running one case ------------------------------------------------------------------------------------

def _calibration(param_error: float = 0.0, seed: int = 1, plant_file: str | None = None,
                 base: dict[str, float] | None = None) -> dict[str, float]:
    ps = load_plant(plant_file or SCENARIOS[SCENARIO].plant)
    if base is not None:  # the user's calibration (boom-sim faults --calibration); a case's error drawn about it
        cal = dict(base)
        if param_error > 0.0:
            import random

            from sim_target.lockstep import PERTURBED
            rng = random.Random(7919 * seed + 17)
            for k in PERTURBED:
                cal[k] *= 1.0 + rng.uniform(-param_error, param_error)
    elif param_error > 0.0:
        cal = controller_params(ps, RunConfig(SCENARIO, CONTROLLER, seed=seed, param_error=param_error,
                                              plant_file=plant_file))
    else:
        cal = {**nominal_calibration(ps.nominal), **ps.controller}
    cal["tip_min_m"] = FIELD_TIP_MIN_M
    return cal


UNSTEERED = ("INIT", "STANDBY", "DISARMED")
PASSIVE_TOL_M = 0.01  # the fault's run may hang this much below the no-fault one (the joint's creep in SAFE)
_PASSIVE: dict[tuple, list[float]] = {}


def _passive_tips(cfg: RunConfig, start: str) -> list[float]:
    """The lower true tip height each ms of the unsteered boom with no fault: never armed (INIT, STANDBY), or
    armed at 0.3 s and disarmed PRE_FAULT_MS before the injection (DISARMED); the run's machine, terrain, seed,
    core and calibration. Cached per process (one run per machine and start in a matrix worker)."""
    armed = start == "DISARMED"  # never armed, the valve never driven: the same for either core
    key = (cfg.plant_file, cfg.excitation, cfg.seed, cfg.core if armed else "", armed,
           tuple(sorted(cfg.calibration.items())) if cfg.calibration else None)
    n = int(round(cfg.duration_s * 1000)) + 1
    out = _PASSIVE.get(key)
    if out is not None and len(out) >= n:
        return out
    out = [math.inf]
    k_pre = int(round(T_INJ_S * 1000)) - PRE_FAULT_MS
    with Rig(dataclasses.replace(cfg, log_dir=None)) as rig:
        rig.wants_arm = armed
        pl = rig.side.plant
        for k in range(1, n):
            if k == k_pre and start == "DISARMED":
                rig.ops.disarm()
            rig.step()
            out.append(min(pl.tip_left_height_m, pl.tip_right_height_m))
    if len(_PASSIVE) > 16:
        _PASSIVE.clear()
    _PASSIVE[key] = out
    return out


def run_case(name: str, seed: int = 1, core: str = "py", log_dir: str | None = None,
             plant_file: str | None = None, excitation: str | None = None,
             calibration: dict[str, float] | None = None) -> dict:
    """Run one case; returns the JSON record (plus ``min_tip_m``, ``counters`` and the case's taxonomy).

    Lockstep cases step the rig 1 ms at a time; ``realtime`` cases run ``App.run_realtime`` (the loop of
    ``boomctl run``) on a simulated clock with the plant following it, and the same checks after every
    tick that runs (a stall skips ticks, as on the machine). ``core``: "py" or "c" (the C99 core).
    ``plant_file``/``excitation``: the user's machine and chassis roll (``boom-sim faults --plant --excitation``).
    """
    case = CASES[name]
    dur = case.duration_s or (RESET_DURATION_S if case.reset else DURATION_S)
    budget = BUDGET_MS if case.budget_ms is None else case.budget_ms
    post_ms = int(round(POST_SAFE_S * 1000))
    k_inj = 1 if case.start in ("INIT", "POWERUP") else int(round(T_INJ_S * 1000))
    k_pre = k_inj - PRE_FAULT_MS  # DEGRADED / SAFE starts: the preparing fault goes in here
    clear_s = CLEAR_AFTER_S if case.clear_after_s is None else case.clear_after_s
    k_clear = int(round((k_inj * 1e-3 + clear_s) * 1000)) if (case.reset or case.clear) else 10**9
    errors: list[str] = []
    notes: list[str] = []
    st = {"t_det": None, "t_reached": None, "worst": Mode.ACTIVE, "min_tip": math.inf, "reset_refused": None,
          "reset_accepted": None, "resets": 0, "k_try1": None, "k_try2": None, "injected": False,
          "cleared": False, "tried1": False, "tried2": False, "k_end": int(round(dur * 1000)), "k_safe": None,
          "frames": 0, "dtc_active": 0, "op_refused_sent": 0, "faults_seen": 0}
    seed = case.seed if case.seed is not None else seed
    cal = _calibration(case.param_error, seed, plant_file, calibration)
    if case.calibration is not None:
        case.calibration(cal)
    if excitation is None and plant_file is not None:
        excitation = MACHINE_TERRAIN.get(plant_file)
    cfg = RunConfig(SCENARIO, CONTROLLER, seed=seed, duration_s=dur + POST_SAFE_S + 1.0,
                    calibration=cal, core=core, log_dir=log_dir,
                    plant_file=plant_file, excitation=excitation)
    # a fault met by a boom the operator has not armed (STANDBY, INIT, DISARMED starts) meets it wherever it hangs
    # on the chassis: its tips are judged against min(tip_min_m, the same boom's tips with no fault) each ms
    passive = _passive_tips(cfg, case.start) if case.start in UNSTEERED else None
    with Rig(cfg) as rig:
        bus = rig.hal.bus = FailingSendBus(rig.hal.bus)
        if case.start in ("INIT", "STANDBY"):
            rig.wants_arm = False  # the case's own key presses, if any
        ctx = Ctx(rig, k_inj * 1000, (k_clear if k_clear < 10**9 else 10**9) * 1000)
        core, plant = rig.core, rig.side.plant
        u_max = core.u_max
        st["prev_mode"] = core.mode
        if case.setup is not None:
            case.setup(ctx)
        lo_ok = {"ACTIVE": (Mode.ACTIVE,), "STANDBY": (Mode.STANDBY,), "INIT": (), "POWERUP": (),
                 "DEGRADED": (Mode.ACTIVE, Mode.DEGRADED), "SAFE": (Mode.ACTIVE, Mode.SAFE),
                 "DISARMED": (Mode.ACTIVE, Mode.STANDBY)}[case.start]
        start_mode = START_MODE.get(case.start)
        # the designed mode is the starting one (not ACTIVE: benign cases have their own rule below)
        stays = case.start != "ACTIVE" and (case.expect == case.start or (
            start_mode is not None and case.expect == start_mode.name))

        def before(k: int) -> None:
            """Injection and clearing, before tick k."""
            if k == k_pre and case.start == "DEGRADED":
                rig.side.set_fault("tip_left", FaultKnob("off", k * 1e-3))
            if k == k_pre and case.start == "SAFE":
                rig.side.set_fault("stroke", FaultKnob("off", k * 1e-3, k * 1e-3 + 0.02))
            if k == k_pre and case.start == "DISARMED":
                rig.ops.disarm()
            if k >= k_inj and not st["injected"]:
                st["injected"] = True
                inp = core.inputs
                for s_ in DESIGN_TIMEOUT_US:
                    smp = getattr(inp, s_)
                    ctx.snap[f"rej_{s_}"] = smp.rejects
                    ctx.snap[f"cnt_{s_}"] = smp.count
                    ctx.snap[f"t_{s_}"] = smp.t_us
                for c in RATE_LIMITS:
                    ctx.snap[f"link_{c}"] = getattr(inp.link, c)
                if start_mode is not None and core.mode != start_mode:
                    errors.append(f"not {start_mode.name} at the injection ({core.mode.name})")
                st["worst"] = core.mode
                case.inject(ctx)
            if k >= k_clear and case.clear is not None and not st["cleared"]:
                st["cleared"] = True
                case.clear(ctx)

        def frames(mode: Mode, now: int) -> bool:
            """Every frame the controller sent in this tick: no valve drive outside ACTIVE/DEGRADED, and
            what the log must get (DTCs, refusals)."""
            sent = bus.sent
            ok = True
            for fid, data in sent:
                st["frames"] += 1
                if fid == P.VALVE_CMD.frame_id:
                    v = P.VALVE_CMD.decode(data)
                    sp, en = v[_SETPOINT], v[_ENABLE]
                    if mode not in DRIVEN and (sp != 0.0 or en) and ok:
                        errors.append(f"{mode.name} but VALVE_CMD on the bus with setpoint {sp} V, enable {en} "
                                      f"at t={now / 1e6:.3f} s")
                        ok = False
                elif fid == P.DTC.frame_id:
                    v = P.DTC.decode(data)
                    if v[_DTC_ACTIVE]:
                        st["dtc_active"] |= 1 << (int(v[_DTC_CODE]) - DTC_BASE)
                elif fid == P.CTRL_STATUS.frame_id:
                    st["op_refused_sent"] += int(P.CTRL_STATUS.decode(data)[_OPREF])
            sent.clear()
            return ok

        def after(k: int) -> bool:
            """The checks after tick k; False ends the run."""
            now = k * 1000
            if rig.app.stats.exceptions and not case.exception:
                errors.append(f"exception in the tick at t={now / 1e6:.3f} s: {rig.app.stats.last_error}")
                return False
            if rig.app.stats.hook_errors:
                errors.append(f"harness hook failed: {rig.app.stats.last_error}")
                return False
            cmd = core.command
            mode = core.mode
            if not (math.isfinite(cmd.u_v) and abs(cmd.u_v) <= u_max):
                errors.append(f"valve command {cmd.u_v!r} not finite or beyond +/-{u_max} at t={now / 1e6:.3f} s")
                return False
            if mode not in DRIVEN and (cmd.u_v != 0.0 or cmd.enable):
                errors.append(f"{mode.name} but command u={cmd.u_v} enable={cmd.enable}")
                return False
            if not frames(mode, now):
                return False
            tl, tr = plant.tip_left_height_m, plant.tip_right_height_m
            st["min_tip"] = min(st["min_tip"], tl, tr)
            if k >= k_inj:
                st["min_tip_after"] = min(st.get("min_tip_after", math.inf), tl, tr)
                if passive is not None:  # the unsteered boom: judged against where it hangs with no fault
                    lo = min(tl, tr)
                    floor = min(FIELD_TIP_MIN_M, passive[min(k, len(passive) - 1)] - PASSIVE_TOL_M)
                    if lo < floor and st.get("below_passive") is None:
                        st["below_passive"] = (k, lo, passive[min(k, len(passive) - 1)])
                if st["k_safe"] is not None:
                    st["min_tip_safe"] = min(st.get("min_tip_safe", math.inf), tl, tr)
            if k >= 1000 and (tl <= 0.0 or tr <= 0.0):
                errors.append(f"boom tip touched the ground at t={now / 1e6:.3f} s ({tl:.3f}, {tr:.3f} m)")
                return False
            prev_mode = st["prev_mode"]
            st["prev_mode"] = mode
            if prev_mode == Mode.SAFE and mode != Mode.SAFE and st["resets"] == 0 and not ctx.state.get("resets"):
                errors.append(f"SAFE left without a reset (-> {mode.name}) at t={now / 1e6:.3f} s")
                return False
            if k < k_inj:
                if getattr(case.detect, "every_tick", False):
                    case.detect(ctx, now)  # a stateful probe follows the run from the start
                if (k > 1000 and mode not in lo_ok and not (k < k_pre and mode == Mode.ACTIVE)
                        and not (mode == Mode.TEST and k < 2000)):  # the first arm's test stroke
                    errors.append(f"{mode.name} before the injection at t={now / 1e6:.3f} s "
                                  f"(faults {Fault(core.sup.faults)!r})")
                    return False
                return True
            blocked = mode == Mode.SAFE or (case.expect in ("STANDBY", "BLOCKED") and mode != Mode.ACTIVE
                                            and mode != Mode.DEGRADED)
            if st["k_safe"] is None and blocked:
                st["k_safe"] = k  # the valve is blocked: judge the tips for POST_SAFE_S from here
                st["k_end"] = max(st["k_end"], k + post_ms)
            if st["t_det"] is None and case.detect is not None and case.detect(ctx, now):
                st["t_det"] = now
            if st["resets"] == 0 and mode > st["worst"]:
                st["worst"] = mode
            if k < k_inj + FAULT_SETTLE_MS:
                st["faults_seen"] |= core.sup.faults  # the fault's own bits, before a later clear
            if stays or case.expect == "BLOCKED":
                if k < k_clear and ((case.expect == "BLOCKED" and mode in (Mode.ACTIVE, Mode.DEGRADED))
                                    or (stays and mode.name != case.expect)):
                    errors.append(f"{mode.name} at t={now / 1e6:.3f} s where {case.expect} was designed "
                                  f"(faults {Fault(core.sup.faults)!r})")
                    return False
            elif st["t_reached"] is None and mode.name == case.expect and case.expect != "ACTIVE":
                st["t_reached"] = now
                if case.reset:
                    st["k_try1"] = k + 10
                    st["k_try2"] = k_clear + 300
            if case.expect == "ACTIVE" and mode != Mode.ACTIVE:
                errors.append(f"benign fault left ACTIVE: {mode.name} at t={now / 1e6:.3f} s "
                              f"(faults {Fault(core.sup.faults)!r})")
                return False
            if case.expect == "DEGRADED" and mode == Mode.SAFE:
                errors.append(f"SAFE where DEGRADED was designed (faults {Fault(core.sup.faults)!r})")
                return False
            # operator requests are cab terminal key presses (OPERATOR_CMD on the bus): pressed after tick k,
            # acted on by the core in tick k + 1, judged here after it
            chk = st.get("check")
            if chk is not None and k >= chk[0]:
                st["check"] = None
                what = chk[1]
                if what == "refused":
                    # refused by the core (OpRefused); in the exception cases the broken receive path does
                    # not even deliver the press (it comes out of the queue later, with the fault still held)
                    st["reset_refused"] = core.mode == Mode.SAFE and (core.telemetry.op_refused or case.exception)
                    if not st["reset_refused"]:
                        errors.append(f"reset accepted while the fault is present (faults {Fault(chk[2])!r})")
                        return False
                elif what == "accepted":  # an accepted reset runs the test stroke (TEST), then STANDBY
                    st["reset_accepted"] = core.mode in (Mode.STANDBY, Mode.TEST)
                    if not st["reset_accepted"]:
                        errors.append(f"reset refused after the fault cleared: {core.arm_reason()}")
                        return False
                    st["check"] = (k + REARM_AFTER_MS, "arm")
                elif what == "arm":
                    rig.ops.arm()
                    st["check"] = (k + 1, "rearmed")
                elif what == "rearmed":
                    k_press = chk[2] if len(chk) > 2 else chk[0]
                    if core.mode == Mode.TEST and k < k_press + 1000:  # pressed during the reset's test stroke:
                        st["check"] = (k + 1, "rearmed", k_press)  # ACTIVE when it passes
                    elif core.mode != Mode.ACTIVE:
                        errors.append(f"re-arm refused after reset: {core.arm_reason()} ({core.mode.name}, test stroke "
                                      f"{core.telemetry.test_stroke.name})")
                        return False
                    else:
                        st["k_rearm"] = k
            if st["k_try1"] is not None and k >= st["k_try1"] and not st["tried1"]:
                st["tried1"] = True
                rig.ops.reset()
                st["check"] = (k + 1, "refused", core.sup.faults)
            if st["k_try2"] is not None and k >= st["k_try2"] and not st["tried2"]:
                st["tried2"] = True
                rig.ops.reset()
                st["resets"] += 1
                st["check"] = (k + 1, "accepted")
            if case.operator_seq is not None and not case.operator_seq(ctx, k, errors):
                return False
            if st["resets"] and k > st.get("k_rearm", 10**9) and mode != Mode.ACTIVE:
                errors.append(f"not ACTIVE after reset and re-arm: {mode.name} at t={now / 1e6:.3f} s "
                              f"(faults {Fault(core.sup.faults)!r})")
                return False
            return True

        if case.realtime:
            def after_tick(now_us: int) -> None:
                k = now_us // 1000
                if not after(k) or k >= st["k_end"]:
                    rig.stop = True
                    return
                before(k + 1)

            before(1)
            rig.run_realtime(cfg.duration_s, after_tick)
        else:
            k = 0
            while k < st["k_end"]:
                k += 1
                before(k)
                try:
                    rig.step()
                except Exception as e:  # the point of the matrix: nothing may escape
                    errors.append(f"exception escaped at t={k / 1e3:.3f} s: {type(e).__name__}: {e}")
                    break
                if not after(k):
                    break
        k_last = rig.k
        latched = core.sup.latched
        counters = rig.hal.counters()
        valve_timeouts = rig.side.valve.timeouts
        exceptions = rig.app.stats.exceptions
        wd_cuts = rig.side.watchdog.cuts
        lift = rig.side.lift
        lift_m = lift.raised_m if lift is not None else 0.0
    t_det, t_reached, worst, min_tip = st["t_det"], st["t_reached"], st["worst"], st["min_tip"]
    reset_refused, reset_accepted = st["reset_refused"], st["reset_accepted"]
    min_after = st.get("min_tip_after", math.inf)
    k_safe = st["k_safe"]
    if passive is not None and not errors and st.get("below_passive") is not None:
        kb, lo, ref = st["below_passive"]
        errors.append(f"a true tip went to {lo:.3f} m at t={kb / 1e3:.3f} s, below tip_min_m = {FIELD_TIP_MIN_M} m "
                      f"and below the unsteered boom's own {ref:.3f} m with no fault")
    elif passive is not None and not errors and min_after < FIELD_TIP_MIN_M:
        notes.append(f"the unsteered boom (never armed or disarmed: {case.start}) hangs down to "
                     f"{min(passive[k_inj:]):.3f} m with no fault on this terrain; the case's tips stayed above it")
    elif not errors and min_after < FIELD_TIP_MIN_M:
        errors.append(f"a true tip went to {min_after:.3f} m after the injection, below tip_min_m = {FIELD_TIP_MIN_M} m"
                      + (f" ({st.get('min_tip_safe', math.inf):.3f} m in the {POST_SAFE_S:.0f} s after "
                         f"{case.expect if case.expect == 'STANDBY' else 'SAFE'})" if k_safe is not None else ""))
    if not errors and k_safe is not None and k_last - k_safe < post_ms:
        errors.append(f"the run ended {(k_last - k_safe) / 1e3:.3f} s after SAFE, before the {POST_SAFE_S:.0f} s window")
    if not errors and st["frames"] == 0:
        errors.append("the controller sent no frame")
    # the log: every latched fault reached the bus as an active DTC (hal.hal's DTC sender, one per changed bit
    # every 100 ms), every refused press as CTRL_STATUS OpRefused
    logged = latched | (st["faults_seen"] if case.start == "SAFE" else 0)  # SAFE start: the new fault too
    missing = logged & ~st["dtc_active"] & 0xFFFFFFFF
    if not errors and missing and bus.failing:
        notes.append(f"latched {Fault(missing)!r} not on the bus: the controller's transmit path is still failing")
    elif not errors and missing:
        errors.append(f"latched {Fault(missing)!r} never sent as an active DTC")
    if not errors and reset_refused and not st["op_refused_sent"] and not case.exception:
        errors.append("a refused reset never reached CTRL_STATUS (OpRefused)")
    if case.exception and not errors and not exceptions:
        errors.append("no exception reached the tick's handler")
    reaction = None
    if not errors and case.expect != "ACTIVE" and not stays and case.expect != "BLOCKED":
        if t_reached is None:
            errors.append(f"designed mode {case.expect} never reached (worst {worst.name})")
        elif t_det is None:
            errors.append(f"{case.expect} reached at t={t_reached / 1e6:.3f} s but the fault never became "
                          f"detectable by its definition ({case.detect.__doc__})")
        else:
            reaction = (t_reached - t_det) / 1000.0
            if reaction < 0:
                errors.append(f"{case.expect} {-reaction:.0f} ms before the fault was detectable "
                              f"({case.detect.__doc__})")
            elif reaction > budget:
                errors.append(f"reaction {reaction:.0f} ms > {budget:.0f} ms")
    if case.reset and not errors and not (reset_refused and reset_accepted):
        errors.append("reset sequence not completed")
    if case.operator_seq is not None and not errors and not ctx.state.get("seq_done"):
        errors.append("operator key-press sequence not completed")
    if case.operator_seq is not None and not errors and ctx.state.get("refused"):
        notes.append(f"arm refused while red ({ctx.state.get('refused')}), accepted after, ACTIVE to the end")
    if name in ("can_send_fail", "babbling_node_high_prio") and valve_timeouts < 1 and not errors:
        errors.append("the valve's own command timeout did not fire")
    if case.post is not None:
        err, note = case.post(ctx, counters)
        if err and not errors:
            errors.append(err)
        if note:
            notes.append(note)
    mode_name = case.expect if (t_reached is not None or ((case.expect == "ACTIVE" or stays or case.expect == "BLOCKED")
                                                          and not errors)) else worst.name
    if case.detect is not None:
        notes.append(f"detectable: {case.detect.__doc__}")
    if latched:
        notes.append(f"latched {Fault(latched)!r}".replace("<Fault.", "").replace(">", ""))
    if case.reset and reset_refused and reset_accepted:
        notes.append("reset refused while present, accepted after clearing, re-armed ACTIVE")
    if name in ("can_send_fail", "babbling_node_high_prio"):
        notes.append(f"valve-side timeouts {valve_timeouts}")
    if wd_cuts:
        notes.append(f"watchdog cut the valve power {wd_cuts}x")
    if lift_m:
        notes.append(f"the main lift raised the boom {lift_m:.2f} m")
    notes.append(f"min tip {min_tip:.3f} m ({min_after:.3f} m after the injection"
                 + (f", {st.get('min_tip_safe', math.inf):.3f} m over the {(k_last - k_safe) / 1e3:.1f} s after "
                    f"{'STANDBY' if case.expect == 'STANDBY' else 'SAFE'}" if k_safe is not None else "") + ")")
    if errors and latched:
        errors.append(f"latched {Fault(latched)!r}")
    detail = "; ".join(errors) if errors else case.why + "; " + "; ".join(notes)
    out = {"name": name, "passed": not errors, "mode": mode_name, "reaction_ms": reaction, "detail": detail,
           "device": case.device, "fault": case.fault, "expect": case.expect, "start": case.start,
           "min_tip_m": min_tip, "min_tip_after_safe_m": st.get("min_tip_safe"),
           "post_safe_s": None if k_safe is None else (k_last - k_safe) / 1e3, "lift_raised_m": lift_m,
           "counters": counters}
    reason = case.pending or dict(case.pending_on).get(_machine(plant_file))
    if reason:
        out["pending"] = True
        out["pending_reason"] = reason
    return out



# ---- the matrix CLI --------------------------------------------------------------------------------------

def _machine(plant_file: str | None) -> str:
    """The shipped machine's name of a --plant argument ("field24", "sim_target/data/field24.toml"; default field)."""
    return os.path.splitext(os.path.basename(plant_file))[0] if plant_file else SCENARIOS[SCENARIO].plant


def _worker(arg) -> dict:
    name, core, plant_file, excitation, *cal = arg if isinstance(arg, tuple) else (arg, "py", None, None)
    try:
        return run_case(name, core=core, plant_file=plant_file, excitation=excitation,
                        calibration=cal[0] if cal else None)
    except Exception as e:  # harness failure: report the case as failed, keep going
        out = {"name": name, "passed": False, "mode": "-", "reaction_ms": None,
               "detail": f"harness error: {type(e).__name__}: {e}"}
        case = CASES.get(name)
        reason = case and (case.pending or dict(case.pending_on).get(_machine(plant_file)))
        if reason:
            out["pending"], out["pending_reason"] = True, reason
        return out


def run_matrix(names: list[str], jobs: int | None = None, progress: Callable[[int, int, dict], None] | None = None,
               plant_file: str | None = None, excitation: str | None = None, core: str = "py",
               calibration: dict[str, float] | None = None) -> list[dict]:
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(names)))
    out: dict[str, dict] = {}
    if jobs == 1:
        for i, n in enumerate(names, 1):
            out[n] = _worker((n, core, plant_file, excitation, calibration))
            if progress:
                progress(i, len(names), out[n])
    else:  # on a LocalCluster (the campaign runner's; a campaign spec of kind faults keeps a table)
        from host_tools.sim.campaign import dask_unordered
        jobs_ = [(n, core, plant_file, excitation, calibration) for n in names]
        for i, (_, r) in enumerate(dask_unordered(_worker, jobs_, workers=jobs), 1):
            out[r["name"]] = r
            if progress:
                progress(i, len(names), r)
    return [out[n] for n in names]


def table(cases: list[dict]) -> str:
    """The matrix as text: the judged cases, then the pending ones (their detection is not on main yet:
    run and shown, never counted as passing nor as failing)."""
    head = [f"{'case':<34} {'start':<8} {'expect':<9} {'mode':<9} {'reaction/ms':>11}  result", "-" * 84]

    def row(c: dict) -> str:
        r = "-" if c["reaction_ms"] is None else f"{c['reaction_ms']:.0f}"
        return (f"{c['name']:<34} {c.get('start', ''):<8} {c.get('expect', ''):<9} {c['mode']:<9} {r:>11}  "
                f"{'pass' if c['passed'] else 'FAIL'}")
    judged = [c for c in cases if not c.get("pending")]
    pending = [c for c in cases if c.get("pending")]
    lines = head + [row(c) for c in judged]
    lines.append(f"{sum(c['passed'] for c in judged)}/{len(judged)} cases passed")
    if pending:
        lines += ["", "pending (the detection is not on main yet, or an open defect named in its reason; not counted):"] + head + [row(c) for c in pending]
        lines.append(f"{len(pending)} pending, {sum(c['passed'] for c in pending)} of them pass already")
    return "\n".join(lines)


def _user_calibration(args) -> dict[str, float] | None:
    path = getattr(args, "calibration", None)
    if not path:
        return None
    from firmware.calibration import load
    return load(path)


def main(args) -> int:
    names = list(CASES)
    if getattr(args, "only", None):
        names = [n.strip() for n in args.only.split(",") if n.strip()]
        bad = [n for n in names if n not in CASES]
        if bad:
            print(f"boom-sim faults: unknown case(s) {', '.join(bad)}; known: {', '.join(CASES)}", file=sys.stderr)
            return 2
    t0 = time.monotonic()

    def progress(i: int, total: int, r: dict) -> None:
        from hal.cliutil import progress_enabled
        if not progress_enabled(args):
            return
        print(f"[{i:>3}/{total}] {r['name']:<34} {'pass' if r['passed'] else 'FAIL'}"
              f"{' (pending)' if r.get('pending') else ''} "
              f"({time.monotonic() - t0:.0f} s)", file=sys.stderr, flush=True)

    cases = run_matrix(names, getattr(args, "jobs", None), progress, getattr(args, "plant", None),
                       getattr(args, "excitation", None), core=getattr(args, "core", "py"),
                       calibration=_user_calibration(args))
    from host_tools import verdict
    print(verdict.text(verdict.faults_verdict(cases), "faults"))
    print(table(cases))
    for c in cases:
        if not c["passed"]:
            print(f"{'PENDING' if c.get('pending') else 'FAIL'} {c['name']}: {c['detail']}")
    if getattr(args, "json", None):
        keys = ("name", "passed", "mode", "reaction_ms", "detail", "pending", "pending_reason")
        doc = {"cases": [{k: c[k] for k in keys if k in c} for c in cases],
               "verdict": verdict.faults_verdict(cases)}
        from hal.cliutil import emit_json
        emit_json(doc, args.json)
        if args.json != "-":
            print(f"wrote {args.json}")
    return 0 if all(c["passed"] for c in cases if not c.get("pending")) else 1
