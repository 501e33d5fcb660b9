"""An identification plan sized to the machine, from its calibration (the data sheet): ``design_plan``.

The excitation (host_tools.bench.excite: PRBS on the valve over a proportional hold loop on the joint angle,
a staircase of hold offsets) has five numbers that depend on the machine; a plan tuned on one boom moves
another too little (nothing to regress) or too much (cavitation, end stops). They are chosen here from the
linearised eq. 6-9 + boom row of eq. 14 around the hold position, with the data-sheet values the bench
starts from (theta4..6, I_P, areas, chamber volumes, Ps/Pr, linkage, stroke) and the valve's bandwidth:

* **PRBS clock** ``bit_s``: a PRBS of bit time T has a flat spectrum up to about 0.44/T. The band must
  cover the locked-valve oil-column mode f_h (the frequency that separates beta_e from I_P: the x3
  regressors f31/f32/f33 are collinear below it) with margin, so T = 0.4/f_h; and it must stay inside
  the valve's bandwidth (the flow follows the spool, not the command), so T >= 0.63/f_valve.
* **hold-loop gain** ``kp_v_rad``: the loop keeps the mean position without fighting the excitation; its
  bandwidth kp Kv (Kv = joint rate per volt) is a quarter hertz, and at most 0.15 w_h so that the oil
  column is excited open-loop.
* **hold offsets** ``steps_rad``: +-half the usable joint range (stroke less 10 % at each end, in joint
  angle by eq. 1), so the chamber volumes vary as much as the stroke allows (that separates the dead
  volume from beta_e), less the excursion of the excitation.
* **amplitude** ``amplitude_v``: the one at which the predicted joint-rate RMS (linear response to the
  PRBS spectrum, closed hold loop, valve lag) is ``JOINT_RATE_TARGET_RAD_S``, unless the joint rate's 99 %
  would pass half the abort limit or the excursion a quarter of the usable range; at most 40 % of the
  valve's full scale (its linear range).
* **limits**: ``u_limit_v`` is the same 40 % of full scale (the hold loop's authority for the staircase);
  ``angle_limit_rad`` is the largest offset plus four sigma of the excursion.

The prediction is linear (no Coulomb friction, the sqrt orifice linearised at the hold pressures, no
pendulum mount: the calibration has none). It does not bound the chamber pressures: the undamped linear
oil column overstates their swing several times over (the orifice saturates at Pr and Ps), so the
pressures are judged on the recording instead (identify drops samples near cavitation and the supply;
the information check, ``host_tools.bench.information``, then says whether the run determined the law's
parameters and extends it if only its length is short).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from firmware.linkage import Linkage
from host_tools.bench.excite import ExciteError, Plan

Z99 = 2.576  # two-sided 99 %: the pressure and excursion bounds are on this many sigma of the response
HOLD_BANDWIDTH_RAD_S = 2 * math.pi * 0.25
STROKE_MARGIN = 0.10      # of the stroke, at each end: the end-stop cushions and the staircase's overshoot
AMPLITUDE_MAX = 0.4       # of u_max_v: the valve's linear range
TIP_MARGIN_M = 0.15       # above tip_min_m at the largest tilt (the pendulum swings and the boom sags on top of
                          # zeta: the SIL's 24 m boom sits 0.03 m lower on one tip than the other at rest)
DEFAULT_VALVE_HZ = 10.0   # a proportional valve's -90 deg frequency when the data sheet gives none
# joint-rate RMS the excitation aims at: 15x the Coulomb smoothing width the profile tries (2e-3 rad/s), so
# the friction reversals are short, and well above the stroke-derived rate noise (about 1e-3 rad/s RMS
# behind the 2.5 fc pre-filter); the shipped sets' hand plans gave 0.019 (lab) and 0.049 rad/s (field)
JOINT_RATE_TARGET_RAD_S = 0.03


@dataclass
class Design:
    """The plan and the predicted response it was sized on (SI; reported by ``excite --dry-run``)."""

    plan: Plan
    oil_column_hz: float
    valve_hz: float
    kv_rad_s_v: float
    usable_rad: float
    hold_pa: tuple[float, float]
    sigma_per_v: dict[str, float]
    limits_v: dict[str, float] = field(default_factory=dict)   # amplitude each constraint allows
    binding: str = ""

    def describe(self) -> str:
        p = self.plan
        lines = [
            f"plan sized from the calibration: oil column {self.oil_column_hz:.2f} Hz, valve {self.valve_hz:.1f} Hz, "
            f"{self.kv_rad_s_v * 1e3:.1f} mrad/s per V, usable joint range +-{math.degrees(self.usable_rad):.2f} deg, "
            f"hold pressures {self.hold_pa[0] / 1e6:.2f} / {self.hold_pa[1] / 1e6:.2f} MPa",
            f"  PRBS bit {p.bit_s * 1e3:.0f} ms (band to {0.44 / p.bit_s:.1f} Hz), hold loop {p.kp_v_rad:.1f} V/rad, "
            f"amplitude {p.amplitude_v:.2f} V (bound by {self.binding}; "
            + ", ".join(f"{k} {v:.2f} V" for k, v in self.limits_v.items()) + ")",
            f"  predicted at that amplitude (linear, 99 %): "
            f"joint rate +-{Z99 * self.sigma_per_v['zd'] * p.amplitude_v:.3f} rad/s, excursion "
            f"+-{math.degrees(Z99 * self.sigma_per_v['z'] * p.amplitude_v):.2f} deg",
        ]
        return "\n".join(lines)


def _hold_pressures(a1: float, a2: float, ps: float, pr: float) -> tuple[float, float]:
    """Chamber pressures at rest (no load): flow balance Q1/A1 = Q2/A2 through the orifices with the force
    balance A1 P1 = A2 P2, averaged over the two valve directions (the hold loop dithers about null)."""
    r = a2 / a1
    # u > 0: (Ps - P1)/A1^2 = (P2 - Pr)/A2^2 ; u < 0: (P1 - Pr)/A1^2 = (Ps - P2)/A2^2 ; P2 = P1 / r
    p_up = (ps + pr / r ** 2) / (1.0 + 1.0 / r ** 3)
    p_dn = (pr + ps / r ** 2) / (1.0 + 1.0 / r ** 3)
    p1 = 0.5 * (p_up + p_dn)
    return p1, p1 / r


def design_plan(calib: Mapping[str, float], valve_hz: float | None = None, duration_s: float = 60.0,
                seed: int = 1, kind: str = "prbs", rate_limit_rad_s: float = 0.5,
                tip_height_m: float | None = None) -> Design:
    """The identification plan for this calibration (see the module doc for each choice). ``tip_height_m``:
    the tips' height above the ground with the boom level; the tilt then stays TIP_MARGIN_M above the
    calibration's ``tip_min_m`` (the core's BOOM_LIMIT fault), which bounds the hold offsets too."""
    need = ("theta1", "theta2", "theta4", "theta5", "theta6", "i_p_kgm2", "a1_m2", "a2_m2", "v01_m3", "v02_m3",
            "ps_pa", "pr_pa", "u_max_v", "stroke_max_m", "stroke_at_l20_m", "l_pq_m", "l_pr_m", "l20_m")
    missing = [k for k in need if k not in calib]
    if missing:
        raise ExciteError(f"cannot size the plan: the calibration lacks {', '.join(missing)}")
    c = {k: float(calib[k]) for k in need}
    if not (c["theta4"] > 0 and c["theta5"] > 0 and c["i_p_kgm2"] > 0):
        raise ExciteError("cannot size the plan: theta4, theta5 and i_p_kgm2 must be positive")
    fv = float(valve_hz) if valve_hz else DEFAULT_VALVE_HZ
    if not 0.5 <= fv <= 1000:
        raise ExciteError(f"valve bandwidth {fv} Hz is outside 0.5..1000 Hz")
    lk = Linkage.from_params(c)
    g1 = lk.g1_at_zero_m_rad()
    ip = c["i_p_kgm2"]
    beta = c["theta5"] * ip                       # theta5 = beta_e / I_P
    ku = c["theta4"] / c["theta5"]                # theta4 / theta5 = k_u
    ct = c["theta6"] / c["theta5"]
    a1, a2, v1, v2, ps, pr = c["a1_m2"], c["a2_m2"], c["v01_m3"], c["v02_m3"], c["ps_pa"], c["pr_pa"]
    p1, p2 = _hold_pressures(a1, a2, ps, pr)
    # flow gains at the hold pressures, each chamber averaged over the two valve directions (eq. 8-9)
    kq1 = 0.5 * ku * (math.sqrt(max(ps - p1, 0.0)) + math.sqrt(max(p1 - pr, 0.0)))
    kq2 = 0.5 * ku * (math.sqrt(max(p2 - pr, 0.0)) + math.sqrt(max(ps - p2, 0.0)))
    kv = 0.5 * (kq1 / a1 + kq2 / a2) / g1        # joint rate per volt (rad/s/V)
    k_h = beta * (a1 * a1 / v1 + a2 * a2 / v2) * g1 * g1   # oil-column stiffness at the joint, N m/rad
    w_h = math.sqrt(k_h / ip)
    f_h = w_h / (2 * math.pi)
    bit = max(0.4 / f_h, 0.63 / fv, 0.02)
    bit = min(bit, 1.0)
    wc = min(HOLD_BANDWIDTH_RAD_S, 0.15 * w_h)
    kp = wc / kv
    # usable joint range: the stroke less STROKE_MARGIN at each end, in joint angle (eq. 1)
    smax, s0 = c["stroke_max_m"], c["stroke_at_l20_m"]
    z_lo = lk.zeta_rad(STROKE_MARGIN * smax)
    z_hi = lk.zeta_rad((1.0 - STROKE_MARGIN) * smax)
    usable = max(min(-z_lo, z_hi), 0.0) if z_lo < 0 < z_hi else 0.0
    if tip_height_m is not None and float(calib.get("half_span_m", 0.0)) > 0:
        # a long boom at a low boom line touches the ground long before the stroke ends (24 m boom 0.7 m up:
        # 1.7 deg): the tilt, hence the offsets plus the excursion, stays above tip_min_m + TIP_MARGIN_M
        room = float(tip_height_m) - float(calib.get("tip_min_m", 0.0)) - TIP_MARGIN_M
        usable = min(usable, 2.0 * math.asin(min(max(room, 0.0) / float(calib["half_span_m"]), 1.0)))
    if usable < 0.01 or s0 <= 0 or s0 >= smax:
        raise ExciteError(f"cannot size the plan: the usable joint range is {usable:.3f} rad (stroke_at_l20_m "
                          f"{s0} m of stroke_max_m {smax} m); hold the boom near mid-stroke")
    sig = _response_sigma(ip, c["theta1"], c["theta2"], g1, a1, a2, v1, v2, beta, ct, kq1, kq2, kp, fv, bit)
    limits = {
        "rate target": JOINT_RATE_TARGET_RAD_S / sig["zd"],
        "joint rate": 0.5 * rate_limit_rad_s / (Z99 * sig["zd"]),
        "excursion": 0.25 * usable / (Z99 * sig["z"]),
        "valve range": AMPLITUDE_MAX * c["u_max_v"],
    }
    binding = min(limits, key=limits.get)
    amp = max(limits[binding], 0.0)
    if amp < 0.02 * c["u_max_v"]:
        raise ExciteError(f"cannot size the plan: the {binding} allows only {amp:.3f} V of excitation")
    excursion = Z99 * sig["z"] * amp
    step = 0.5 * usable - excursion
    step = max(step, 0.0)
    steps = (0.0, step, -step, 0.0) if step > 0.005 else (0.0,)
    angle_limit = min(max(1.3 * step, step + 4.0 * sig["z"] * amp, 0.02), 0.2)
    u_limit = min(AMPLITUDE_MAX * c["u_max_v"], 24.0)
    plan = Plan(kind=kind, duration_s=duration_s, amplitude_v=round(amp, 3), u_limit_v=round(max(u_limit, amp), 3),
                kp_v_rad=round(kp, 2), bit_s=round(bit, 3), seed=seed, steps_rad=tuple(round(s, 4) for s in steps),
                angle_limit_rad=round(angle_limit, 4), rate_limit_rad_s=rate_limit_rad_s)
    return Design(plan, f_h, fv, kv, usable, (p1, p2), sig, limits, binding)


def _response_sigma(ip, th1, th2, g1, a1, a2, v1, v2, beta, ct, kq1, kq2, kp, fv, bit) -> dict[str, float]:
    """Standard deviations per volt of PRBS amplitude of zeta, zeta', P1, P2 (linearised model, closed hold
    loop, the valve a 2nd-order lag at fv with damping 0.7), from the PRBS spectrum 2 A^2 T sinc^2(f T)."""
    f = np.linspace(1e-3, min(5.0 / bit, 200.0), 4000)
    w = 2 * math.pi * f
    jw = 1j * w
    wv = 2 * math.pi * fv
    hv = wv * wv / (jw * jw + 1.4 * wv * jw + wv * wv)
    # unknowns zeta, p1, p2; the excitation e enters through the valve: s_u = hv (e - kp zeta)
    m = np.zeros((f.size, 3, 3), dtype=complex)
    b = np.zeros((f.size, 3), dtype=complex)
    m[:, 0, 0] = ip * (jw * jw + th2 * jw + th1)
    m[:, 0, 1] = -g1 * a1
    m[:, 0, 2] = g1 * a2
    m[:, 1, 0] = a1 * g1 * jw + kq1 * hv * kp
    m[:, 1, 1] = jw * v1 / beta + ct
    m[:, 1, 2] = -ct
    m[:, 2, 0] = -a2 * g1 * jw - kq2 * hv * kp
    m[:, 2, 1] = -ct
    m[:, 2, 2] = jw * v2 / beta + ct
    b[:, 1] = kq1 * hv
    b[:, 2] = -kq2 * hv
    x = np.linalg.solve(m, b[..., None])[..., 0]
    psd = 2.0 * bit * np.sinc(f * bit) ** 2          # one-sided, per V^2 of amplitude
    df = f[1] - f[0]

    def sd(h):
        return float(math.sqrt(np.sum(np.abs(h) ** 2 * psd) * df))
    return {"z": sd(x[:, 0]), "zd": sd(jw * x[:, 0]), "p1": sd(x[:, 1]), "p2": sd(x[:, 2])}
