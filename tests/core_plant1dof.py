"""Tiny 1-DOF test plant for the core tests: eq. 4-9 with vartheta = 0 (so zeta = beta), i.e. eq. 14.

I_P beta'' = g1 (A1 P1 - A2 P2) - K beta - C beta' - Af Sf(beta') + tau_d
P1' = be/V1 (-A1 xL' - Ct PL + Q1),  P2' = be/V2 (A2 xL' + Ct PL - Q2)   (leakage sign corrected, #7)
Q1 = ku R1 u, Q2 = ku R2 u (eq. 8-9), xL' = g1 beta'. RK4, 4 sub-steps per 1 ms, ZOH on u.
theta of this plant equals the controller defaults exactly (model-matched unless scaled).
"""

from __future__ import annotations

import math

from firmware.estimation import Estimator
from firmware.params import defaults
from firmware.records import Inputs

BE = 700e6
KU = 1.21e-8
CT = 1e-12


class Plant1:
    def __init__(self, scale: float = 1.0, tau_d: float = 0.0) -> None:
        p = defaults()
        self.p = p
        self.I = p["i_p_kgm2"] * scale
        self.K = p["theta1"] * p["i_p_kgm2"]
        self.C = p["theta2"] * p["i_p_kgm2"]
        self.Af = p["theta3"] * p["i_p_kgm2"]
        self.kin = Estimator(p)
        self.beta = 0.0
        self.beta_dot = 0.0
        self.p2 = 4.0e6
        self.p1 = p["a2_m2"] / p["a1_m2"] * self.p2
        self.tau_d = tau_d
        self.t = 0.0
        self.ps = p["ps_pa"]
        self.pr = p["pr_pa"]

    def stroke_of(self, zeta: float) -> float:
        p = self.p
        a = p["l_pq_m"] ** 2 + p["l_pr_m"] ** 2
        b = 2 * p["l_pq_m"] * p["l_pr_m"]
        z0 = math.acos((a - p["l20_m"] ** 2) / b)
        l2 = math.sqrt(a - b * math.cos(zeta + z0))
        return p["stroke_at_l20_m"] + l2 - p["l20_m"]

    def deriv(self, b, bd, p1, p2, u):
        p = self.p
        s = self.stroke_of(b)
        self.kin.kinematics(s)
        g1 = self.kin.g1
        xl = self.kin.x_l
        a1, a2 = p["a1_m2"], p["a2_m2"]
        v1 = p["v01_m3"] + a1 * xl
        v2 = p["v02_m3"] - a2 * xl
        sf = 2 / math.pi * math.atan(900 * bd)
        bdd = (g1 * (a1 * p1 - a2 * p2) - self.K * b - self.C * bd - self.Af * sf + self.tau_d) / self.I
        if u >= 0:
            r1 = math.sqrt(max(self.ps - p1, 0.0))
            r2 = math.sqrt(max(p2 - self.pr, 0.0))
        else:
            r1 = math.sqrt(max(p1 - self.pr, 0.0))
            r2 = math.sqrt(max(self.ps - p2, 0.0))
        q1 = KU * r1 * u
        q2 = KU * r2 * u
        xld = g1 * bd
        pl = p1 - p2
        dp1 = BE / v1 * (-a1 * xld - CT * pl + q1)
        dp2 = BE / v2 * (a2 * xld + CT * pl - q2)
        return bd, bdd, dp1, dp2

    def step(self, u: float, n: int = 4) -> None:
        h = 1e-3 / n
        for _ in range(n):
            y = (self.beta, self.beta_dot, self.p1, self.p2)
            k1 = self.deriv(*y, u)
            k2 = self.deriv(*[y[i] + 0.5 * h * k1[i] for i in range(4)], u)
            k3 = self.deriv(*[y[i] + 0.5 * h * k2[i] for i in range(4)], u)
            k4 = self.deriv(*[y[i] + h * k3[i] for i in range(4)], u)
            y = [y[i] + h / 6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]) for i in range(4)]
            self.beta, self.beta_dot, self.p1, self.p2 = y
            self.p1 = max(self.p1, 1e4)
            self.p2 = max(self.p2, 1e4)
        self.t += 1e-3

    def feed(self, inp: Inputs, now_us: int, u: float) -> None:
        """Write noise-free truth into the core's inputs, as the HAL would."""
        inp.stroke_m.update(self.stroke_of(self.beta), now_us)
        inp.p_a_pa.update(self.p1, now_us)
        inp.p_b_pa.update(self.p2, now_us)
        hs = self.p["half_span_m"]
        inp.tip_left_m.update(1.5 - hs * math.sin(self.beta), now_us)
        inp.tip_right_m.update(1.5 + hs * math.sin(self.beta), now_us)
        dither = 1e-7 if (now_us // 1000) % 2 else -1e-7  # a real IMU is never bit-identical
        inp.imu_roll_rad.update(dither, now_us)
        inp.imu_rate_rad_s.update(dither, now_us)
        inp.valve_spool.update(u / 10.0, now_us)


def run_closed_loop(core, plant: Plant1, seconds: float, disturbance=None, record=None):
    """Lockstep: plant.step(u) -> feed -> tick. Returns list of (t, beta, x1d, u, d1_hat, d2_hat)."""
    out = []
    u = 0.0
    n = int(seconds * 1000)
    for k in range(1, n + 1):
        now = k * 1000
        if disturbance is not None:
            plant.tau_d = disturbance(plant.t)
        plant.step(u)
        plant.feed(core.inputs, now, u)
        cmd = core.tick(now)
        u = cmd.u_v if cmd.enable else 0.0
        if k == 5:
            core.waive_test_stroke()  # a 1-DOF model without the valve's spool echo the test stroke judges
            assert core.arm(), core.arm_reason()
        tm = core.telemetry
        out.append((plant.t, plant.beta, tm.x1d_rad, u, tm.d1_hat_rad_s2, tm.d2_hat_n_kgm2_s))
    return out


def me_deg(rows, t_from: float) -> float:
    return max(abs(b - r) for t, b, r, *_ in rows if t >= t_from) * 180 / math.pi
