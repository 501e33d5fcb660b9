"""Disturbance observers for D1 (mismatched) and D2 (matched), eq. 18 corrected (model_notes 1.2 #19, #21, 3).

Model (eq. 16 with +D, #17):  x2' = m2 + D1,  m2 = g1 x3 - th1 x1 - th2 x2 - th3 Sf
                               x3' = m3 + D2,  m3 = th4 f31 u - th5 f32 - th6 f33   (u: applied, saturated)
FTDO (Levant, non-recursive form of the corrected eq. 18), e0 = z0 - y2, e3 = z3 - y3:
  z0' = -a1 |e0|^(2/3) sgn e0 + z1 + m2,  z1' = -a2 sqrt(a1) |e0|^(1/3) sgn e0 + z2,  z2' = -a3 sgn e0
  z3' = -a4 |e3|^(1/2) sgn e3 + z4 + m3,  z4' = -a5 sgn e3
z1 -> D1, z2 -> D1', z4 -> D2. Discretised at h = 1 ms either
  implicit (backward Euler, model_notes 3.2): exact monotone solve, cubic by Newton from above with a
  fixed iteration count, quadratic in closed form, in the error form: the state is e(k) = z(k) - y(k)
  (z0 = y2 + e0, z3 = y3 + e3), E = e(k-1) + (y(k-1) - y(k)) + h (m + z) (+ h^2 z2), e(k) = sg s^3
  (sg s^2) from the solve; the same update, but binary32 then resolves E as finely as the double
  core does inside the set-valued zone |E| <= h^3 a3 (h^2 a5); or
  explicit Euler (what the paper implies; numerically chatters at 1 ms, kept to show it).
ESO alternative: linear, D1 triple pole w1 and D2 double pole w2, explicit Euler (w h << 1).
Order per tick (model_notes 3.4): correct(y(k)) with the stored m(k-1), then the law, then store(m(k)).
"""

from __future__ import annotations

import math

from firmware.estimation import Limits, sat
from firmware.fmath import f32
from firmware.params import OBS_ESO, OBS_FTDO_EXPLICIT, OBS_FTDO_IMPLICIT, choice
from firmware.records import H_S

PAPER_GAINS = (1000.0, 200.0, 150.0, 1000.0, 120.0)


def levant_gains(l1: float, l2: float) -> tuple[float, float, float, float, float]:
    """Levant's scaling: (2 L1^(1/3), 1.5 L1^(1/2), 1.1 L1, 1.5 L2^(1/2), 1.1 L2)."""
    return 2.0 * l1 ** (1.0 / 3.0), 1.5 * math.sqrt(l1), 1.1 * l1, 1.5 * math.sqrt(l2), 1.1 * l2


class Observers:
    """D1, D1' and D2 estimates (d1, d1dot, d2) from y2 = x2 and y3 = x3 measurements."""

    __slots__ = ("kind", "a1", "a2", "a3", "a4", "a5", "b1", "n_iter", "w1", "w2", "d1_max", "d2_max",
                 "y2_lim", "y3_lim", "z2_lim", "z0", "z1", "z2", "z3", "z4", "m2", "m3", "d1", "d1dot", "d2", "enabled",
                 "e0", "e3", "y2_last", "y3_last")

    def __init__(self, p: dict[str, float], enabled: bool = True) -> None:
        self.enabled = enabled
        self.z0 = self.z1 = self.z2 = self.z3 = self.z4 = 0.0
        self.m2 = self.m3 = 0.0
        self.d1 = self.d1dot = self.d2 = 0.0
        # the implicit FTDO carries its errors e0 = z0 - y2, e3 = z3 - y3 and the last y2, y3 (z0 = y2 + e0):
        # in binary32 a z0 ~ y2 resolves E no finer than ulp(y2), coarser than the set-valued zone h^3 a3, and
        # the sign decisions (each a permanent +-2 h a3 on z2, +-2 h a5 on z4) then follow the rounding
        self.e0 = self.e3 = self.y2_last = self.y3_last = 0.0
        self.configure(p)

    def configure(self, p: dict[str, float]) -> None:
        self.kind = choice(p, "observer")
        if choice(p, "ftdo_paper_gains") == 1:
            g = PAPER_GAINS
        else:
            g = levant_gains(p["ftdo_l1"], p["ftdo_l2"])
        self.a1, self.a2, self.a3, self.a4, self.a5 = g
        self.b1 = self.a2 * math.sqrt(self.a1)  # non-recursive second gain a2 sqrt(a1)
        self.n_iter = choice(p, "ftdo_newton_iter")
        self.w1 = p["eso_w1_rad_s"]
        self.w2 = p["eso_w2_rad_s"]
        self.d1_max = p["d1_max"]
        self.d2_max = p["d2_max"]
        # designed ranges (docs/ranges.md), anti-windup for a fault or a held observer, inactive nominally:
        # z0 estimates y2 = beta_dot, which the estimator keeps inside Limits, and an estimate beyond is
        # wrong by construction; z2 = D1' moves at most a3 per second (z2' = -a3 sgn e): ten seconds of
        # full slew. z3 is not held to the range of x3: after arming with a model error it runs well
        # beyond it (2.3 times in the lab --param-error 0.3 run) while z4 finds D2. Its error
        # e3 = z3 - y3 obeys e3' = -a4 |e3|^(1/2) sgn e3 + (z4 + m3 - x3'), the bracket within
        # 2 (m3 + d2_max) (Limits.m3; x3' = m3 + D2 in the plant), so |e3| stays within (2 (m3 + d2_max) / a4)^2
        # (the ESO's error gain 1/w2^2 is smaller still)
        lim = Limits(p)
        self.y2_lim = lim.bd
        e3 = 2.0 * (lim.m3 + self.d2_max) / self.a4
        self.y3_lim = lim.x3 + e3 * e3
        self.z2_lim = 10.0 * self.a3

    def _at(self, y2: float, y3: float) -> None:
        """The output states at the measurements: errors zero."""
        self.z0 = self.y2_last = y2
        self.z3 = self.y3_last = y3
        self.e0 = self.e3 = 0.0

    def reset(self, y2: float, y3: float) -> None:
        self._at(y2, y3)
        self.z1 = self.z2 = self.z4 = 0.0
        self.m2 = self.m3 = 0.0
        self.d1 = self.d1dot = self.d2 = 0.0

    def reprime(self, y2: float, y3: float) -> None:
        """Pressures back after a loss (issue 12 item 7): the observers were held while x3 was frozen or
        bad; restart their output states from the measurements, keep the disturbance estimates."""
        self._at(y2, y3)

    def prime(self, y2: float, y3: float, m2: float, m3: float) -> None:
        """Bumpless start (not in the paper): seed the estimates with the quasi-static disturbances.

        At arm the boom is held (valve blocked), so x2' ~ 0 and x3' ~ 0, and eq. 16 gives D1 = -m2,
        D2 = -m3. Starting from zero instead, the slew-limited FTDO (|D1'| <= a3) needs seconds to find the
        gravity/mount offset, and the law pushes the valve to saturation meanwhile.
        """
        self._at(y2, y3)
        self.z1 = self.d1 = max(-self.d1_max, min(self.d1_max, -m2))
        self.z4 = self.d2 = max(-self.d2_max, min(self.d2_max, -m3))
        self.z2 = self.d1dot = 0.0
        self.m2 = m2
        self.m3 = m3

    def correct(self, y2: float, y3: float) -> None:
        """Advance the observers from k-1 to k with y(k) and the stored m(k-1)."""
        if not self.enabled:
            return
        k = self.kind
        if k == OBS_FTDO_IMPLICIT:
            self._implicit(y2, y3)
        elif k == OBS_ESO:
            self._eso(y2, y3)
        elif k == OBS_FTDO_EXPLICIT:
            self._explicit(y2, y3)
        if k != OBS_FTDO_IMPLICIT:  # the explicit forms carry z0, z3: their errors follow
            self.e0 = self.z0 - y2
            self.e3 = self.z3 - y3
        if abs(self.z0) > self.y2_lim:
            self.z0 = sat(self.z0, self.y2_lim)
            self.e0 = self.z0 - y2
        if abs(self.z3) > self.y3_lim:
            self.z3 = sat(self.z3, self.y3_lim)
            self.e3 = self.z3 - y3
        self.y2_last = y2
        self.y3_last = y3
        self.z2 = sat(self.z2, self.z2_lim)
        d1 = self.z1
        dm = self.d1_max
        if d1 > dm:
            d1 = self.z1 = dm
        elif d1 < -dm:
            d1 = self.z1 = -dm
        d2 = self.z4
        dm = self.d2_max
        if d2 > dm:
            d2 = self.z4 = dm
        elif d2 < -dm:
            d2 = self.z4 = -dm
        self.d1 = d1
        self.d1dot = self.z2
        self.d2 = d2

    def store(self, m2: float, m3: float) -> None:
        """Model terms m(k) with the applied, saturated u (used by the next correct())."""
        self.m2 = m2
        self.m3 = m3

    def _implicit(self, y2: float, y3: float) -> None:
        """Backward Euler of the FTDO: exact solve for e(k) (model_notes 3.2)."""
        h = H_S
        a1 = self.a1
        b1 = self.b1
        a3 = self.a3
        # D1 observer: e = E - h^3 a3 sg - h^2 b1 |e|^(1/3) sg - h a1 |e|^(2/3) sg, with
        # E = z0(k-1) + h m2 + h z1 + h^2 z2 - y2(k) in the error form e0 + (y2(k-1) - y2(k)) + ...
        big_e = self.e0 + (self.y2_last - y2) + h * self.m2 + h * self.z1 + h * h * self.z2
        ae = abs(big_e)
        h3a3 = h * h * h * a3
        if ae <= h3a3:  # e = 0: the sign is set-valued, sg = E / (h^3 a3) in [-1, 1]
            sg = big_e / h3a3
            p13 = 0.0
            p23 = 0.0
            s = 0.0
        else:
            sg = 1.0 if big_e > 0.0 else -1.0
            c = ae - h3a3
            ca = h * a1
            cb = h * h * b1
            # s^3 + ca s^2 + cb s = c, s = |e|^(1/3): Newton from above (convex, monotone => no overshoot)
            s = c ** (1.0 / 3.0)
            s2 = math.sqrt(c / ca)
            if s2 < s:
                s = s2
            s3 = c / cb
            if s3 < s:
                s = s3
            i = self.n_iter  # fixed count (no range object in the tick)
            while i > 0:
                f = ((s + ca) * s + cb) * s - c
                s -= f / ((3.0 * s + 2.0 * ca) * s + cb)
                i -= 1
            if s < 0.0:
                s = 0.0
            p13 = s * sg
            p23 = s * s * sg
        z2 = self.z2 - h * a3 * sg
        z1 = self.z1 + h * (-b1 * p13 + z2)
        self.e0 = p23 * s  # e(k) = sg s^3: z0(k) - y2(k) of the update z0 += h (-a1 p23 + z1 + m2)
        self.z0 = y2 + self.e0
        self.z1 = z1
        self.z2 = z2
        # D2 observer: e = E - h^2 a5 sg - h a4 |e|^(1/2) sg, closed form
        a4 = self.a4
        a5 = self.a5
        big_e = self.e3 + (self.y3_last - y3) + h * self.m3 + h * self.z4
        ae = abs(big_e)
        h2a5 = h * h * a5
        if ae <= h2a5:
            sg = big_e / h2a5
            p12 = 0.0
            s = 0.0
        else:
            sg = 1.0 if big_e > 0.0 else -1.0
            c = ae - h2a5
            aa = h * a4
            s = 2.0 * c / (aa + math.sqrt(aa * aa + 4.0 * c))
            p12 = s * sg
        z4 = self.z4 - h * a5 * sg
        self.e3 = p12 * s  # e(k) = sg s^2: z3(k) - y3(k) of the update z3 += h (-a4 p12 + z4 + m3)
        self.z3 = y3 + self.e3
        self.z4 = z4

    def _explicit(self, y2: float, y3: float) -> None:
        """Forward Euler of the corrected recursive eq. 18 (the paper's implied scheme)."""
        h = H_S
        e0 = self.z0 - y2
        w0 = -self.a1 * abs(e0) ** (2.0 / 3.0) * _sgn(e0) + self.z1
        d = self.z1 - w0
        w1 = -self.a2 * math.sqrt(abs(d)) * _sgn(d) + self.z2
        z2dot = -self.a3 * _sgn(self.z2 - w1)
        self.z0 += h * (w0 + self.m2)
        self.z1 += h * w1
        self.z2 += h * z2dot
        e3 = self.z3 - y3
        w3 = -self.a4 * math.sqrt(abs(e3)) * _sgn(e3) + self.z4
        z4dot = -self.a5 * _sgn(self.z4 - w3)
        self.z3 += h * (w3 + self.m3)
        self.z4 += h * z4dot

    def _eso(self, y2: float, y3: float) -> None:
        """Linear ESO, explicit Euler: (x2 hat, D1, D1') triple pole w1; (x3 hat, D2) double pole w2."""
        h = H_S
        w = self.w1
        e = y2 - self.z0
        z0 = self.z0 + h * (self.m2 + self.z1 + 3.0 * w * e)
        z1 = self.z1 + h * (self.z2 + 3.0 * w * w * e)
        self.z2 += h * (w * w * w * e)
        self.z0 = z0
        self.z1 = z1
        w = self.w2
        e = y3 - self.z3
        self.z3 += h * (self.m3 + self.z4 + 2.0 * w * e)
        self.z4 += h * (w * w * e)

    def round32(self) -> None:
        self.z0 = f32(self.z0)
        self.z1 = f32(self.z1)
        self.z2 = f32(self.z2)
        self.z3 = f32(self.z3)
        self.z4 = f32(self.z4)
        self.m2 = f32(self.m2)
        self.m3 = f32(self.m3)
        self.e0 = f32(self.e0)
        self.e3 = f32(self.e3)
        self.y2_last = f32(self.y2_last)
        self.y3_last = f32(self.y3_last)


def _sgn(x: float) -> float:
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else 0.0)
