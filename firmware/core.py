"""The controller core: Core(params, law).tick(now_us) runs design.md's fixed order.

1 supervisor.check_inputs  2 estimation  3 supervisor.check_estimates (NaN/limits/plausibility, mode)
4 reference  5 observers.correct (y(k), stored m(k-1))  6 law  7 saturation + rate limit + mode override
8 observers.store (m(k) with the applied u)  9 command (valve null and deadband compensation) + telemetry
10 float32 rounding (fidelity mode).
Reads no clock, does no I/O and creates no list/dict/bytes in the tick. Derived constants are recomputed
only in set_params(). Observers run in every mode (warm start at arming; the applied u, 0 when not
active, feeds them).
"""

from __future__ import annotations

import math

from firmware.adapt import ValveAdapt
from firmware.estimation import Estimator
from firmware.excitelaw import Excite
from firmware.fmath import TWO_OVER_PI, f32, gain_check, gain_check_impl
from firmware.laws import BENCH_LAWS, LAW_NAMES, RFC, VFPI, Backstepping, Law, m2_model, m3_model
from firmware.nonce import OperatorNonce
from firmware.observers import Observers
from firmware.params import F32_ZETA_DOT, check, choice, defaults
from firmware.paramspec import ParamError
from firmware.records import (
    H_S,
    OP_ARM,
    OP_DISARM,
    OP_HEIGHT_KEEP,
    OP_HEIGHT_TERRAIN,
    OP_RESET,
    Inputs,
    LiftRequest,
    Mode,
    RefuseReason,
    Telemetry,
    ValveCommand,
)
from firmware.reference import REF_HOLD, REF_TERRAIN, Reference
from firmware.supervisor import Supervisor

VALVE_LIN_V = 0.01  # deadband compensation is linear inside |u| < this (no chatter around 0)

_ACTIVE = Mode.ACTIVE
_DEGRADED = Mode.DEGRADED
_TEST = Mode.TEST
_SAFE = Mode.SAFE
_STANDBY = Mode.STANDBY
# The safe action beside the blocked valve (docs/safety.md section 8): while the roll joint is blocked after a
# fault (SAFE) or with the cab terminal silent (STANDBY, nobody to lift the boom), ask the main lift to raise
# the boom for this long, then to hold it: at the emulated 0.2 m/s (sim_target/lift.py) 0.8 m, enough for a
# locked 24 m boom's tips to clear a 5.4 deg chassis roll, bounded against overhead obstacles (H2).
LIFT_RAISE_US = 4_000_000


class Core:
    __slots__ = ("p", "law_name", "law", "fallback", "est", "ref", "obs", "sup", "inputs", "command",
                 "telemetry", "u_prev", "du_max", "u_max", "float32", "param_error", "gain_min_eig",
                 "th4", "th5", "th6", "adapt", "m3_zeta", "tick_count", "prev_mode", "last_now_us", "v_null",
                 "v_db2", "v_comp", "obs_held", "op_count", "op_prev", "op_refused", "safety_limits", "nonce",
                 "op_refuse", "lift_on", "lift_t0_us")

    def __init__(self, params: dict[str, float] | None = None, law: str = "nrcdc", float32: bool = False,
                 safety_limits: bool = True) -> None:
        if law not in LAW_NAMES + BENCH_LAWS:
            raise ValueError(f"unknown law {law!r}; known: {', '.join(LAW_NAMES + BENCH_LAWS)}")
        self.law_name = law
        self.float32 = float32
        # the safety parameters' hard limits (params.SAFETY_LIMITS); False only for in-process open-loop rigs
        # (allocation and timing measurements) that switch monitors off: no file or bus reaches this
        self.safety_limits = safety_limits
        self.inputs = Inputs()
        self.command = ValveCommand()
        self.telemetry = Telemetry()
        self.u_prev = 0.0
        self.tick_count = 0
        self.prev_mode = Mode.INIT
        self.last_now_us = 0
        self.obs_held = False
        self.op_count = 0  # op_request.count of the last OPERATOR_CMD acted on
        self.op_prev = -1  # its request code; -1: not synchronised (no frame yet, or the terminal was lost)
        self.op_refused = False
        self.nonce = OperatorNonce(0)  # the operator nonce (seed_nonce at start-up)
        self.op_refuse = RefuseReason.NONE  # why the last ARM/RESET frame was refused (CTRL_STATUS2)
        self.lift_on = False  # raising or holding the main lift (since lift_t0_us)
        self.lift_t0_us = 0
        p = defaults()
        self.p = p
        self.est = Estimator(p)
        self.ref = Reference(p)
        self.obs = Observers(p)
        self.adapt = ValveAdapt(p)
        self.sup = Supervisor(p)
        self.law: Law = make_law(law, p)
        self.fallback = VFPI(p, pendulum_ff=True)  # DEGRADED without pressures
        self.param_error = ""
        self.gain_min_eig = 0.0
        self.set_params(params if params is not None else {})

    # -- configuration (not in the tick) -----------------------------------------------------------
    def set_params(self, params: dict[str, float]) -> bool:
        """Validate and apply a parameter set; an invalid set keeps the defaults and refuses ACTIVE."""
        if self.sup.mode == _ACTIVE or self.sup.mode == _DEGRADED:
            raise RuntimeError("set_params refused while ACTIVE/DEGRADED")
        try:
            p = check(dict(params), source="core params", limits=self.safety_limits)
            self.param_error = ""
            ok = True
        except ParamError as e:
            p = defaults()
            self.param_error = str(e)
            ok = False
        self.p = p
        self.est.configure(p)
        self.ref.configure(p)
        self.obs.configure(p)
        self.adapt.configure(p)
        self.sup.configure(p)
        self.law.configure(p)
        self.fallback.configure(p)
        self.fallback.pend_ff = True
        self.obs.enabled = bool(getattr(self.law, "uses_observers", False))
        self.u_max = p["u_max_v"]
        self.du_max = p["u_rate_v_s"] * H_S
        self.v_null = p["valve_null_v"]
        self.v_db2 = 0.5 * p["valve_deadband_v"]
        self.v_comp = self.v_null != 0.0 or self.v_db2 != 0.0
        self.th4 = p["theta4"]
        self.th5 = p["theta5"] * p["f32_comp"]
        self.th6 = p["theta6"]
        if self.law_name == "nrcdc":
            self.m3_zeta = choice(p, "f32_mode") == F32_ZETA_DOT
        else:
            self.m3_zeta = choice(p, "baseline_f32_mode") == F32_ZETA_DOT
        self.gain_min_eig = self.gain_check()
        model_based = self.law_name in ("nrcdc", "flc", "rfc", "flci", "rfci")
        self.sup.params_ok = ok
        self.sup.track_on = self.law_name not in BENCH_LAWS  # an excitation plan tracks no reference
        self.sup.gain_ok = self.gain_min_eig > 0.0 or not model_based
        self.sup.cfg_bad = not (ok and self.sup.gain_ok)
        self.sup.g1_mid = self.est.g1  # gain_check left the kinematics at stroke_at_l20_m: the test stroke's g1
        return ok and self.sup.gain_ok

    def waive_test_stroke(self) -> None:
        """In-process only (unit tests and open-loop rigs with no plant behind the inputs): count the test
        stroke as passed, so ARM goes straight to ACTIVE. Not reachable from a file or the bus; a new
        parameter set (set_params) makes the next ARM run it again."""
        self.sup.test_ok = True

    def set_machine(self, machine_id: int) -> None:
        """Bind the calibration to a machine (its ``machine_id``, firmware.calibration): ARM and RESET are then
        refused (MACHINE_MISMATCH) unless the I/O node reports the same id (NODE_INFO ->
        ``inputs.link.machine_id``). A calibration bound to no machine (machine_id 0) then runs only where no
        node reports an identity (a bench). Unbound (the default): no check (unit tests)."""
        self.sup.machine_expect = int(machine_id) & 0xFFFFFFFF
        self.sup.machine_bound = True

    def gain_check(self, paper_form: bool = False) -> float:
        """The arming interlock: smallest eigenvalue of the implemented error dynamics' Lambda
        (fmath.lambda_impl, with the 1/g1 of d alpha2 / d x2) over 21 stroke positions of the calibrated
        range, each at its own g1. ``paper_form``: eq. 29 as printed (theta1, no 1/g1, largest g1)."""
        p = self.p
        e = self.est
        n = 21
        k1, k2, k3, th2, th3 = p["k1"], p["k2"], p["k3"], p["theta2"], p["theta3"]
        sf_max = TWO_OVER_PI * p["sf_gain_s_rad"]  # dSf/dx2 at x2 = 0
        g1_max = 0.0
        lam = math.inf
        for i in range(n):
            e.kinematics(p["stroke_max_m"] * i / (n - 1))
            g1 = abs(e.g1)
            g1_max = max(g1_max, g1)
            lam = min(lam, gain_check_impl(k1, k2, k3, th2, th3, p["sf_dmin"], sf_max, g1))
        e.kinematics(p["stroke_at_l20_m"])
        if paper_form:
            return gain_check(k1, k2, k3, p["theta1"], th3, p["sf_dmin"], g1_max)
        return lam

    def gain_report(self) -> str:
        return gain_report_text(self.gain_min_eig, self.p)

    def set_reference(self, kind: str, **args: float) -> None:
        """Reference kind sine (amplitude_rad, freq_rad_s), step, chirp, terrain, hold (see reference.py)."""
        self.ref.set(kind, **args)  # type: ignore[arg-type]
        self.sup.terrain = self.ref.kind == REF_TERRAIN

    def arm(self) -> bool:
        """Operator request STANDBY -> TEST (the test stroke, when due) or ACTIVE; refused (False) with the
        reason in arm_reason() and sup.refuse (RefuseReason)."""
        if self.param_error:
            self.sup.arm_reason = f"arm refused: invalid parameters: {self.param_error}"
            self.sup.refuse = RefuseReason.CALIBRATION
            return False
        if not self.sup.gain_ok:
            self.sup.arm_reason = "arm refused: " + self.gain_report()
            self.sup.refuse = RefuseReason.CALIBRATION
            return False
        ok = self.sup.arm(self.last_now_us)
        self._enter_active()
        return ok

    def _enter_active(self) -> None:
        """The table's ENTER_ACTIVE (an ARM, or a test stroke that passed with ARM pending): law, reference and
        observers start from the measured state."""
        if not self.sup.enter_active:
            return
        self.sup.enter_active = False
        self.law.reset()
        self.fallback.reset()
        e = self.est
        self.ref.reset_to(e.beta, e.ground_slope)
        if self.obs.enabled:
            self.obs.prime(e.beta_dot, e.x3, _m2_idle(e, self),
                           m3_model(e, self.th4, self.th5, self.th6, self.u_prev, self.m3_zeta))

    def seed_nonce(self, seed: int) -> None:
        """Start the operator nonce sequence from ``seed`` (the App, at start-up: a fresh seed per boot, so a
        recording from an earlier power cycle carries nonces this one never publishes; firmware/nonce.py)."""
        self.nonce.seed(int(seed) & 0xFFFFFFFF)

    def operator(self, count: int, request: float, height_mode: float) -> None:
        """A new OPERATOR_CMD frame from the cab terminal (in the tick, after the monitors ran, so arm and
        reset see this tick's faults). DISARM acts on every frame; ARM and RESET only on an edge: a request
        that differs from the previous good frame's, never on the first frame after start or after a
        loss (a terminal that boots, or comes back, with a key held does not arm). A height mode other
        than KEEP selects terrain following or the fixed (level) reference."""
        self.op_count = count
        req = int(request)
        hm = int(height_mode)
        if hm != OP_HEIGHT_KEEP:
            kind = REF_TERRAIN if hm == OP_HEIGHT_TERRAIN else REF_HOLD
            if self.ref.kind != kind:
                self.ref.select(kind)
                self.sup.terrain = kind == REF_TERRAIN
        prev = self.op_prev
        self.op_prev = req
        if req == OP_DISARM:
            self.sup.disarm(self.last_now_us)
        elif prev >= 0 and req != prev and (req == OP_ARM or req == OP_RESET):
            # freshness first: the current operator nonce, once (firmware/nonce.py); refused and counted
            if not self.nonce.use(int(self.inputs.op_nonce.value), self.inputs.op_request.t_us):
                self.op_refused = True
                self.op_refuse = RefuseReason.NONCE
                self.sup.arm_reason = (f"{'arm' if req == OP_ARM else 'reset'} refused: operator nonce "
                                       f"{int(self.inputs.op_nonce.value)} is not the current one (stale, "
                                       "reused, or from another power cycle)")
                return
            self.sup.refuse = RefuseReason.NONE  # the supervisor names this request's refusal, if it has one
            ok = self.arm() if req == OP_ARM else self.reset()
            self.op_refused = not ok
            if ok:
                self.op_refuse = RefuseReason.NONE
            elif self.sup.refuse != RefuseReason.NONE:
                self.op_refuse = RefuseReason(self.sup.refuse)
            else:
                self.op_refuse = self._refuse_reason(req)

    def _refuse_reason(self, req: int) -> RefuseReason:
        """The code of a refused ARM/RESET (CTRL_STATUS2) the supervisor did not name, after the fact."""
        if req == OP_ARM and (self.param_error or not self.sup.gain_ok):
            return RefuseReason.CALIBRATION
        want = Mode.STANDBY if req == OP_ARM else Mode.SAFE
        if self.sup.mode != want:
            return RefuseReason.NOT_IN_THIS_MODE
        return RefuseReason.FAULT_PRESENT

    def arm_reason(self) -> str:
        return self.sup.arm_reason

    def reset(self) -> bool:
        """Operator reset out of SAFE: accepted only when every monitor was green for heal_us (and fewer than
        reset_max resets); then the test stroke runs (TEST), ending in STANDBY."""
        was_safe = self.sup.mode == Mode.SAFE
        ok = self.sup.reset(self.last_now_us)
        if ok and was_safe:
            self.obs.reset(self.est.beta_dot, self.est.x3)
        return ok

    def disarm(self) -> None:
        self.sup.disarm(self.last_now_us)

    def note_overrun(self, missed_cycles: int = 1) -> None:
        self.sup.note_overrun(missed_cycles)

    def note_lateness(self, late_us: int) -> None:
        """How late this tick started (App.run_realtime, every tick): sustained lateness is INSTABILITY."""
        self.sup.note_lateness(late_us)

    def note_exception(self, now_us: int) -> None:
        """The app caught an exception in this tick: latch SAFE (TICK_EXCEPTION) and make the outgoing
        command neutral with the enable dropped, whatever state the interrupted tick left behind."""
        self.sup.note_exception(now_us)
        self.sup.u_sent = 0.0
        self.u_prev = 0.0
        cmd = self.command
        cmd.u_v = 0.0
        cmd.enable = False
        cmd.t_us = now_us
        self._lift(now_us)
        tm = self.telemetry
        tm.t_us = now_us
        tm.mode = self.sup.mode
        tm.faults = self.sup.faults | self.sup.latched
        tm.u_law_v = 0.0
        self.last_now_us = now_us

    def watchdog_ok(self) -> bool:
        """May the external watchdog be serviced after this tick (Supervisor.watchdog_ok: STANDBY, ACTIVE,
        DEGRADED or TEST with no critical monitor red; never in INIT or SAFE)."""
        return self.sup.watchdog_ok()

    @property
    def mode(self) -> Mode:
        return Mode(self.sup.mode)

    # -- the tick --------------------------------------------------------------------------------------
    def tick(self, now_us: int) -> ValveCommand:
        inp = self.inputs
        sup = self.sup
        est = self.est
        obs = self.obs
        sup.u_prev = self.u_prev
        sup.check_inputs(inp, now_us)
        est.f32_inputs = self.float32
        est.update(inp)
        if sup.waiting:
            est.primed = False  # the filters start again from the first real samples, not the records' defaults
        self.last_now_us = now_us  # the operator's requests below act at this tick's time
        sup.check_estimates(est, now_us)
        self._enter_active()  # a test stroke that passed with ARM pending
        self.nonce.tick(now_us)
        opr = inp.op_request
        if opr.count != self.op_count:
            self.operator(opr.count, opr.value, inp.op_height_mode.value)
        elif sup.op_lost:
            self.op_prev = -1  # the next frame after the loss only synchronises
        mode = sup.mode
        ref = self.ref
        ref.update(now_us, est.beta, est.ground_slope, not (sup.tipl_bad or sup.tipr_bad))
        if sup.press_lost:
            self.obs_held = True  # x3 is frozen or bad: hold the observers rather than feed them
        elif self.obs_held:
            self.obs_held = False
            obs.reprime(est.beta_dot, est.x3)  # pressures back: restart from the measurements
        else:
            obs.correct(est.beta_dot, est.x3)
        active = mode == _ACTIVE or mode == _DEGRADED
        law = self.law
        ad = self.adapt
        if ad.gamma > 0.0 and active and obs.enabled and not sup.press_bad:
            # regressors of D2(k) are those of the stored m3(k-1): the applied u(k-1), this tick's pressures
            up = self.u_prev
            f31 = est.f31_pos if up >= 0.0 else est.f31_neg
            rate = est.zeta_dot if self.m3_zeta else est.beta_dot
            ad.step(obs.d2, ad.th4n * f31 * up, -ad.th5n * est.c32 * est.g1 * rate)
            self.th4 = law.th4 = ad.th4
            self.th5 = law.th5 = ad.th5
        if active and sup.press_bad and law.uses_pressures:
            law = self.fallback
        testing = mode == _TEST
        u = law.update(est, ref, obs) if active else (sup.ts_u if testing else 0.0)
        if u != u or u == math.inf or u == -math.inf:
            sup.note_nonfinite(now_us)
            obs.reset(0.0, 0.0)
            mode = sup.mode
            active = False
            testing = False
            u = 0.0
        # saturation, rate limit, mode override
        um = self.u_max
        sat = False
        if u > um:
            u = um
            sat = True
        elif u < -um:
            u = -um
            sat = True
        drive = active or testing
        if not drive:
            u = 0.0  # safe state: neutral, enable dropped (no ramp down: the valve blocks)
        else:
            du = u - self.u_prev
            dm = self.du_max
            if du > dm:
                u = self.u_prev + dm
            elif du < -dm:
                u = self.u_prev - dm
        law.post(u, sat)
        if obs.enabled:
            obs.store(law.m2 if active else _m2_idle(est, self), m3_model(est, self.th4, self.th5, self.th6, u, self.m3_zeta))
        self.u_prev = u
        # valve null and deadband (overlap) compensation: the one place the command handed out is formed.
        # After saturation and rate limit, which (like the law, the observers and the telemetry) work on u,
        # the command the hydraulics should see; then clipped again to the valve's +-u_max input range.
        # Off (defaults 0) the command is u itself, bit for bit; not active: neutral, no null added.
        uo = u
        if drive and self.v_comp:
            db2 = self.v_db2
            if u > VALVE_LIN_V:
                uo = u + db2
            elif u < -VALVE_LIN_V:
                uo = u - db2
            else:
                uo = u * (1.0 + db2 / VALVE_LIN_V)
            uo += self.v_null
            if uo > um:
                uo = um
            elif uo < -um:
                uo = -um
        cmd = self.command
        cmd.u_v = uo
        cmd.enable = drive
        cmd.t_us = now_us
        self._lift(now_us)
        sup.u_sent = uo if drive else 0.0  # what the spool is told: the motion monitor's model input
        sup.x1d_prev = ref.r0
        tm = self.telemetry
        self.tick_count = (self.tick_count + 1) & 0xFFFFFFFF  # uint32, as on a target
        tm.t_us = now_us
        tm.mode = mode
        tm.faults = sup.faults | sup.latched
        tm.beta_rad = est.beta
        tm.vartheta_rad = est.vartheta
        tm.zeta_rad = est.zeta
        tm.zeta_dot_rad_s = est.zeta_dot
        tm.x1d_rad = ref.r0
        tm.x3_n_kgm2 = est.x3
        tm.d1_hat_rad_s2 = obs.d1
        tm.d2_hat_n_kgm2_s = obs.d2
        tm.u_law_v = u
        tm.saturated = sat
        tm.ground_angle_rad = est.ground_angle
        tm.tick_count = self.tick_count
        tm.op_refused = self.op_refused
        tm.refuse_reason = self.op_refuse
        tm.test_stroke = sup.ts_result
        tm.op_nonce = self.nonce.current
        tm.nonce_refusals = self.nonce.refusals
        if self.float32:
            self._round32()
        return cmd

    def _lift(self, now_us: int) -> None:
        """The main-lift request (LIFT_REQ): RAISE from the tick the joint is blocked by SAFE, or by STANDBY
        with the cab terminal silent, for LIFT_RAISE_US, then HOLD; NONE otherwise (the lift is the
        operator's). Modular time, as on a target."""
        sup = self.sup
        m = sup.mode
        if m == _SAFE or (m == _STANDBY and sup.op_lost):
            if not self.lift_on:
                self.lift_on = True
                self.lift_t0_us = now_us
            raising = ((now_us - self.lift_t0_us) & 0xFFFFFFFF) < LIFT_RAISE_US
            self.command.lift = LiftRequest.RAISE if raising else LiftRequest.HOLD
        else:
            self.lift_on = False
            self.command.lift = LiftRequest.NONE

    def _round32(self) -> None:
        """float32 fidelity: every state carried to the next tick rounded to binary32."""
        self.adapt.round32()
        self.est.round32()
        self.ref.round32()
        self.obs.round32()
        self.law.round32()
        self.fallback.round32()
        self.u_prev = f32(self.u_prev)
        self.command.u_v = f32(self.command.u_v)


def gain_report_text(lam: float, p: dict[str, float]) -> str:
    """The interlock's verdict in words (both cores)."""
    if lam > 0.0:
        return (f"gain interlock: Lambda of the implemented error dynamics positive definite over the stroke "
                f"(smallest eigenvalue {lam:.4g})")
    return (f"gain interlock: Lambda of the implemented error dynamics (eq. 29 with the 1/g1 of model_notes #25) "
            f"not positive definite over the stroke: smallest eigenvalue {lam:.4g} (k1={p['k1']}, k2={p['k2']}, "
            f"k3={p['k3']}; raise k3 or lower k1, docs/safety.md)")


def make_law(name: str, p: dict[str, float]) -> Law:
    """Factory by name: nrcdc, flc, rfc, vfpi, flci, rfci and the bench law excite (here, not in laws.py, so that
    excitelaw -> laws stays one-way)."""
    if name == "nrcdc":
        return Backstepping(p, with_obs=True)
    if name == "flc":
        return Backstepping(p, with_obs=False)
    if name == "flci":
        return Backstepping(p, with_obs=False, integral=True)
    if name == "rfc":
        return RFC(p)
    if name == "rfci":
        return RFC(p, integral=True)
    if name == "vfpi":
        return VFPI(p)
    if name == "excite":
        return Excite(p)
    raise ValueError(f"unknown law {name!r}; known: {', '.join(LAW_NAMES + BENCH_LAWS)}")


def _m2_idle(est: Estimator, core: Core) -> float:
    """m2 of eq. 16 while no law runs (keeps the D1 observer consistent in STANDBY)."""
    p = core.p
    return m2_model(est, p["theta1"], p["theta2"], p["theta3"], 0.0)
