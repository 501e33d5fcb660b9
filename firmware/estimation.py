"""Estimation (design.md tick step 3): joint angle, rates, boom angle, x3, hydraulic terms, ground angle.

All state in __slots__ floats; update() allocates no containers.
"""

from __future__ import annotations

import math

from firmware.fmath import f32
from firmware.linkage import Linkage
from firmware.params import choice
from firmware.records import H_S, Inputs

G1_MIN_M = 1e-3  # floor of g1 = dl2/dzeta (eq. 5); the linkage gives 0.5 .. 0.55 m


class Limits:
    """Designed ranges of the estimator's inputs and states (docs/ranges.md), from the parameters alone.

    The estimator saturates every input to its range at entry, so a fault value (a garbage frame that
    passed the HAL, a reading the supervisor trips on in this very tick) cannot carry into a filter
    state, and a fixed-point port knows its scaling. Each range lies beyond the supervisor's trip on that
    signal, so every trip decision is the one the raw value gives; nominal readings never reach them.
    """

    __slots__ = ("th", "rate", "zd", "bd", "p", "x3", "tip", "bias", "g1", "rv", "f31", "c32", "f33", "m3")

    def __init__(self, p: dict[str, float]) -> None:
        # IMU roll: at |vartheta| >= 2 beta_max + zeta_max, |beta| = |zeta + vartheta| > beta_max whether
        # or not the joint is inside zeta_max (else that trips): BOOM_LIMIT either way, as unsaturated
        self.th = 2.0 * p["beta_max_rad"] + p["zeta_max_rad"]
        # gyro: 2 pi th, the peak rate of a 1 Hz swing across the whole accepted roll range. A real roll that
        # fast takes beta past beta_max (BOOM_LIMIT) within 2 beta_max / rate < 0.13 s; a gyro reading beyond
        # it against a slower roll differs from the differentiated roll far beyond plaus_rate_tol_rad_s
        # (PL_RATE), saturated or not
        self.rate = 2.0 * math.pi * self.th
        # stroke-derived joint rate: the SAFE trip is |zeta_dot| > zeta_dot_max_rad_s, and every motion
        # monitor's threshold is below it, so a clamp at twice it changes no decision
        self.zd = 2.0 * p["zeta_dot_max_rad_s"]
        # pressures (offset-corrected): the supervisor's RANGE trip is 2 Ps on the raw reading
        self.p = 2.0 * p["ps_pa"]
        self.x3 = (p["a1_m2"] + p["a2_m2"]) * self.p / p["i_p_kgm2"]  # eq. 12 at |P1|, |P2| <= 2 Ps
        # tip heights: more than the boom's length (2 half_span) above the ground is no ground reading
        # (the ultrasonic's range is 10 m); the tip check (tip_min_m) and atan() see the same sign
        self.tip = 2.0 * p["half_span_m"]
        # gyro-bias tracker: a residual bias beyond plaus_rate_tol_rad_s trips PL_RATE anyway
        self.bias = p["plaus_rate_tol_rad_s"]
        # beta_dot = zeta_dot + vartheta_dot (eq. 3), the gyro less the tracked bias
        self.bd = self.zd + self.rate + self.bias
        # what follows from the saturations (no clamp needed): g1 <= lPQ lPR / l2 at the shortest cylinder
        # (eq. 5, sin <= 1); the chamber volumes at the stroke ends (floored as in update()) bound A/V;
        # eq. 9 with -P <= p1, p2 <= P; eq. 13; and eq. 16's model part m3 at u_max with theta4, theta5
        # moved by at most adapt_max (adapt.py)
        s20 = p["stroke_at_l20_m"]
        a1, a2 = p["a1_m2"], p["a2_m2"]
        self.g1 = p["l_pq_m"] * p["l_pr_m"] / max(p["l20_m"] - s20, 1e-3)
        v1 = max(p["v01_m3"] - a1 * s20, 1e-7)
        v2 = max(p["v02_m3"] - a2 * (p["stroke_max_m"] - s20), 1e-7)
        self.rv = a1 / v1 + a2 / v2
        self.f31 = self.rv * math.sqrt(p["ps_pa"] + self.p)
        self.c32 = a1 * a1 / v1 + a2 * a2 / v2
        self.f33 = self.rv * 2.0 * self.p
        ad = 1.0 + p["adapt_max"]
        self.m3 = (ad * p["theta4"] * self.f31 * p["u_max_v"]
                   + ad * p["theta5"] * p["f32_comp"] * self.c32 * self.g1 * self.bd + p["theta6"] * self.f33)


def sat(x: float, lim: float) -> float:
    """x saturated to [-lim, lim] (a finite x: the HAL never hands NaN; ob_satf in C)."""
    return -lim if x < -lim else (lim if x > lim else x)


class SVF2:
    """2nd-order state-variable filter, critically damped at w: y'' = w^2 (u - y) - 2 w y'.

    Backward-Euler step (unconditionally stable at any w h); yields the filtered value and its derivative.
    """

    __slots__ = ("w2h", "den", "h", "e", "yd", "u_last")

    # The state is the tracking error e = u - y (small) and yd, not y itself (as ob_svf2_t): the same filter,
    # but binary32 keeps the derivative's precision where y + h yd on a large y rounds the increment away
    # (the float32 mode then rounds where the C core rounds)

    def __init__(self, w: float, h: float = H_S) -> None:
        self.h = h
        self.w2h = w * w * h
        self.den = 1.0 + 2.0 * w * h + w * w * h * h
        self.e = 0.0
        self.yd = 0.0
        self.u_last = 0.0

    @property
    def y(self) -> float:
        return self.u_last - self.e

    def reset(self, y: float) -> None:
        self.u_last = y
        self.e = 0.0
        self.yd = 0.0

    def step(self, u: float) -> None:
        """yd = (yd + w2h (u - y)) / den; y += h yd, with e = u - y before and after the step."""
        e = self.e + (u - self.u_last)
        yd = (self.yd + self.w2h * e) / self.den
        self.u_last = u
        self.yd = yd
        self.e = e - self.h * yd

    def round32(self) -> None:
        self.e = f32(self.e)
        self.yd = f32(self.yd)
        self.u_last = f32(self.u_last)


class EchoWindow:
    """The last ``n`` (<= ECHO_MAX) readings of one ultrasonic, updated on a new reading (its count): the nearest
    (a crop's canopy top, the first echo) and the farthest (the soil between the plants, the last echo)."""

    __slots__ = ("buf", "n", "k", "fill", "count", "near", "far", "nk", "used", "a", "top", "primed")

    def __init__(self) -> None:
        self.buf = [0.0] * ECHO_MAX
        self.n = 1
        self.k = 0
        self.fill = 0
        self.count = -1
        self.near = self.far = self.top = 0.0
        self.nk = 1
        self.used = [False] * ECHO_MAX
        self.a = 0.0
        self.primed = False

    def configure(self, n: int, nk: int = 1, lpf_rad_s: float = 0.0) -> None:
        self.n = n if 1 <= n <= ECHO_MAX else ECHO_MAX
        self.nk = nk if 1 <= nk <= self.n else self.n
        self.a = lpf_rad_s * H_S
        self.k = self.fill = 0
        self.count = -1
        self.primed = False

    def track(self) -> float:
        """Every tick: the low-passed canopy top (``top``), started at the first estimate."""
        if not self.primed:
            self.top = self.near
            self.primed = True
        else:
            self.top += self.a * (self.near - self.top)
        return self.top

    def push(self, v: float, count: int) -> None:
        if count == self.count and self.fill > 0:
            return
        self.count = count
        buf = self.buf
        buf[self.k] = v
        self.k = self.k + 1 if self.k + 1 < self.n else 0
        if self.fill < self.n:
            self.fill += 1
        fill = self.fill
        hi = buf[0]  # buf[0 .. fill-1] hold the window (filled from 0, then wrapped at n)
        used = self.used
        for i in range(fill):
            used[i] = False
            if buf[i] > hi:
                hi = buf[i]
        # the mean of the nk nearest (selection without sorting: nk passes for the smallest unused)
        nk = self.nk if self.nk < fill else fill
        acc = 0.0
        for _ in range(nk):
            j = -1
            for i in range(fill):
                if not used[i] and (j < 0 or buf[i] < buf[j]):
                    j = i
            used[j] = True
            acc += buf[j]
        self.near = acc / nk
        self.far = hi


ECHO_MAX = 16  # canopy_n's upper bound


class Estimator:
    """x1 = beta, x2 = beta_dot, x3 and the terms f31 (both signs), f32, f33 of eq. 13 from the inputs."""

    __slots__ = (
        # parameters (derived once in configure)
        "lk", "smax", "a1", "a2", "v01", "v02", "ps", "pr",
        "inv_ip", "tip_off_l", "tip_off_r", "imu_off", "gyro_off", "p_off_a", "p_off_b", "inv_span", "bias_a", "lim",
        # filters
        "svf_l2", "svf_roll", "svf_gyro",
        # outputs
        "l2", "x_l", "zeta", "zeta_dot", "g1", "dg1", "vartheta", "vartheta_dot", "vartheta_ddot", "beta", "beta_dot",
        "p1", "p2", "x3", "f31_pos", "f31_neg", "c32", "f33",
        "tip_l", "tip_r", "ground_angle", "ground_slope", "roll_rate_diff",
        "primed", "gyro_bias",
        # crop mode (canopy_mode 1): the echo windows of the tips, and the clearance the tip check uses
        "echo_l", "echo_r", "clear_l", "clear_r", "crop", "half_span",
        # float32 fidelity (Core float32 mode): the filters' inputs rounded to binary32, as the C core's are
        "f32_inputs",
    )

    def __init__(self, p: dict[str, float]) -> None:
        self.f32_inputs = False
        self.svf_l2 = SVF2(p["svf_rad_s"])
        self.svf_roll = SVF2(40.0)  # roll derivative for the gyro plausibility check
        self.svf_gyro = SVF2(40.0)  # the same 2nd-order low-pass on the gyro: equal phase lag
        self.primed = False
        self.l2 = self.x_l = self.zeta = self.zeta_dot = 0.0
        self.g1 = 0.5
        self.dg1 = 0.0
        self.vartheta = self.vartheta_dot = self.vartheta_ddot = self.beta = self.beta_dot = 0.0
        self.p1 = self.p2 = self.x3 = 0.0
        self.f31_pos = self.f31_neg = 1.0
        self.c32 = self.f33 = 0.0
        self.tip_l = self.tip_r = 0.0
        self.clear_l = self.clear_r = self.half_span = 0.0
        self.ground_angle = self.ground_slope = self.roll_rate_diff = 0.0
        self.gyro_bias = 0.0
        self.echo_l = EchoWindow()
        self.echo_r = EchoWindow()
        self.crop = False
        self.configure(p)

    def configure(self, p: dict[str, float]) -> None:
        """Derived constants (only when parameters change)."""
        self.lk = Linkage.from_params(p)
        self.smax = p["stroke_max_m"]
        self.a1 = p["a1_m2"]
        self.a2 = p["a2_m2"]
        self.v01 = p["v01_m3"]
        self.v02 = p["v02_m3"]
        self.ps = p["ps_pa"]
        self.pr = p["pr_pa"]
        self.inv_ip = 1.0 / p["i_p_kgm2"]
        self.tip_off_l = p["tip_left_offset_m"]
        self.tip_off_r = p["tip_right_offset_m"]
        self.imu_off = p["imu_offset_rad"]
        self.gyro_off = p["imu_rate_offset_rad_s"]
        self.p_off_a = p["p_a_offset_pa"]
        self.p_off_b = p["p_b_offset_pa"]
        self.inv_span = 0.5 / p["half_span_m"]
        self.half_span = p["half_span_m"]
        tau = p["gyro_bias_tau_s"]
        self.bias_a = H_S / tau if tau > 0.0 else 0.0
        self.lim = Limits(p)
        self.svf_l2 = SVF2(p["svf_rad_s"])
        self.primed = False
        self.crop = choice(p, "canopy_mode") == 1
        for w in (self.echo_l, self.echo_r):
            w.configure(choice(p, "canopy_n"), choice(p, "canopy_k"), p["canopy_lpf_rad_s"])

    def kinematics(self, stroke: float) -> None:
        """eq. 1 (corrected #1) and eq. 5 with dg1/dzeta: zeta, g1, dg1 from the stroke (firmware.linkage).

        The stroke is clamped to the usable 0 .. stroke_max_m (a reading beyond it is the supervisor's
        stroke range fault): with the linkage checked at load (params.check_linkage), l2 > 0 and
        g1 >= its end-of-stroke value > 0, so the divisions here and by g1 downstream are bounded.
        """
        smax = self.smax
        stroke = 0.0 if stroke < 0.0 else (smax if stroke > smax else stroke)
        lk = self.lk
        lk.joint_into(stroke, self)  # l2, x_l, zeta, g1 (eq. 5, = dl2/dzeta), dg1 = d g1 / d zeta
        if self.g1 < G1_MIN_M or self.l2 < 1e-3:
            # floors, never reached on a linkage that passed check_linkage (g1 ~ 0.53 m there): a parameter
            # set that skipped the check cannot divide by zero in zeta_dot or in the laws' 1/g1 (the C core
            # has the same floors)
            l2g = self.l2 if self.l2 > 1e-3 else 1e-3
            ang = lk.angle_rad(self.l2)
            g1 = lk.g1_m_rad(math.sin(ang), l2g)
            if g1 < G1_MIN_M:
                g1 = G1_MIN_M
            self.g1 = g1
            self.dg1 = lk.dg1_m(math.cos(ang), g1, l2g)

    def update(self, inp: Inputs) -> None:
        """One estimation step from the latest samples (eq. 1-3, 5, 12, 13)."""
        stroke = inp.stroke_m.value
        smax = self.smax
        stroke = 0.0 if stroke < 0.0 else (smax if stroke > smax else stroke)  # see kinematics()
        lim = self.lim  # every input saturated to its designed range (Limits) before it reaches a state
        th = sat(inp.imu_roll_rad.value - self.imu_off, lim.th)
        thd = sat(inp.imu_rate_rad_s.value - self.gyro_off, lim.rate)
        if not self.primed:
            # filters x_L = l2 - l20 (small: binary32 keeps its increments), the same derivative as l2's (ob_estimation.c)
            self.svf_l2.reset(stroke - self.lk.stroke_at_l20_m)
            self.svf_roll.reset(th)
            self.svf_gyro.reset(thd)
            self.gyro_bias = 0.0
            self.primed = True
        self.kinematics(stroke)
        svf = self.svf_l2
        if self.f32_inputs:  # the SVF2 carries u_last: a double input against a binary32 u_last drifts its e
            self.x_l = f32(self.x_l)
            th = f32(th)
            thd = f32(thd)
        svf.step(self.x_l)
        g1 = self.g1
        # eq. 2 inverted: zeta_dot = x_L_dot / g1, x_L_dot from the SVF (model_notes #20)
        zd = sat(svf.yd / g1, lim.zd)
        self.zeta_dot = zd
        self.vartheta = th
        self.vartheta_dot = thd - self.gyro_bias  # residual bias (drift since `zero`) tracked below
        self.beta = self.zeta + th  # eq. 3
        # eq. 3 with the bias-corrected gyro (the raw one left the loop a mean tracking offset: 0.045 deg on
        # field --param-error 0.3 seed 2 with the SIL's seeded 0.1 deg/s bias, 0.001 deg with none)
        self.beta_dot = zd + self.vartheta_dot
        # gyro vs differentiated roll (plausibility), both through the same 2nd-order filter so a real
        # roll rate cancels exactly (a 1st-order gyro filter against the 2nd-order derivative left
        # half the rate as a phase error at the 1 Hz pendulum mode and tripped the check)
        sr = self.svf_roll
        sr.step(th)
        sg = self.svf_gyro
        sg.step(thd)
        self.roll_rate_diff = sg.y - sr.yd
        self.vartheta_ddot = sg.yd  # the gyro low-pass's derivative: pendulum acceleration (zeta'' for the law)
        # gyro bias drift: the gyro minus the differentiated roll (equal filters, so real motion cancels) is the
        # residual bias plus noise; a first-order low-pass (gyro_bias_tau_s) of it is subtracted next tick.
        # Not fed back into this difference, so the plausibility check above still sees the raw gyro.
        self.gyro_bias = sat(self.gyro_bias + self.bias_a * (self.roll_rate_diff - self.gyro_bias), lim.bias)
        # pressures, x3 = (A1 P1 - A2 P2)/I_P (eq. 12, I_P per model_notes #6b)
        # transducer offsets (zeroed with the pump off) removed here, so x3, f31 and f33 see the corrected
        # pressures; the supervisor's over-pressure check stays on the raw reading (what the transmitter sent)
        p1 = sat(inp.p_a_pa.value - self.p_off_a, lim.p)
        p2 = sat(inp.p_b_pa.value - self.p_off_b, lim.p)
        self.p1 = p1
        self.p2 = p2
        a1 = self.a1
        a2 = self.a2
        self.x3 = (a1 * p1 - a2 * p2) * self.inv_ip
        xl = self.x_l
        v1 = self.v01 + a1 * xl
        v2 = self.v02 - a2 * xl
        if v1 < 1e-7:
            v1 = 1e-7
        if v2 < 1e-7:
            v2 = 1e-7
        r1v = a1 / v1
        r2v = a2 / v2
        ps = self.ps
        pr = self.pr
        # eq. 9 both branches (sign chosen by the law, model_notes #13); sqrt args floored at 0
        dps1 = ps - p1
        dp1r = p1 - pr
        dp2r = p2 - pr
        dps2 = ps - p2
        s_ps1 = math.sqrt(dps1) if dps1 > 0.0 else 0.0
        s_p1r = math.sqrt(dp1r) if dp1r > 0.0 else 0.0
        s_p2r = math.sqrt(dp2r) if dp2r > 0.0 else 0.0
        s_ps2 = math.sqrt(dps2) if dps2 > 0.0 else 0.0
        f31p = r1v * s_ps1 + r2v * s_p2r  # u >= 0
        f31n = r1v * s_p1r + r2v * s_ps2  # u < 0
        fmin = 1e-3 * (r1v + r2v) * math.sqrt(ps)  # keeps u = N/(theta4 f31) finite at a pressure limit
        self.f31_pos = f31p if f31p > fmin else fmin
        self.f31_neg = f31n if f31n > fmin else fmin
        self.c32 = a1 * r1v + a2 * r2v  # f32 = c32 g1 * (rate), eq. 13
        self.f33 = (r1v + r2v) * (p1 - p2)  # eq. 13 with P_L
        # tips: boom-to-ground angle (positive: right tip higher above the ground)
        hl = sat(inp.tip_left_m.value - self.tip_off_l, lim.tip)
        hr = sat(inp.tip_right_m.value - self.tip_off_r, lim.tip)
        if self.crop:
            # the canopy top (nearest echoes) for the reference, the farthest echo for the clearance check, in
            # the window of each tip's readings taken as if the boom were level (+/- s sin beta): the window and
            # its low-pass see the surface under the tip, not the boom's own roll, which is added back after
            bs = self.half_span * math.sin(self.beta)
            el = self.echo_l
            er = self.echo_r
            el.push(hl + bs, inp.tip_left_m.count)
            er.push(hr - bs, inp.tip_right_m.count)
            self.clear_l = el.far - bs
            self.clear_r = er.far + bs
            hl = el.track() - bs
            hr = er.track() + bs
        else:
            self.clear_l = hl
            self.clear_r = hr
        self.tip_l = hl
        self.tip_r = hr
        ga = math.atan((hr - hl) * self.inv_span)
        self.ground_angle = ga
        self.ground_slope = self.beta - ga  # absolute slope of the ground line under the tips

    def round32(self) -> None:
        """float32 fidelity: round the filter states."""
        self.svf_l2.round32()
        self.svf_roll.round32()
        self.svf_gyro.round32()
