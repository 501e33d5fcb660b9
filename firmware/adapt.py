"""Online adaptation of the valve gain theta4 and the compliance gain theta5 (NRCDC only; not in the paper).

The D2 observer's estimate is the part of x3' the model m3 = th4 f31 u - th5 f32 - th6 f33 (eq. 16) misses.
With relative errors a4, a5 (th4 = th4n (1 + a4), th5 = th5n (1 + a5)) it contains
  D2 ~ da4 r4 + da5 r5,   r4 = th4n f31 u,  r5 = -th5n f32,
so a normalised gradient step on D2 (composite adaptation: the observer's estimate is the prediction error)
  a += gamma h D2 r / (nu^2 + r4^2 + r5^2),   |a| <= a_max (projection)
moves the model towards the machine; the observer then only has the residual left, which is smaller and
slower. By default only a4 adapts (adapt_theta5 = 0, r5 dropped): in closed loop u mostly supplies the f32 flow,
r4 ~ -r5, and the pair is not identifiable from D2 alone (both adapted drove theta5 up, theta4 down and the
field into a 2.1 Hz saturated limit cycle on --param-error 0.3 seed 8). A +/-30 % data-sheet error in theta4/theta5 otherwise reaches D2 at the chassis-roll frequencies,
where the observer lags. nu (x3' units) keeps the step small when the regressors are small (no excitation).
"""

from __future__ import annotations

from firmware.fmath import f32
from firmware.params import choice

H_S = 1e-3


class ValveAdapt:
    """a4, a5 and the adapted th4, th5; ``step(d2, r4, r5)`` once per tick while the law is active."""

    __slots__ = ("gamma", "nu2", "a_max", "th5_on", "a4", "a5", "th4n", "th5n", "th4", "th5")

    def __init__(self, p: dict[str, float]) -> None:
        self.a4 = self.a5 = 0.0
        self.configure(p)

    def configure(self, p: dict[str, float]) -> None:
        self.gamma = p["adapt_gain"]
        nu = p["adapt_nu"]
        self.nu2 = nu * nu
        self.a_max = p["adapt_max"]
        self.th5_on = choice(p, "adapt_theta5") == 1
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
        if not self.th5_on:
            r5 = 0.0  # theta4 only: a5 stays 0 and the normalisation sees r4 alone
        k = g * H_S * d2 / (self.nu2 + r4 * r4 + r5 * r5)
        am = self.a_max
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
