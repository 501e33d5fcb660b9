"""Online adaptation of the valve gain theta4 and the compliance gain theta5 (NRCDC only; not in the paper).

The D2 observer's estimate is the part of x3' the model m3 = th4 f31 u - th5 f32 - th6 f33 (eq. 16) misses.
With relative errors a4, a5 (th4 = th4n (1 + a4), th5 = th5n (1 + a5)) it contains
  D2 ~ da4 r4 + da5 r5,   r4 = th4n f31 u,  r5 = -th5n f32,
so a normalised gradient step on D2 (composite adaptation: the observer's estimate is the prediction error)
  a += gamma h D2 r / (nu^2 + |r|^2),   |a| <= a_max (projection)
moves the model towards the machine; the observer then only has the residual left, which is smaller and
slower. nu (x3' units) keeps the step small when the regressors are small (no excitation).

adapt_mode picks the regressor (params.ADAPT_*):
  0 common (default): one factor a4 = a5 on both, regressor r4 + r5. theta4 = beta_e k_u / I_P and
    theta5 = beta_e / I_P share beta_e / I_P, the least certain number on a data sheet (air in the hoses, the
    boom's load); their ratio, the valve's k_u, is what sets the f32 flow the law feeds forward, and it stays.
  1 theta4 only (r5 dropped).
  2 theta4 and theta5 independently.
In closed loop u mostly supplies the f32 flow, so r4 ~ -r5 and modes 1 and 2 move the f32 feed-forward
itself towards full compensation, the negative damping f32_comp avoids: on the field with --param-error 0.3,
mode 2 limit-cycled seed 8 at 2.1 Hz (52 % saturated), mode 1 with adapt_max 0.5 seed 4 at 3.1 Hz (37 %);
mode 0 did neither (docs/control_quality.md).
"""

from __future__ import annotations

from firmware.fmath import f32
from firmware.params import ADAPT_COMMON, ADAPT_THETA4, choice

H_S = 1e-3


class ValveAdapt:
    """a4, a5 and the adapted th4, th5; ``step(d2, r4, r5)`` once per tick while the law is active."""

    __slots__ = ("gamma", "nu2", "a_max", "mode", "a4", "a5", "th4n", "th5n", "th4", "th5")

    def __init__(self, p: dict[str, float]) -> None:
        self.a4 = self.a5 = 0.0
        self.configure(p)

    def configure(self, p: dict[str, float]) -> None:
        self.gamma = p["adapt_gain"]
        nu = p["adapt_nu"]
        self.nu2 = nu * nu
        self.a_max = p["adapt_max"]
        self.mode = choice(p, "adapt_mode")
        self.th4n = p["theta4"]
        self.th5n = p["theta5"] * p["f32_comp"]
        self.reset()

    def reset(self) -> None:
        self.a4 = self.a5 = 0.0
        self.th4 = self.th4n
        self.th5 = self.th5n

    def step(self, d2: float, r4: float, r5: float) -> None:
        g = self.gamma
        if g <= 0.0:
            return
        am = self.a_max
        if self.mode == ADAPT_COMMON:
            r = r4 + r5
            a = self.a4 + g * H_S * d2 * r / (self.nu2 + r * r)
            a4 = a5 = -am if a < -am else (am if a > am else a)
        else:
            if self.mode == ADAPT_THETA4:
                r5 = 0.0  # a5 stays 0 and the normalisation sees r4 alone
            k = g * H_S * d2 / (self.nu2 + r4 * r4 + r5 * r5)
            a4 = self.a4 + k * r4
            a5 = self.a5 + k * r5
            a4 = -am if a4 < -am else (am if a4 > am else a4)
            a5 = -am if a5 < -am else (am if a5 > am else a5)
        self.a4 = a4
        self.a5 = a5
        self.th4 = self.th4n * (1.0 + a4)
        self.th5 = self.th5n * (1.0 + a5)

    def round32(self) -> None:
        self.a4 = f32(self.a4)
        self.a5 = f32(self.a5)
