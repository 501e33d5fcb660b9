"""The P-Q-R linkage: the one home of the cylinder kinematics (paper eq. 1, 2, 5).

The cylinder Q-R (length l2) closes the triangle P-Q-R; the angle at P is zeta + zeta0 with zeta the joint
angle (zeta = 0 at l2 = l20). Eq. 1, with the denominator corrected to 2 lPQ lPR (model_notes #1):

    cos(zeta + zeta0) = (lPQ^2 + lPR^2 - l2^2) / (2 lPQ lPR)
    g1 = dl2/dzeta = lPQ lPR sin(zeta + zeta0) / l2                       (eq. 5; x_L' = g1 zeta', eq. 2)
    dg1/dzeta = (lPQ lPR cos(zeta + zeta0) - g1^2) / l2                   (model_notes #6)
    l2 = l20 + (stroke - stroke_at_l20)                                    (the stroke zero is at l20)

Used by the core (``firmware.estimation``), the plant (``sim_target.plant``, which goes the other way:
zeta -> l2), the plant's calibration map (``sim_target.params``) and the bench tools. Pure float
arithmetic, no allocation; the methods without a branch or a math call (``l2_m``, ``cos_angle``,
``g1_m_rad``, ``dg1_m``) also take numpy arrays, which is how ``host_tools.bench.identify`` uses them.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

KEYS = ("l_pq_m", "l_pr_m", "l20_m", "stroke_at_l20_m")


class Linkage:
    __slots__ = ("l_pq_m", "l_pr_m", "l20_m", "stroke_at_l20_m", "a_pp_m2", "two_a_m2", "lqlr_m2",
                 "cos_zeta0", "zeta0_rad")

    def __init__(self, l_pq_m: float, l_pr_m: float, l20_m: float, stroke_at_l20_m: float) -> None:
        self.l_pq_m = l_pq_m
        self.l_pr_m = l_pr_m
        self.l20_m = l20_m
        self.stroke_at_l20_m = stroke_at_l20_m
        self.a_pp_m2 = l_pq_m * l_pq_m + l_pr_m * l_pr_m
        self.two_a_m2 = 2.0 * l_pq_m * l_pr_m
        self.lqlr_m2 = 0.5 * self.two_a_m2  # lPQ lPR (exact: scaling by 2 and 0.5)
        self.cos_zeta0 = self.cos_angle(l20_m)
        self.zeta0_rad = math.acos(max(-1.0, min(1.0, self.cos_zeta0)))

    @classmethod
    def from_params(cls, p: Mapping[str, float]) -> Linkage:
        """From a parameter set holding ``l_pq_m l_pr_m l20_m stroke_at_l20_m`` (controller or plant)."""
        return cls(p["l_pq_m"], p["l_pr_m"], p["l20_m"], p["stroke_at_l20_m"])

    def closes(self, l2_m: float) -> bool:
        """True if a cylinder of length l2 closes the triangle (|lPQ - lPR| < l2 < lPQ + lPR)."""
        return abs(self.l_pq_m - self.l_pr_m) < l2_m < self.l_pq_m + self.l_pr_m

    # -- stroke -> joint (the core, the tools) ----------------------------------------------------------
    def l2_m(self, stroke_m):
        """Cylinder length from the stroke reading."""
        return self.l20_m + (stroke_m - self.stroke_at_l20_m)

    def cos_angle(self, l2_m):
        """cos(zeta + zeta0) from the cylinder length (eq. 1, corrected), not clamped."""
        return (self.a_pp_m2 - l2_m * l2_m) / self.two_a_m2

    def angle_rad(self, l2_m: float) -> float:
        """zeta + zeta0 from the cylinder length (eq. 1), the cosine clamped to [-1, 1]."""
        c = self.cos_angle(l2_m)
        c = -1.0 if c < -1.0 else (1.0 if c > 1.0 else c)
        return math.acos(c)

    def zeta_rad(self, stroke_m: float) -> float:
        """Joint angle zeta from the stroke reading (eq. 1)."""
        return self.angle_rad(self.l2_m(stroke_m)) - self.zeta0_rad

    def g1_m_rad(self, sin_angle, l2_m):
        """g1 = dl2/dzeta (eq. 5) from sin(zeta + zeta0) and l2."""
        return self.lqlr_m2 * sin_angle / l2_m

    def dg1_m(self, cos_angle, g1_m_rad, l2_m):
        """d g1 / d zeta (model_notes #6) from cos(zeta + zeta0), g1 and l2."""
        return (self.lqlr_m2 * cos_angle - g1_m_rad * g1_m_rad) / l2_m

    def joint_into(self, stroke_m: float, out) -> None:
        """The core's one-call form of ``l2_m``, ``angle_rad``, ``g1_m_rad`` and ``dg1_m`` (the same arithmetic,
        inlined: 0.4 us a tick less than five calls; tests/test_linkage.py holds them equal). Writes
        ``out.l2``, ``out.x_l``, ``out.zeta``, ``out.g1``, ``out.dg1``; allocates nothing."""
        l2 = self.l20_m + (stroke_m - self.stroke_at_l20_m)
        c = (self.a_pp_m2 - l2 * l2) / self.two_a_m2
        c = -1.0 if c < -1.0 else (1.0 if c > 1.0 else c)
        ang = math.acos(c)  # zeta + zeta0
        lqlr = self.lqlr_m2
        g1 = lqlr * math.sin(ang) / l2
        out.l2 = l2
        out.x_l = l2 - self.l20_m
        out.zeta = ang - self.zeta0_rad
        out.g1 = g1
        out.dg1 = (lqlr * math.cos(ang) - g1 * g1) / l2

    def g1_at_zero_m_rad(self) -> float:
        """g1 at zeta = 0 (l2 = l20): the calibration maps' linearisation point."""
        return self.g1_m_rad(math.sqrt(1.0 - self.cos_zeta0 * self.cos_zeta0), self.l20_m)

    # -- joint -> stroke (the plant) --------------------------------------------------------------------
    def l2_from_cos_m(self, cos_angle: float) -> float:
        """Cylinder length from cos(zeta + zeta0) (eq. 1 inverted: the cosine rule)."""
        return math.sqrt(self.a_pp_m2 - self.two_a_m2 * cos_angle)

    def stroke_m(self, l2_m: float) -> float:
        """Stroke reading at cylinder length l2 (inverse of ``l2_m``)."""
        return self.stroke_at_l20_m + l2_m - self.l20_m
