"""Small scalar helpers for the core: float32 rounding, friction shape, eq. 29 gain check.

No numpy; nothing here allocates containers in the tick.
"""

from __future__ import annotations

import math
from array import array

_F32 = array("f", [0.0])
TWO_OVER_PI = 2.0 / math.pi
U32 = 0xFFFFFFFF  # the core's clock and counters are uint32 (the C core's types): differences are modular
AGE_CAP_US = 1_000_000_000  # monitors hold an age at this (~17 min), so no age ever wraps the 32-bit clock


def sdiff_us(a: int, b: int) -> int:
    """a - b on the uint32 microsecond clock, as a signed difference (|a - b| < 2^31 us, ~35 min)."""
    return ((a - b + 0x80000000) & U32) - 0x80000000


def f32(x: float) -> float:
    """Round to the nearest IEEE-754 binary32 (the DSP target's float) via a preallocated array."""
    _F32[0] = x
    return _F32[0]


def sf(x2: float, c: float) -> float:
    """Friction shape function Sf = (2/pi) atan(c x2), range +-1 (section 4.2, corrected per model_notes #27)."""
    return TWO_OVER_PI * math.atan(c * x2)


def dsf(x2: float, c: float) -> float:
    """dSf/dx2 = (2/pi) c / (1 + (c x2)^2)."""
    cx = c * x2
    return TWO_OVER_PI * c / (1.0 + cx * cx)


def eig3sym(a11: float, a12: float, a13: float, a22: float, a23: float, a33: float) -> tuple[float, float, float]:
    """Eigenvalues (ascending) of a real symmetric 3x3 matrix, closed form (trigonometric method)."""
    p1 = a12 * a12 + a13 * a13 + a23 * a23
    q = (a11 + a22 + a33) / 3.0
    if p1 == 0.0:
        e = sorted((a11, a22, a33))
        return e[0], e[1], e[2]
    p2 = (a11 - q) ** 2 + (a22 - q) ** 2 + (a33 - q) ** 2 + 2.0 * p1
    p = math.sqrt(p2 / 6.0)
    b11, b22, b33 = (a11 - q) / p, (a22 - q) / p, (a33 - q) / p
    b12, b13, b23 = a12 / p, a13 / p, a23 / p
    detb = b11 * (b22 * b33 - b23 * b23) - b12 * (b12 * b33 - b23 * b13) + b13 * (b12 * b23 - b22 * b13)
    r = max(-1.0, min(1.0, detb / 2.0))
    phi = math.acos(r) / 3.0
    e1 = q + 2.0 * p * math.cos(phi)  # largest
    e3 = q + 2.0 * p * math.cos(phi + 2.0 * math.pi / 3.0)  # smallest
    e2 = 3.0 * q - e1 - e3
    return e3, e2, e1


def lambda29(k1: float, k2: float, k3: float, theta_a: float, theta3: float, sf_dmin: float,
             g1: float) -> tuple[float, float, float, float, float, float]:
    """Matrix Lambda of eq. 29 (upper triangle a11, a12, a13, a22, a23, a33).

    theta_a is theta1n in the paper's print and theta2n in the corrected form (model_notes #25/#26).
    """
    n = abs(k1 + k2 - theta_a - theta3 * sf_dmin)
    return k1, -0.5, 0.0, k2 - 0.5, -0.5 * g1, 0.5 * (2.0 * k3 - n - 1.0)


def gain_check(k1: float, k2: float, k3: float, theta_a: float, theta3: float, sf_dmin: float,
               g1_max: float) -> float:
    """Smallest eigenvalue of eq. 29's Lambda as printed (no 1/g1) at the largest |g1|; the paper's form,
    kept for model_notes #4/#26. The interlock uses ``gain_check_impl``."""
    return eig3sym(*lambda29(k1, k2, k3, theta_a, theta3, sf_dmin, g1_max))[0]


def lambda_impl(k1: float, k2: float, k3: float, theta2: float, theta3: float, sf_dmin: float, sf_dmax: float,
                g1: float) -> tuple[float, float, float, float, float, float]:
    """Lambda of the error dynamics the law implements (laws.Backstepping, eq. 20-27 corrected), at one g1.

    With alpha2 = n / g1 (eq. 23) and u of eq. 27 (no -g1 z2 term): z1' = z2 - k1 z1,
    z2' = -k2 z2 + g1 z3 + D1~, z3' = -k3 z3 - (d alpha2 / d x2) D1~ + D2~, where the law's alpha2c' uses
    the estimated x2' and so carries d alpha2 / d x2 = (theta2 + theta3 Sf' - k1 - k2) / g1 times D1~
    (model_notes #25: the paper prints theta1 and drops the 1/g1). V = (z1^2 + z2^2 + z3^2) / 2 and
    |ab| <= (a^2 + b^2) / 2 on the D~ products give V' <= -z' Lambda z + (D~ terms) with this Lambda;
    Sf' ranges over sf_dmin .. sf_dmax, and the bound is linear in it, so its ends are the worst case.
    """
    base = k1 + k2 - theta2
    n = max(abs(base - theta3 * sf_dmin), abs(base - theta3 * sf_dmax)) / abs(g1)
    return k1, -0.5, 0.0, k2 - 0.5, -0.5 * g1, 0.5 * (2.0 * k3 - n - 1.0)


def gain_check_impl(k1: float, k2: float, k3: float, theta2: float, theta3: float, sf_dmin: float,
                    sf_dmax: float, g1: float) -> float:
    """Smallest eigenvalue of ``lambda_impl`` at one g1 (m/rad); > 0 means positive definite."""
    return eig3sym(*lambda_impl(k1, k2, k3, theta2, theta3, sf_dmin, sf_dmax, g1))[0]
