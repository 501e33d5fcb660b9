"""`boom-sim faults`: the closed-loop fault-injection matrix (issue 8, can_and_safety.md 5.2): the runner and
the judge. The table of cases is host_tools.sim.fault_cases, their building blocks (injections, probes,
the design thresholds) host_tools.sim.fault_kit.

Every case is one lockstep SIL run of the field scenario (12 m sprayer, terrain following, NRCDC) through
the real drivers: the fault is injected on the real data path after the loop has settled (``T_INJ_S``),
at the device emulator (wire faults, E2E hooks, bus error frames, IMU CRC bursts and byte loss), in the
sensor model behind it (value faults, NaN, out-of-range encodings, a tip sensor reading the boom), at the
controller's own transport (a bus wrapper whose ``send`` raises ``can.CanError`` or whose ``recv``
raises what the HAL does not expect) or at the loop's clock (``App.run_realtime`` on a simulated clock
that stalls, the plant running on). Nothing is patched inside the HAL or the core.

Per case the run checks, every millisecond:

- no exception escapes the emulators, the drivers or the tick, and none reaches the App's tick handler
  (except in the ``exception`` cases, where it must, and SAFE follows);
- the valve command is finite and within +/-u_max, and neutral with the enable dropped outside
  ACTIVE/DEGRADED;
- no mode change before the injection, and the designed mode (``expect``) is reached within
  ``BUDGET_MS`` of the fault becoming *detectable* (defined per case by ``detect``, from the design's
  per-signal timeouts in ``DESIGN_TIMEOUT_US`` and thresholds, not from the supervisor's own state);
  benign cases (``expect == "ACTIVE"``) must stay ACTIVE;
- the plant's true tip heights stay above the ground, and above ``tip_min_m`` after the injection until
  the valve has closed in SAFE; from then the joint is locked and the tips follow the chassis as a rigid
  boom's do (no safe state can change that; raising the boom is the operator's), so the check becomes
  that the joint holds (within ``JOINT_HOLD_TOL_RAD`` of where it stopped);
- SAFE latches: it is left only by an explicit ``core.reset()``; for the ``reset`` subset the reset is
  tried while the fault is present (must be refused) and after it cleared (must be accepted), then the
  boom is re-armed and must run ACTIVE to the end.

JSON (design.md contract): ``{"cases": [{"name", "passed", "mode", "reaction_ms", "detail"}]}``.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import sys
import time
from collections.abc import Callable

from firmware.records import Fault, Mode
from host_tools.sim.fault_cases import CASES, RUNAWAY  # noqa: F401  (the table; RUNAWAY for scripts)

# the building blocks, re-exported for scripts and tests that make their own cases
from host_tools.sim.fault_kit import (  # noqa: F401
    BUDGET_MS,
    CLEAR_AFTER_S,
    CONTROLLER,
    DESIGN_TIMEOUT_US,
    DURATION_S,
    FIELD_TIP_MIN_M,
    JOINT_HOLD_TOL_RAD,
    RATE_LIMITS,
    REARM_AFTER_MS,
    RESET_DURATION_S,
    SCENARIO,
    SPOOL_CLOSED,
    T_INJ_S,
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
from sim_target.lockstep import Rig, RunConfig, controller_params
from sim_target.params import load_plant, nominal_calibration
from sim_target.scenarios import SCENARIOS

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


def run_case(name: str, seed: int = 1, core: str = "py", log_dir: str | None = None,
             plant_file: str | None = None, excitation: str | None = None,
             calibration: dict[str, float] | None = None) -> dict:
    """Run one case; returns the JSON record (plus ``checks`` and ``series`` for the tests and docs).

    Lockstep cases step the rig 1 ms at a time; ``realtime`` cases run ``App.run_realtime`` (the loop of
    ``boomctl run``) on a simulated clock with the plant following it, and the same checks after every
    tick that runs (a stall skips ticks, as on the machine). ``core``: "py" or "c" (the C99 core).
    ``plant_file``/``excitation``: the user's machine and chassis roll (``boom-sim faults --plant --excitation``).
    """
    case = CASES[name]
    dur = RESET_DURATION_S if case.reset else DURATION_S
    n = int(round(dur * 1000))
    k_inj = int(round(T_INJ_S * 1000))
    k_clear = int(round((T_INJ_S + CLEAR_AFTER_S) * 1000)) if (case.reset or case.clear) else 10**9
    errors: list[str] = []
    notes: list[str] = []
    st = {"t_det": None, "t_reached": None, "worst": Mode.ACTIVE, "min_tip": math.inf, "reset_refused": None,
          "reset_accepted": None, "resets": 0, "k_try1": None, "k_try2": None, "injected": False,
          "cleared": False, "tried1": False, "tried2": False}
    seed = case.seed if case.seed is not None else seed
    cfg = RunConfig(SCENARIO, CONTROLLER, seed=seed, duration_s=dur,
                    calibration=_calibration(case.param_error, seed, plant_file, calibration), core=core, log_dir=log_dir,
                    plant_file=plant_file, excitation=excitation)
    with Rig(cfg) as rig:
        rig.hal.bus = FailingSendBus(rig.hal.bus)
        ctx = Ctx(rig, k_inj * 1000, (k_clear if k_clear < 10**9 else 10**9) * 1000)
        core, plant = rig.core, rig.side.plant
        u_max = core.u_max
        st["prev_mode"] = core.mode

        def before(k: int) -> None:
            """Injection and clearing, before tick k."""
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
                if core.mode != Mode.ACTIVE:
                    errors.append(f"not ACTIVE at the injection ({core.mode.name})")
                case.inject(ctx)
            if k >= k_clear and case.clear is not None and not st["cleared"]:
                st["cleared"] = True
                case.clear(ctx)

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
            # TEST drives the supervised test stroke (bounded, low authority: firmware/supervisor.py)
            if mode not in (Mode.ACTIVE, Mode.DEGRADED, Mode.TEST) and (cmd.u_v != 0.0 or cmd.enable):
                errors.append(f"{mode.name} but command u={cmd.u_v} enable={cmd.enable}")
                return False
            tl, tr = plant.tip_left_height_m, plant.tip_right_height_m
            st["min_tip"] = min(st["min_tip"], tl, tr)
            if mode == Mode.SAFE and "zeta_held" not in st and abs(plant.spool) < SPOOL_CLOSED:
                st["zeta_held"] = plant.zeta_rad  # the valve has closed: from here the joint is locked
            if "zeta_held" in st:
                # a locked boom follows the chassis like the rigid one: what the terrain then does to its tips
                # is no longer the fault's; the safe state's promise is that the joint stays where it stopped
                st["joint_drift"] = max(st.get("joint_drift", 0.0), abs(plant.zeta_rad - st["zeta_held"]))
                st["min_tip_locked"] = min(st.get("min_tip_locked", math.inf), tl, tr)
            elif k >= k_inj:
                st["min_tip_after"] = min(st.get("min_tip_after", math.inf), tl, tr)
            if k >= 1000 and (tl <= 0.0 or tr <= 0.0):
                errors.append(f"boom tip touched the ground at t={now / 1e6:.3f} s ({tl:.3f}, {tr:.3f} m)")
                return False
            prev_mode = st["prev_mode"]
            st["prev_mode"] = mode
            if prev_mode == Mode.SAFE and mode != Mode.SAFE and st["resets"] == 0:
                errors.append(f"SAFE left without a reset (-> {mode.name}) at t={now / 1e6:.3f} s")
                return False
            if k < k_inj:
                if getattr(case.detect, "every_tick", False):
                    case.detect(ctx, now)  # a stateful probe follows the run from the start
                if k > 1000 and mode != Mode.ACTIVE:
                    errors.append(f"{mode.name} before the injection at t={now / 1e6:.3f} s "
                                  f"(faults {Fault(core.sup.faults)!r})")
                    return False
                return True
            if st["t_det"] is None and case.detect is not None and case.detect(ctx, now):
                st["t_det"] = now
            if st["resets"] == 0 and mode > st["worst"]:
                st["worst"] = mode
            if st["t_reached"] is None and mode.name == case.expect and case.expect != "ACTIVE":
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
                if not after(k) or k >= n:
                    rig.stop = True
                    return
                before(k + 1)

            before(1)
            rig.run_realtime(dur + 0.0005, after_tick)
        else:
            for k in range(1, n + 1):
                before(k)
                try:
                    rig.step()
                except Exception as e:  # the point of the matrix: nothing may escape
                    errors.append(f"exception escaped at t={k / 1e3:.3f} s: {type(e).__name__}: {e}")
                    break
                if not after(k):
                    break
        latched = core.sup.latched
        counters = rig.hal.counters()
        valve_timeouts = rig.side.valve.timeouts
        exceptions = rig.app.stats.exceptions
        wd_cuts = rig.side.watchdog.cuts
    t_det, t_reached, worst, min_tip = st["t_det"], st["t_reached"], st["worst"], st["min_tip"]
    reset_refused, reset_accepted = st["reset_refused"], st["reset_accepted"]
    min_after = st.get("min_tip_after", math.inf)
    if not errors and min_after < FIELD_TIP_MIN_M:
        errors.append(f"a true tip went to {min_after:.3f} m after the injection, below tip_min_m = {FIELD_TIP_MIN_M} m")
    if not errors and st.get("joint_drift", 0.0) > JOINT_HOLD_TOL_RAD:
        errors.append(f"in SAFE the joint moved {st['joint_drift']:.4f} rad after the valve closed "
                      f"(> {JOINT_HOLD_TOL_RAD} rad): the safe state does not hold the boom")
    if case.exception and not errors and not exceptions:
        errors.append("no exception reached the tick's handler")
    reaction = None
    if not errors and case.expect != "ACTIVE":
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
            elif reaction > BUDGET_MS:
                errors.append(f"reaction {reaction:.0f} ms > {BUDGET_MS:.0f} ms")
    if case.reset and not errors and not (reset_refused and reset_accepted):
        errors.append("reset sequence not completed")
    if case.operator_seq is not None and not errors and not ctx.state.get("seq_done"):
        errors.append("operator key-press sequence not completed")
    if case.operator_seq is not None and not errors:
        notes.append(f"arm refused while red ({ctx.state.get('refused')}), accepted after, ACTIVE to the end")
    if name in ("can_send_fail", "babbling_node_high_prio") and valve_timeouts < 1 and not errors:
        errors.append("the valve's own command timeout did not fire")
    if case.post is not None:
        err, note = case.post(ctx, counters)
        if err and not errors:
            errors.append(err)
        if note:
            notes.append(note)
    mode_name = case.expect if (t_reached is not None or (case.expect == "ACTIVE" and not errors)) else worst.name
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
    notes.append(f"min tip {min_tip:.3f} m ({min_after:.3f} m after the injection"
                 + (f", until the valve closed in SAFE; then locked, joint held within "
                    f"{st['joint_drift'] * 1e3:.1f} mrad, the chassis took a tip to {st['min_tip_locked']:.3f} m"
                    if "zeta_held" in st else "") + ")")
    if errors and latched:
        errors.append(f"latched {Fault(latched)!r}")
    detail = "; ".join(errors) if errors else case.why + "; " + "; ".join(notes)
    return {"name": name, "passed": not errors, "mode": mode_name, "reaction_ms": reaction, "detail": detail,
            "device": case.device, "fault": case.fault, "expect": case.expect, "min_tip_m": min_tip,
            "counters": counters}


# ---- the matrix CLI --------------------------------------------------------------------------------------

def _worker(arg) -> dict:
    name, core, plant_file, excitation, *cal = arg if isinstance(arg, tuple) else (arg, "py", None, None)
    try:
        return run_case(name, core=core, plant_file=plant_file, excitation=excitation,
                        calibration=cal[0] if cal else None)
    except Exception as e:  # harness failure: report the case as failed, keep going
        return {"name": name, "passed": False, "mode": "-", "reaction_ms": None,
                "detail": f"harness error: {type(e).__name__}: {e}"}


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
    else:
        ctx = mp.get_context("spawn")
        pool = ctx.Pool(jobs)
        try:
            jobs_ = [(n, core, plant_file, excitation, calibration) for n in names]
            for i, r in enumerate(pool.imap_unordered(_worker, jobs_), 1):
                out[r["name"]] = r
                if progress:
                    progress(i, len(names), r)
            pool.close()
        except BaseException:
            pool.terminate()
            raise
        finally:
            pool.join()
    return [out[n] for n in names]


def table(cases: list[dict]) -> str:
    lines = [f"{'case':<24} {'expect':<9} {'mode':<9} {'reaction/ms':>11}  result", "-" * 64]
    for c in cases:
        r = "-" if c["reaction_ms"] is None else f"{c['reaction_ms']:.0f}"
        lines.append(f"{c['name']:<24} {c.get('expect', ''):<9} {c['mode']:<9} {r:>11}  "
                     f"{'pass' if c['passed'] else 'FAIL'}")
    n_ok = sum(c["passed"] for c in cases)
    lines.append(f"{n_ok}/{len(cases)} cases passed")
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
        print(f"[{i:>2}/{total}] {r['name']:<24} {'pass' if r['passed'] else 'FAIL'} "
              f"({time.monotonic() - t0:.0f} s)", file=sys.stderr, flush=True)

    cases = run_matrix(names, getattr(args, "jobs", None), progress, getattr(args, "plant", None),
                       getattr(args, "excitation", None), core=getattr(args, "core", "py"),
                       calibration=_user_calibration(args))
    from host_tools import verdict
    print(verdict.text(verdict.faults_verdict(cases), "faults"))
    print(table(cases))
    for c in cases:
        if not c["passed"]:
            print(f"FAIL {c['name']}: {c['detail']}")
    if getattr(args, "json", None):
        doc = {"cases": [{k: c[k] for k in ("name", "passed", "mode", "reaction_ms", "detail")} for c in cases],
               "verdict": verdict.faults_verdict(cases)}
        from hal.cliutil import emit_json
        emit_json(doc, args.json)
        if args.json != "-":
            print(f"wrote {args.json}")
    return 0 if all(c["passed"] for c in cases) else 1
