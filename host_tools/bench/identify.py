"""Least-squares identification of the eq. 14 parameters theta1..theta6 from recorded bench signals.

What is measured (the rig's sensors, as the HAL delivers them): cylinder stroke, both chamber pressures,
the IMU roll angle and rate of the pendulum (vartheta, vartheta_dot), the valve command u (V) and, where
the valve reports it, the spool position (-1..1). Geometry and hydraulic constants (linkage, areas, Ps,
Pr, u_max) come from the calibration (data sheet) and are not identified; the pressure-transducer offsets
come from the calibration too (``boom-bench zero --pump-off`` measures them: at 0.2 MPa they were 2 % on
theta4 through sqrt(Ps - P)). The chamber dead volume *is* identified (below): fittings and hoses are
rarely in the data sheet.

How the 1-DOF theta map onto the 2-DOF plant (pendulum vartheta about O, boom beta about P)
------------------------------------------------------------------------------------------
The boom row of the 2-DOF Lagrange equations, with the platform held still (bench identification), is

    I_P beta'' + M d l1 (cos zeta vartheta'' + sin zeta vartheta'^2) + M g d sin beta
        + C_a beta' + (C_P + c_v g1^2) zeta' + (T_P + g1 F_c) Sf(zeta') = g1 (A1 P1 - A2 P2)

with I_P = I1 + M d^2. Dividing by I_P gives eq. 14's x2 line with x3 = (A1 P1 - A2 P2)/I_P and

    theta1 = M g d / I_P                 (gravity stiffness on beta; K_O of the pendulum mount acts on
                                          vartheta, not on beta, so it is *not* in theta1)
    theta2 = (C_a + C_P + c_v g1(0)^2) / I_P   (all viscous damping, lumped on the joint rate)
    theta3 = (T_P + g1(0) F_c) / I_P     (Coulomb torque at the joint)
    kappa  = M d l1 / I_P                (pendulum coupling: the 2-DOF term that eq. 14 calls d1)

theta1..theta3 are therefore *effective* 1-DOF values, exactly the ones ``nominal_calibration`` computes
from a physical set. The regression is written on the joint: the damping and friction regressors use the
measured joint rate zeta' (from the stroke), which is what the cylinder, joint and seals see; the
pendulum coupling is a separate measured regressor (vartheta'' from the differentiated gyro), so it is
not aliased into theta1..3; a constant term absorbs pressure-sensor offsets. The acceleration beta'' =
zeta'' + vartheta'' is the left-hand side and g1 (A1 P1 - A2 P2) a regressor with coefficient 1/I_P, so
I_P is identified too (x3 needs it, and theta4..6 are per I_P).

The x3 line is written in force units: F = A1 P1 - A2 P2,

    F' = (beta_e k_u) f31 u - beta_e f32 - (beta_e C_t) f33 - c0,
    f31 = A1/V1 R1 + A2/V2 R2,  f32 = (A1^2/V1 + A2^2/V2) g1 zeta'  (the "f32 fix": zeta', not beta'),
    f33 = (A1/V1 + A2/V2) P_L,  V1 = V01 + A1 x_L,  V2 = V02 - A2 x_L,

and theta4 = beta_e k_u / I_P, theta5 = beta_e / I_P, theta6 = beta_e C_t / I_P follow with the identified
1/I_P (the delta method gives their intervals). theta4 and theta5 are the hydraulic parameters; they are
physical in both the 1-DOF and the 2-DOF plant. When the valve reports its spool position, u in f31 is
spool * u_max (the flow follows the spool, not the command; the field valve lags by about 13 ms).

Filtering and differentiation
-----------------------------
All raw signals are put on one uniform grid, pre-smoothed with a zero-phase low-pass at 2.5 fc (to make
the nonlinear regressors from clean rates), the equation terms are then filtered with the *same*
zero-phase Butterworth at fc (exactness: an LTI filter commutes with constant parameters and with the
central-difference derivative), decimated, and the first/last ``trim_s`` discarded (filter ends). Three
things keep the channels consistent with each other, because the field boom's pendulum coupling moves by
10-15 % on a 0.2 % gain or 0.5 ms timing error between them:

* channels sampled slower than the grid and linearly interpolated onto it (``Recording.interp_period_s``:
  IMU 5 ms, CAN sensors 2 ms) have that interpolation's sinc^2 undone in the pre-filter;
* the valve's 100 Hz spool reports are replaced by a fitted spool model (:class:`SpoolModel`, 2nd order
  plus dead time, run on the 1 kHz command) when that lowers the x3 residual; a valve that reports no
  spool gets the same model profiled on the x3 residual itself (Nelder-Mead; SIL field valve: 12.0 Hz,
  damping 0.80 found, theta4 within 0.2 %, where the bare command put it 77 % low);
* the Coulomb shape is evaluated on a joint rate pre-filtered at 10 fc (its sharp reversals otherwise leak
  into the pendulum coupling).

Nuisances chosen by profile least squares: the IMU latency (x2 residual), the Coulomb smoothing width
(x2) and the dead-volume correction dv added to both chamber volumes (x3; the hold staircase moves the
piston, so V changes by +-15 % while beta_e does not). The gyro noise is compensated in the x2 fit
(bias-compensated least squares, its covariance from noise realisations run through the same chain):
beta'' and the kappa regressor carry the same gyro noise with opposite signs.

Confidence intervals
--------------------
cov = s^2 (X^T X)^-1 * N / N_eff, s^2 = RSS/(N - p), N_eff from the residual autocorrelation (coloured
residuals carry fewer independent samples than N); 95 % = +- 1.96 sqrt(diag). Derived parameters
(theta4..6 = B * b) use the delta method with the two equations' estimates treated as independent. Then
the model structure: each profiled nuisance's sigma (from its profile's curvature; the dead volume with a
floor of 2 % of the chamber volume, which the SIL showed between noise-free and noisy runs) times each
estimate's slope against it, and half the estimates' spread over Coulomb pre-filters of 5 and 20 fc, are
added in quadrature. In the SIL (tests/test_identify_sil.py, lab and field, seeds 1-3) every 95 %
interval then contains its true value; the lab's theta2, theta3 and kappa intervals are wide (+-50..150 %)
because the stiff lab mount barely lets the pendulum move on a still platform: they are honest, not tight.

Refusal
-------
The data is refused (:class:`NotExcitingError`) if either regressor matrix, with its columns scaled to
unit RMS, has a condition number above ``cond_max`` (the message names the most collinear columns), or
if the joint rate or the valve command barely moved.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from firmware.linkage import Linkage
from host_tools import dsp

SF_SLOPE = 900.0  # paper §4.2: Sf(v) = (2/pi) arctan(900 v)
Z95 = 1.959963984540054

GEOMETRY_KEYS = ("l_pq_m", "l_pr_m", "l20_m", "stroke_at_l20_m", "a1_m2", "a2_m2", "v01_m3", "v02_m3",
                 "ps_pa", "pr_pa", "u_max_v")
THETA_NAMES = ("theta1", "theta2", "theta3", "theta4", "theta5", "theta6")


class IdentificationError(ValueError):
    """The recording or the options are invalid; the message names the problem."""


class NotExcitingError(IdentificationError):
    """The recording does not excite the model enough to identify it."""


# --------------------------------------------------------------------------------------------------
# recordings
# --------------------------------------------------------------------------------------------------
CHANNELS = ("stroke_m", "p_a_pa", "p_b_pa", "imu_roll_rad", "imu_rate_rad_s", "u_v")


@dataclass
class Recording:
    """Measured signals on one uniform time grid (SI units). ``spool`` is optional (-1..1)."""

    t_s: np.ndarray
    stroke_m: np.ndarray
    p_a_pa: np.ndarray
    p_b_pa: np.ndarray
    imu_roll_rad: np.ndarray
    imu_rate_rad_s: np.ndarray
    u_v: np.ndarray
    spool: np.ndarray | None = None
    source: str = "<memory>"
    # the raw samples behind the slow channels, (times s, values), when the recording interpolated them:
    # the valve's spool report (100 Hz on the bus: too coarse for the oil-column band, so a spool model is
    # fitted to it) and the gyro (its noise level and shape set the errors-in-variables correction)
    spool_samples: tuple[np.ndarray, np.ndarray] | None = None
    imu_rate_samples: tuple[np.ndarray, np.ndarray] | None = None
    # channel name -> period (s) of the raw samples that were linearly interpolated onto the grid (the
    # identification undoes that interpolation's triangle filter; see dsp.zero_phase_lowpass)
    interp_period_s: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.t_s = np.asarray(self.t_s, dtype=float)
        where = f"{self.source}: "
        if self.t_s.ndim != 1 or self.t_s.size < 100:
            raise IdentificationError(f"{where}need a 1-D time base of at least 100 samples, got {self.t_s.shape}")
        names = list(CHANNELS) + (["spool"] if self.spool is not None else [])
        for name in names:
            v = np.asarray(getattr(self, name), dtype=float)
            if v.shape != self.t_s.shape:
                raise IdentificationError(f"{where}channel {name} has {v.size} samples, the time base {self.t_s.size}")
            bad = int(np.count_nonzero(~np.isfinite(v)))
            if bad:
                raise IdentificationError(f"{where}channel {name} has {bad} non-finite sample(s)")
            setattr(self, name, v)
        for name, per in self.interp_period_s.items():
            if name not in names or not (0 <= per <= 0.1):
                raise IdentificationError(f"{where}interp_period_s[{name!r}] = {per}: not a channel, or not a period "
                                          "in [0, 0.1] s")
        for name in ("spool_samples", "imu_rate_samples"):
            smp = getattr(self, name)
            if smp is None:
                continue
            ts, vs = (np.asarray(x, dtype=float) for x in smp)
            if ts.ndim != 1 or ts.shape != vs.shape or ts.size < 10:
                raise IdentificationError(f"{where}{name} needs two 1-D arrays of equal length >= 10, got "
                                          f"{ts.shape} and {vs.shape}")
            if not (np.all(np.isfinite(ts)) and np.all(np.isfinite(vs))) or np.any(np.diff(ts) <= 0):
                raise IdentificationError(f"{where}{name}: non-finite values or times not strictly increasing")
            setattr(self, name, (ts, vs))
        dt = np.diff(self.t_s)
        if np.any(dt <= 0):
            raise IdentificationError(f"{where}time base is not strictly increasing (first at sample "
                                      f"{int(np.argmax(dt <= 0))})")
        if np.max(np.abs(dt - dt.mean())) > 1e-3 * dt.mean() + 1e-9:
            raise IdentificationError(f"{where}time base is not uniform (dt {dt.min():.6g} .. {dt.max():.6g} s); "
                                      "resample first (host_tools.dsp.resample_uniform)")

    @property
    def dt_s(self) -> float:
        return float((self.t_s[-1] - self.t_s[0]) / (self.t_s.size - 1))

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0])


# --------------------------------------------------------------------------------------------------
# kinematics (eq. 1-2, 5; corrected denominator 2 lPQ lPR)
# --------------------------------------------------------------------------------------------------
def _geometry(params: Mapping[str, float]) -> dict[str, float]:
    missing = [k for k in GEOMETRY_KEYS if k not in params]
    if missing:
        raise IdentificationError(f"calibration lacks {', '.join(missing)} (needed for the regressors)")
    g = {k: float(params[k]) for k in GEOMETRY_KEYS}
    c0 = Linkage.from_params(g).cos_zeta0
    if not -1 < c0 < 1:
        raise IdentificationError(f"linkage l_pq_m/l_pr_m/l20_m is not a triangle (cos zeta0 = {c0:.4g})")
    return g


def stroke_to_joint(stroke_m: np.ndarray, g: Mapping[str, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(zeta_rad, g1_m_rad, x_l_m) from the cylinder stroke (firmware.linkage, vectorised)."""
    lk = Linkage.from_params(g)
    l2 = lk.l2_m(np.asarray(stroke_m, dtype=float))
    ang = np.arccos(np.clip(lk.cos_angle(l2), -1.0, 1.0))
    zeta = ang - lk.zeta0_rad
    g1 = lk.g1_m_rad(np.sin(ang), l2)
    return zeta, g1, l2 - lk.l20_m


def sf(v: np.ndarray, slope: float = SF_SLOPE) -> np.ndarray:
    return (2.0 / math.pi) * np.arctan(slope * v)


# --------------------------------------------------------------------------------------------------
# the valve's spool and the gyro's noise, from their raw samples
# --------------------------------------------------------------------------------------------------
@dataclass
class SpoolModel:
    """Spool position against command: a 2nd-order lag with a dead time, fitted to the valve's reports.

    spool(t) = H(s) u(t - delay) / u_max,  H = w^2 / (s^2 + 2 damping w s + w^2),  w = 2 pi freq_hz.
    Why: the valve reports its spool at 100 Hz; linear interpolation of those reports smears the flow in
    the oil-column band (field valve: the x3 residual doubles and the dead volume becomes unidentifiable).
    The model, run on the 1 kHz command, restores that band. ``rms`` is the fit error at the reports.
    """

    freq_hz: float
    damping: float
    delay_s: float
    rms: float
    n: int
    rms_x3_ratio: float = math.nan   # x3 residual with the model / with the interpolated reports

    def response(self, u_frac: np.ndarray, dt_s: float) -> np.ndarray:
        return _lag2(np.asarray(u_frac, dtype=float), dt_s, 2 * math.pi * self.freq_hz, self.damping, self.delay_s)

    def to_json(self) -> dict:
        return {"freq_hz": self.freq_hz, "damping": self.damping, "delay_ms": self.delay_s * 1e3,
                "fit_rms": self.rms, "reports": self.n, "x3_residual_ratio": self.rms_x3_ratio}


def _lag2(u: np.ndarray, dt_s: float, w: float, z: float, tau: float, spec: np.ndarray | None = None) -> np.ndarray:
    """Causal 2nd-order lag with a (fractional) dead time, in the frequency domain (zero-padded: linear)."""
    n = u.size
    m = 2 * n
    f = np.fft.rfftfreq(m, dt_s)
    jw = 2j * math.pi * f
    h = w * w / (jw * jw + 2 * z * w * jw + w * w) * np.exp(-jw * tau)
    u0 = u[0]
    if spec is None:
        spec = np.fft.rfft(u - u0, m)
    return np.fft.irfft(spec * h, m)[:n] + u0


SPOOL_FREQ_GRID_HZ = (3.0, 5.0, 8.0, 12.0, 20.0, 35.0, 60.0, 100.0)
SPOOL_DAMPING_GRID = (0.5, 0.75, 1.0)
SPOOL_DELAY_GRID_S = (0.0, 1e-3, 2e-3, 4e-3)
SPOOL_FIT_EVALS = 80        # Nelder-Mead evaluations against the spool reports
SPOOL_PROFILE_EVALS = 120   # Nelder-Mead evaluations of the x3 residual (no spool feedback)


def fit_spool_model(t_s: np.ndarray, u_frac: np.ndarray, samples: tuple[np.ndarray, np.ndarray]) -> SpoolModel:
    """Least-squares fit of :class:`SpoolModel` to the spool reports (``_minimise_lag2``)."""
    ts, vs = samples
    inside = (ts >= t_s[0]) & (ts <= t_s[-1])
    ts, vs = ts[inside], vs[inside]
    if ts.size < 50:
        raise NotExcitingError(f"only {ts.size} spool reports inside the recording; cannot fit the spool model")
    dt = float((t_s[-1] - t_s[0]) / (t_s.size - 1))
    spec = np.fft.rfft(u_frac - u_frac[0], 2 * u_frac.size)

    def cost(w: float, z: float, tau: float) -> float:
        y = _lag2(u_frac, dt, w, z, tau, spec)
        e = np.interp(ts, t_s, y) - vs
        return float(np.mean(e * e))

    w, z, tau, c = _minimise_lag2(cost, SPOOL_DAMPING_GRID, SPOOL_DELAY_GRID_S, SPOOL_FIT_EVALS)
    return SpoolModel(w / (2 * math.pi), z, tau, math.sqrt(c), int(ts.size))


def _minimise_lag2(cost, dampings, delays, evals: int) -> tuple[float, float, float, float]:
    """(w rad/s, damping, delay s, cost) of the best 2nd-order lag: a grid (SPOOL_FREQ_GRID_HZ x dampings x
    delays), then Nelder-Mead in (ln freq, damping, delay ms). Coordinate descent stalled in the narrow
    delay valley (1 ms is 10 % on theta4), where the simplex does not."""
    c0, w0, z0, t0 = min((cost(2 * math.pi * f, z, tau), 2 * math.pi * f, z, tau) for f in SPOOL_FREQ_GRID_HZ
                         for z in dampings for tau in delays)

    def cost_p(p: np.ndarray) -> float:
        if not (0.05 <= p[1] <= 3.0 and 0.0 <= p[2] <= 20.0):
            return math.inf
        return cost(2 * math.pi * math.exp(p[0]), float(p[1]), float(p[2]) * 1e-3)
    p, c = _nelder_mead(cost_p, np.array([math.log(w0 / (2 * math.pi)), z0, t0 * 1e3]), np.array([0.3, 0.15, 1.0]),
                        evals)
    if not c < c0:
        return w0, z0, t0, c0
    return 2 * math.pi * math.exp(p[0]), float(p[1]), float(p[2]) * 1e-3, c


def _nelder_mead(f, x0: np.ndarray, step: np.ndarray, max_evals: int) -> tuple[np.ndarray, float]:
    """Minimise f from x0 (standard Nelder-Mead: reflect 1, expand 2, contract 0.5, shrink 0.5)."""
    pts = [x0.astype(float)] + [x0 + np.eye(x0.size)[i] * step[i] for i in range(x0.size)]
    vals = [f(p) for p in pts]
    n = len(vals)
    while n < max_evals:
        order = np.argsort(vals)
        pts = [pts[i] for i in order]
        vals = [vals[i] for i in order]
        centre = np.mean(pts[:-1], axis=0)
        xr = centre + (centre - pts[-1])
        fr = f(xr)
        n += 1
        if fr < vals[0]:
            xe = centre + 2.0 * (centre - pts[-1])
            fe = f(xe)
            n += 1
            pts[-1], vals[-1] = (xe, fe) if fe < fr else (xr, fr)
        elif fr < vals[-2]:
            pts[-1], vals[-1] = xr, fr
        else:
            xc = centre + 0.5 * (pts[-1] - centre)
            fc = f(xc)
            n += 1
            if fc < vals[-1]:
                pts[-1], vals[-1] = xc, fc
            else:
                pts = [pts[0]] + [pts[0] + 0.5 * (p - pts[0]) for p in pts[1:]]
                vals = [vals[0]] + [f(p) for p in pts[1:]]
                n += len(pts) - 1
    i = int(np.argmin(vals))
    return pts[i], float(vals[i])


def white_noise_std(values: np.ndarray) -> float:
    """Std of the white noise on a smooth signal, from its fifth differences (var = 252 sigma^2; robust:
    MAD). The fifth difference suppresses a 5 Hz pendulum motion sampled at 200 Hz by 1e-4; the third
    left enough of the field boom's motion in to read the gyro noise 30 % high."""
    d5 = np.diff(np.asarray(values, dtype=float), 5)
    if d5.size < 10:
        return 0.0
    mad = float(np.median(np.abs(d5 - np.median(d5))))
    return 1.4826 * mad / math.sqrt(252.0)


# --------------------------------------------------------------------------------------------------
# results
# --------------------------------------------------------------------------------------------------
@dataclass
class Estimate:
    name: str
    value: float
    std: float
    unit: str = ""

    @property
    def ci95(self) -> tuple[float, float]:
        return (self.value - Z95 * self.std, self.value + Z95 * self.std)


@dataclass
class Regression:
    name: str
    columns: tuple[str, ...]
    coef: np.ndarray
    cov: np.ndarray
    r2: float
    cond: float
    n: int
    n_eff: float
    residual: np.ndarray
    residual_rms: float
    fs_hz: float
    spectrum_peaks_hz: list[tuple[float, float]] = field(default_factory=list)
    y: np.ndarray | None = None   # the left-hand side at the regression samples (fitted = y - residual)

    def summary(self) -> dict:
        return {"columns": list(self.columns), "coef": [float(c) for c in self.coef],
                "std": [float(math.sqrt(max(self.cov[i, i], 0.0))) for i in range(len(self.columns))],
                "r2": self.r2, "cond": self.cond, "n": self.n, "n_eff": self.n_eff,
                "residual_rms": self.residual_rms,
                "residual_spectrum_peaks": [{"freq_hz": f, "amplitude": a} for f, a in self.spectrum_peaks_hz]}


@dataclass
class Identification:
    estimates: dict[str, Estimate]
    mech: Regression
    hyd: Regression
    fc_hz: float
    duration_s: float
    disturbance: dict[str, float]
    source: str
    options: dict = field(default_factory=dict)

    def theta(self) -> dict[str, float]:
        return {k: self.estimates[k].value for k in THETA_NAMES}

    def to_json(self, truth: Mapping[str, float] | None = None) -> dict:
        params = {}
        for name, e in self.estimates.items():
            d: dict = {"value": e.value, "ci95": list(e.ci95), "std": e.std, "unit": e.unit}
            if truth is not None and name in truth:
                d["true"] = float(truth[name])
            params[name] = d
        return {"params": params, "source": self.source, "duration_s": self.duration_s, "fc_hz": self.fc_hz,
                "fit": {"x2": self.mech.summary(), "x3": self.hyd.summary()},
                "disturbance": self.disturbance, "nuisance": self.options}


# --------------------------------------------------------------------------------------------------
# the regression
# --------------------------------------------------------------------------------------------------
def _lstsq(name: str, y: np.ndarray, cols: dict[str, np.ndarray], cond_max: float, fs_hz: float,
           noise: tuple[np.ndarray, np.ndarray] | None = None) -> Regression:
    """Least squares with column scaling; ``noise = (Sxx, Sxy)`` (columns in ``cols`` order) compensates
    the bias from noise that the regressors (and y) carry: coef = (X'X - Sxx)^-1 (X'y - Sxy)
    (bias-compensated least squares, the errors-in-variables correction for a known noise covariance)."""
    names = tuple(cols)
    X = np.column_stack([cols[k] for k in names])
    scale = np.sqrt(np.mean(X * X, axis=0))
    if np.any(scale <= 0):
        dead = [names[i] for i in np.flatnonzero(scale <= 0)]
        raise NotExcitingError(f"{name} equation: regressor(s) {', '.join(dead)} are identically zero")
    Xs = X / scale
    _, s, vt = np.linalg.svd(Xs, full_matrices=False)
    cond = float(s[0] / s[-1]) if s[-1] > 0 else math.inf
    if not cond <= cond_max:
        v = np.abs(vt[-1])
        worst = [names[i] for i in np.argsort(v)[::-1][:3] if v[i] > 0.2]
        raise NotExcitingError(
            f"not exciting enough: the {name} equation's regressors are nearly collinear (condition number "
            f"{cond:.3g} > limit {cond_max:.3g}; weakest direction mixes {', '.join(worst)}). Excite with a "
            "larger amplitude and a wider band (boom-bench excite --amplitude / --kind prbs)")
    xtx = Xs.T @ Xs
    xty = Xs.T @ y
    if noise is not None:
        sxx, sxy = noise
        xtx = xtx - sxx / np.outer(scale, scale)
        xty = xty - sxy / scale
    beta_s = np.linalg.solve(xtx, xty)
    coef = beta_s / scale
    res = y - X @ coef
    n, p = X.shape
    rss = float(res @ res)
    tss = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - rss / tss if tss > 0 else 0.0
    n_eff = dsp.effective_sample_size(res)
    s2 = rss / max(n - p, 1)
    xtx_inv = np.linalg.inv(xtx) / np.outer(scale, scale)
    cov = s2 * xtx_inv * (n / max(n_eff, p + 1.0))
    f, a = dsp.amplitude_spectrum(res, fs_hz)
    peaks = []
    if a.size > 3:
        order = np.argsort(a[1:])[::-1][:5] + 1
        peaks = [(float(f[i]), float(a[i])) for i in sorted(order)]
    return Regression(name, names, coef, cov, r2, cond, n, n_eff, res, float(math.sqrt(rss / n)), fs_hz, peaks, y)


@dataclass
class Options:
    fc_hz: float | None = None     # equation filter cut-off; default from the excitation band
    fs_reg_hz: float = 100.0       # regression sample rate after decimation
    trim_s: float = 1.5            # discarded at both ends (filter edge effects, start-up)
    cond_max: float = 200.0        # refusal threshold on the column-scaled condition number
    min_zeta_rate_rms: float = 2e-3  # rad/s: below this the joint barely moved
    min_u_rms_v: float = 0.05      # V
    use_spool: bool = True
    p_min_pa: float = 0.3e6        # samples with a chamber below this (cavitation) are not used
    sf_slope: float = SF_SLOPE
    imu_delay_s: float | None = None        # None: chosen by profile least squares
    # correction to both chamber volumes (fittings, hoses) against the data sheet. None: profiled (the
    # chamber volumes vary over the hold staircase, so beta_e and V separate); a number: a measured value
    dead_volume_add_m3: float | None = None
    coulomb_eps_rad_s: float | None = None  # None: chosen by profile least squares; 0: arctan shape
    eiv: bool = True               # compensate the gyro noise carried by the pendulum regressors
    # pre-filter of the joint rate inside the Coulomb shape, as a multiple of fc (see _identify_once); the
    # estimates' spread over COULOMB_PREFILTER_SPREAD is added to their intervals as model structure
    coulomb_prefilter_k: float = 10.0
    spool_model: bool = True       # fit a spool model when the spool reports are slower than 400 Hz
    progress: bool = False


def _progress(opts: Options, frac: float, what: str) -> None:
    if not opts.progress:
        return
    n = 30
    k = int(round(frac * n))
    sys.stderr.write(f"\ridentify [{'#' * k}{'.' * (n - k)}] {frac * 100:5.1f}% {what:<28}")
    if frac >= 1:
        sys.stderr.write("\n")
    sys.stderr.flush()


def _auto_fc(rec: Recording, fs: float) -> float:
    """Cut-off: 2.5x the frequency below which 99 % of the command's power lies, in [3, 15] Hz."""
    f, a = dsp.amplitude_spectrum(rec.u_v, fs)
    p = np.cumsum(a ** 2)
    if p[-1] <= 0:
        return 5.0
    f99 = float(f[min(np.searchsorted(p, 0.99 * p[-1]), f.size - 1)])
    return float(min(max(2.5 * f99, 3.0), 15.0, 0.4 * fs))


# IMU latency against the CAN channels: sensor latency plus the phase of its 200 Hz hold against the
# emulator's/driver's send schedule (5 ms in the lockstep SIL: 2 ms latency + the 5 ms hold's phase). The
# field boom's x2 equation is very sensitive to it (1 ms off moved I_P, hence theta4/5, by 15 %), so the
# grid is every 1 ms to 10 ms, then refined by half a millisecond either side (fractional shift).
IMU_DELAY_GRID_S = tuple(i * 1e-3 for i in range(11))
IMU_DELAY_REFINE_S = (-0.5e-3, 0.5e-3)
COULOMB_EPS_GRID_RAD_S = (0.0, 0.5e-3, 1e-3, 2e-3, 4e-3, 8e-3)
# dead-volume profile: fractions of the smaller chamber volume at x_L = 0
DEAD_VOLUME_GRID = tuple(round(-0.3 + 0.05 * i, 3) for i in range(19))   # -30 % .. +60 %, DEAD_VOLUME_STEP
EIV_REALISATIONS = 2


@dataclass
class _Prepared:
    """What does not change across the profiled nuisance values."""

    p_a_pa: np.ndarray
    p_b_pa: np.ndarray
    u_eff_v: np.ndarray
    spool: SpoolModel | None
    gyro_noise_std: float
    gyro_noise_unit: list[np.ndarray]   # unit-variance noise realisations, shaped like the recorded gyro
    offsets_pa: tuple[float, float]
    cache: dict = field(default_factory=dict)   # filtered signals and fits shared across the profiles
    spool_fit: SpoolModel | None = None         # fitted whether or not it is used (valve dynamics report)


def _prepare(rec: Recording, calib: Mapping[str, float], opts: Options) -> _Prepared:
    oa = float(calib.get("p_a_offset_pa", 0.0))
    ob = float(calib.get("p_b_offset_pa", 0.0))
    u_max = float(calib["u_max_v"]) if "u_max_v" in calib else 10.0
    spool = None
    u_model = None
    if opts.use_spool and rec.spool is not None:
        u_eff = rec.spool * u_max
        smp = rec.spool_samples
        if opts.spool_model and smp is not None and np.median(np.diff(smp[0])) > 2.5e-3:
            spool = fit_spool_model(rec.t_s, rec.u_v / u_max, smp)
            u_model = spool.response(rec.u_v / u_max, rec.dt_s) * u_max
    else:
        u_eff = rec.u_v
    rng = np.random.default_rng(20231)
    if rec.imu_rate_samples is not None:
        ts, vs = rec.imu_rate_samples
        sigma = white_noise_std(vs)
        unit = [np.interp(rec.t_s, ts, rng.standard_normal(ts.size)) for _ in range(EIV_REALISATIONS)]
    else:
        sigma = white_noise_std(rec.imu_rate_rad_s)
        unit = [rng.standard_normal(rec.t_s.size) for _ in range(EIV_REALISATIONS)]
    prep = _Prepared(rec.p_a_pa - oa, rec.p_b_pa - ob, np.asarray(u_eff, dtype=float), None, sigma,
                     unit if opts.eiv else [], (oa, ob))
    if u_model is not None:
        # the model is kept only if it explains the chamber dynamics better than the interpolated reports:
        # a spool faster than the reports' Nyquist rate (lab valve: 60 Hz against 50 Hz) is not identifiable
        # from them, and a wrong spool phase costs more than the interpolation does (1 ms is 10 % on theta4)
        probe = dataclasses.replace(opts, imu_delay_s=0.0, coulomb_eps_rad_s=2e-3, dead_volume_add_m3=0.0,
                                    eiv=False, progress=False)
        with_model = dataclasses.replace(prep, u_eff_v=u_model, spool=spool, gyro_noise_unit=[], cache={})
        try:
            r_int = _identify_once(rec, dataclasses.replace(prep, gyro_noise_unit=[], cache={}), calib, probe)
            r_mod = _identify_once(rec, with_model, calib, probe)
        except IdentificationError:
            return prep
        spool.rms_x3_ratio = r_mod.hyd.residual_rms / r_int.hyd.residual_rms
        if r_mod.hyd.residual_rms < r_int.hyd.residual_rms:
            prep = dataclasses.replace(prep, u_eff_v=u_model, spool=spool, cache={})
        prep.spool_fit = spool
    elif opts.spool_model and (rec.spool is None or not opts.use_spool):
        prep = _profile_spool_model(rec, prep, calib, opts, u_max)
    return prep


def _profile_spool_model(rec: Recording, prep: _Prepared, calib: Mapping[str, float], opts: Options,
                         u_max: float) -> _Prepared:
    """A valve without spool feedback: the flow follows the spool, not the command (the field valve lags by
    13 ms), and treating them as one put theta4 77 % low. So the spool model is profiled on the x3
    residual itself (grid, then coordinate descent), and kept if it beats the bare command."""
    probe = dataclasses.replace(opts, imu_delay_s=0.0, coulomb_eps_rad_s=2e-3, dead_volume_add_m3=0.0,
                                eiv=False, progress=False)
    u_frac = rec.u_v / u_max
    spec = np.fft.rfft(u_frac - u_frac[0], 2 * u_frac.size)
    base = dataclasses.replace(prep, gyro_noise_unit=[], cache={})

    def cost(w: float, z: float, tau: float) -> float:
        u = _lag2(u_frac, rec.dt_s, w, z, tau, spec) * u_max
        try:
            return float(_identify_once(rec, dataclasses.replace(base, u_eff_v=u), calib, probe, hyd_only=True)
                         .residual_rms)
        except IdentificationError:
            return math.inf
    try:
        bare = float(_identify_once(rec, base, calib, probe, hyd_only=True).residual_rms)
    except IdentificationError:
        return prep
    w, z, tau, c = _minimise_lag2(cost, (0.6, 0.9), (0.0, 2e-3), SPOOL_PROFILE_EVALS)
    model = SpoolModel(w / (2 * math.pi), z, tau, math.nan, 0, c / bare)
    out = dataclasses.replace(prep, spool_fit=model, cache={})
    if c < bare:
        out = dataclasses.replace(out, u_eff_v=_lag2(u_frac, rec.dt_s, w, z, tau, spec) * u_max, spool=model)
    return out


def identify(rec: Recording, calib: Mapping[str, float], opts: Options | None = None) -> Identification:
    """Identify theta1..theta6 (and I_P, the pendulum coupling and offsets) from one recording.

    Three nuisance quantities are chosen by profile least squares: the IMU's latency against the CAN
    signals (0..10 ms every 1 ms, refined by +-0.5 ms; 5 ms in the SIL) and the width of the Coulomb
    friction shape v/(|v| + eps) (eps = 0 means the controller's arctan shape), both on the x2 residual;
    and the dead-volume correction on the x3 residual (:func:`_dead_volume_profile`).
    """
    opts = opts or Options()
    quiet = dataclasses.replace(opts, progress=False)
    _progress(opts, 0.0, "spool model, noise")
    prep = _prepare(rec, calib, opts)
    delays = IMU_DELAY_GRID_S if opts.imu_delay_s is None else (opts.imu_delay_s,)
    epss = COULOMB_EPS_GRID_RAD_S if opts.coulomb_eps_rad_s is None else (opts.coulomb_eps_rad_s,)
    dv_fixed = opts.dead_volume_add_m3
    best = None
    n_total = len(delays) + len(epss) + (len(IMU_DELAY_REFINE_S) if opts.imu_delay_s is None else 0) \
        + (len(DEAD_VOLUME_GRID) if dv_fixed is None else 0)
    i = 0
    eps0 = epss[0] if len(epss) == 1 else 2e-3
    dv0 = dv_fixed or 0.0

    def once(dly: float, eps: float, dv: float) -> Identification:
        return _identify_once(rec, prep, calib, dataclasses.replace(quiet, imu_delay_s=dly, coulomb_eps_rad_s=eps,
                                                                   dead_volume_add_m3=dv))
    for dly in delays:
        i += 1
        _progress(opts, 0.9 * i / n_total, f"IMU delay {dly * 1e3:.0f} ms")
        r = once(dly, eps0, dv0)
        if best is None or r.mech.residual_rms < best.mech.residual_rms:
            best = r
    assert best is not None
    dly = best.options["imu_delay_s"]
    if opts.imu_delay_s is None:
        for off in IMU_DELAY_REFINE_S:
            if dly + off < 0:
                continue
            r = once(dly + off, eps0, dv0)
            if r.mech.residual_rms < best.mech.residual_rms:
                best = r
        dly = best.options["imu_delay_s"]
    for eps in epss:
        i += 1
        _progress(opts, 0.9 * i / n_total, f"friction eps {eps * 1e3:.1f} mrad/s")
        if eps == eps0:
            continue
        r = once(dly, eps, dv0)
        if r.mech.residual_rms < best.mech.residual_rms:
            best = r
    eps = best.options["coulomb_eps_rad_s"]
    dv, sigma_dv, dv_note = dv0, 0.0, "given"
    profile: dict = {}
    if dv_fixed is None:
        dv, sigma_dv, dv_note = _dead_volume_profile(calib, lambda v: once(dly, eps, v), opts, i, n_total, profile)
    best = once(dly, eps, dv)
    # what the profiled nuisances leave uncertain goes into every interval: sigma of the nuisance from the
    # curvature of its profile (delta chi^2 = 1 at the residual's effective sample size), times the slope
    # of each estimate against it, added in quadrature
    spreads = {}
    h = 0.5e-3
    if opts.imu_delay_s is None and dly >= h:
        lo, hi = once(dly - h, eps, dv), once(dly + h, eps, dv)
        spreads["imu_delay_s"] = (_profile_sigma(lo.mech, best.mech, hi.mech, h, IMU_DELAY_FLOOR_S), lo, hi, h)
    if opts.coulomb_eps_rad_s is None and eps > 0:
        he = 0.25 * eps
        lo, hi = once(dly, eps - he, dv), once(dly, eps + he, dv)
        spreads["coulomb_eps_rad_s"] = (_profile_sigma(lo.mech, best.mech, hi.mech, he, 0.0), lo, hi, he)
    if dv_fixed is None:
        hv = DEAD_VOLUME_STEP * min(float(calib["v01_m3"]), float(calib["v02_m3"]))
        spreads["dead_volume_add_m3"] = (sigma_dv, once(dly, eps, dv - hv), once(dly, eps, dv + hv), hv)
    # model structure: the Coulomb regressor needs the joint rate's fast edges (wide pre-filter) but then
    # carries its noise (which attenuates theta3); no bandwidth is right for both, so the estimates' spread
    # over a factor 2 either side is part of their uncertainty (sigma = half the range)
    alt = [_identify_once(rec, prep, calib, dataclasses.replace(quiet, imu_delay_s=dly, coulomb_eps_rad_s=eps,
                                                                dead_volume_add_m3=dv, coulomb_prefilter_k=k))
           for k in COULOMB_PREFILTER_SPREAD]
    for e in best.estimates.values():
        extra = 0.0
        for sigma, lo, hi, hh in spreads.values():
            slope = (hi.estimates[e.name].value - lo.estimates[e.name].value) / (2 * hh)
            extra += (slope * sigma) ** 2
        vals = [e.value] + [a.estimates[e.name].value for a in alt]
        extra += (0.5 * (max(vals) - min(vals))) ** 2
        e.std = math.sqrt(e.std ** 2 + extra)
    best.options["dead_volume_note"] = dv_note
    if profile:
        best.options["dead_volume_profile"] = profile
    best.options["nuisance_std"] = {k: v[0] for k, v in spreads.items()}
    _progress(opts, 1.0, "done")
    return best


# floors on the profiled nuisances' standard deviations (model structure the profile cannot see): the
# IMU's latency is a sample-timing quantity of a 5 ms stream (a quarter millisecond); the dead-volume
# profile moved by up to 2 % of the chamber volume in the SIL between noise-free and noisy, sampled runs
DEAD_VOLUME_STEP = 0.05
COULOMB_PREFILTER_SPREAD = (5.0, 20.0)
DEAD_VOLUME_FLOOR = 0.02
IMU_DELAY_FLOOR_S = 0.0


def _profile_sigma(lo: Regression, mid: Regression, hi: Regression, h: float, floor: float) -> float:
    """Std of a profiled nuisance from three fits h apart (parabola through their RSS)."""
    a, b, c = (r.residual_rms ** 2 * r.n for r in (lo, mid, hi))
    curv = (a - 2 * b + c) / h ** 2
    s2 = mid.residual_rms ** 2 * mid.n / max(mid.n_eff, 1.0)   # RSS per effective sample
    sigma = math.sqrt(2.0 * s2 / curv) if curv > 0 else 2.0 * h
    return max(sigma, floor)


def _dead_volume_profile(calib, fit, opts, i0, n_total, profile: dict) -> tuple[float, float, str]:
    """The dead-volume correction dv (m^3), its std and a note, from the profile of the x3 residual.

    Why it is identifiable: the hold staircase moves the piston, so V1 = V01 + dv + A1 x_L and V2 change by
    +-15 % while beta_e does not; a wrong dv leaves a residual that grows with |x_L|. sigma_dv comes from
    the curvature of the profile, with a floor of DEAD_VOLUME_FLOOR of the chamber volume. A minimum on
    the edge of the grid is reported as such and the data-sheet volume (dv = 0) is kept, with half the
    grid as its uncertainty.
    """
    vmin = min(float(calib["v01_m3"]), float(calib["v02_m3"]))
    grid = [f * vmin for f in DEAD_VOLUME_GRID]
    runs: list[Identification | None] = []
    for k, dv in enumerate(grid):
        _progress(opts, 0.9 * (i0 + k + 1) / n_total, f"dead volume {dv * 1e6:+.1f} cm^3")
        try:
            runs.append(fit(dv))
        except IdentificationError:
            runs.append(None)
    rss = np.array([np.inf if r is None else r.hyd.residual_rms ** 2 for r in runs])
    profile.update(dv_m3=list(grid), rss=[float(x) if np.isfinite(x) else None for x in rss])
    j = int(np.argmin(rss))
    h = grid[1] - grid[0]
    floor = DEAD_VOLUME_FLOOR * vmin
    if 0 < j < len(grid) - 1 and np.all(np.isfinite(rss[j - 1:j + 2])):
        a, b, c = rss[j - 1], rss[j], rss[j + 1]
        shift = 0.5 * h * (a - c) / (a - 2 * b + c) if a - 2 * b + c > 0 else 0.0
        dv = grid[j] + shift
        lo, mid, hi = runs[j - 1], runs[j], runs[j + 1]
        assert lo is not None and mid is not None and hi is not None
        return dv, _profile_sigma(lo.hyd, mid.hyd, hi.hyd, h, floor), "profiled"
    return 0.0, 0.5 * (grid[-1] - grid[0]), "minimum on the edge of the grid: data-sheet volume kept"


def _identify_once(rec: Recording, prep: _Prepared, calib: Mapping[str, float], opts: Options,
                   hyd_only: bool = False):
    """One fit at fixed nuisances; ``hyd_only`` returns just the x3 Regression (the spool-model profile)."""
    g = _geometry(calib)
    fs = 1.0 / rec.dt_s
    if rec.duration_s < 4 * opts.trim_s + 5.0:
        raise NotExcitingError(f"{rec.source}: recording is only {rec.duration_s:.1f} s long; need at least "
                               f"{4 * opts.trim_s + 5.0:.0f} s of excitation")
    fc = opts.fc_hz if opts.fc_hz is not None else _auto_fc(rec, fs)
    if not 0 < fc < 0.4 * fs:
        raise IdentificationError(f"filter cut-off {fc} Hz must be in (0, {0.4 * fs:.0f}) Hz at {fs:.0f} Hz sampling")
    fpre = min(2.5 * fc, 0.45 * fs)
    dt = rec.dt_s
    lp = dsp.zero_phase_lowpass
    d = dsp.derivative
    dly = float(opts.imu_delay_s or 0.0)
    eps = opts.coulomb_eps_rad_s
    dv = opts.dead_volume_add_m3 or 0.0
    per = rec.interp_period_s
    cache = prep.cache
    t_gyro = per.get("imu_rate_rad_s", 0.0)

    def advance(x: np.ndarray) -> np.ndarray:  # the IMU channels by their latency (fractional: linear)
        return np.interp(rec.t_s + dly, rec.t_s, x) if dly > 0 else x

    # --- stage 1: clean measured signals, derived joint and hydraulic quantities -------------------
    key = ("can", fc, opts.coulomb_prefilter_k)
    if key not in cache:
        stroke = lp(rec.stroke_m, fs, fpre, desmooth_s=per.get("stroke_m", 0.0))
        pa = lp(prep.p_a_pa, fs, fpre, desmooth_s=per.get("p_a_pa", 0.0))
        pb = lp(prep.p_b_pa, fs, fpre, desmooth_s=per.get("p_b_pa", 0.0))
        zeta, g1, xl = stroke_to_joint(stroke, g)
        zd = d(zeta, dt)
        # the Coulomb shape is a sharp nonlinearity: evaluated on the joint rate behind the 2.5 fc pre-filter
        # it misses the jerks at each reversal, and the pendulum's reaction (vartheta'') absorbs the
        # difference (field: kappa -13 %). So its input gets a wider pre-filter (10 fc); the eps profile
        # absorbs the noise that lets in.
        fwide = min(opts.coulomb_prefilter_k * fc, 0.45 * fs)
        zdw = d(stroke_to_joint(lp(rec.stroke_m, fs, fwide, desmooth_s=per.get("stroke_m", 0.0)), g)[0], dt)
        cache[key] = (pa, pb, zeta, g1, xl, zd, zdw)
    pa, pb, zeta, g1, xl, zd, zdw = cache[key]
    key = ("u", fc, id(prep.u_eff_v))
    if key not in cache:
        sm = prep.spool is not None or rec.spool is None or not opts.use_spool
        cache[key] = (prep.u_eff_v, lp(prep.u_eff_v, fs, fpre, desmooth_s=0.0 if sm else per.get("spool", 0.0)))
    u_eff = cache[key][1]
    force = g["a1_m2"] * pa - g["a2_m2"] * pb

    # excitation checks on the raw-ish signals (inside the trimmed window)
    sl = slice(int(opts.trim_s * fs), rec.t_s.size - int(opts.trim_s * fs))
    zrms = float(np.sqrt(np.mean((zd[sl] - zd[sl].mean()) ** 2)))
    urms = float(np.sqrt(np.mean((u_eff[sl] - u_eff[sl].mean()) ** 2)))
    if zrms < opts.min_zeta_rate_rms or urms < opts.min_u_rms_v:
        raise NotExcitingError(
            f"not exciting enough: joint rate RMS {zrms:.2e} rad/s (need >= {opts.min_zeta_rate_rms:.1e}) and "
            f"valve command RMS {urms:.3f} V (need >= {opts.min_u_rms_v}); run boom-bench excite with a larger "
            "--amplitude")
    step = max(1, int(round(fs / opts.fs_reg_hz)))
    idx = np.arange(sl.start, sl.stop, step)
    # drop samples near cavitation (the chamber equation does not hold at the pressure floor), widened by
    # the filter's impulse-response length
    bad = (prep.p_a_pa < opts.p_min_pa) | (prep.p_b_pa < opts.p_min_pa)
    if np.any(bad):
        w = int(round(fs / fc))
        bad = np.convolve(bad.astype(float), np.ones(2 * w + 1), mode="same") > 0
        idx = idx[~bad[idx]]
    if idx.size < 20 * len(CHANNELS):
        raise NotExcitingError(f"only {idx.size} usable samples after removing cavitation (pressure < "
                               f"{opts.p_min_pa / 1e6:.2f} MPa) and the ends; reduce the --amplitude")
    fs_reg = fs / step
    one = np.ones(idx.size)

    # --- x2 (boom row): same zero-phase filter on every term, derivatives, decimation --------------
    key = ("mech", fc, dly, eps, opts.sf_slope, opts.cond_max, bool(prep.gyro_noise_unit), opts.coulomb_prefilter_k)
    if key not in cache and not hyd_only:
        th = lp(advance(rec.imu_roll_rad), fs, fpre, desmooth_s=per.get("imu_roll_rad", 0.0))
        thd = lp(advance(rec.imu_rate_rad_s), fs, fpre, desmooth_s=t_gyro)
        beta = zeta + th
        thdd = d(thd, dt)
        coul = sf(zdw, opts.sf_slope) if not eps else zdw / (np.abs(zdw) + eps)
        cz, sz = np.cos(zeta), np.sin(zeta)
        # the cylinder's seal friction acts on x_L, so its torque scales with g1 (viscous: g1^2): theta2 and
        # theta3 are the values at g1(0); the deviation over the stroke is a nuisance column each
        g10 = float(stroke_to_joint(np.array([g["stroke_at_l20_m"]]), g)[1][0])
        rg = g1 / g10
        sig = lp(np.vstack([zeta, thd, g1 * force, np.sin(beta), zd, coul, cz * thdd + sz * thd ** 2,
                            (rg * rg - 1.0) * zd, (rg - 1.0) * coul]), fs, fc)
        (zeta_f, thd_f, g1f_f, sinb_f, zd_f, sf_f, pend_f, sv_f, sc_f) = sig
        bdd = d(d(zeta_f, dt), dt) + d(thd_f, dt)
        mech_cols = {"inv_i_p": g1f_f[idx], "theta1": -sinb_f[idx], "theta2": -zd_f[idx],
                     "c_aero_vartheta": -thd_f[idx], "theta3": -sf_f[idx], "kappa": -pend_f[idx], "d1_0": -one,
                     "seal_viscous_g1": -sv_f[idx], "seal_coulomb_g1": -sc_f[idx]}
        noise = None
        if prep.gyro_noise_unit and prep.gyro_noise_std > 0:
            # errors in variables: the gyro noise is in y (beta'' = zeta'' + vartheta'') and, with the
            # opposite sign, in the kappa and aero regressors, which biases kappa by about -(noise/signal
            # power) of vartheta'' (lab: kappa -4x). Its covariance comes from unit-noise realisations run
            # through the very same chain (delay, pre-filter, derivative, equation filter, decimation).
            names = tuple(mech_cols)
            ka, kk = names.index("c_aero_vartheta"), names.index("kappa")
            sxx = np.zeros((len(names), len(names)))
            sxy = np.zeros(len(names))
            for n_unit in prep.gyro_noise_unit:
                tn = lp(advance(n_unit), fs, fpre, desmooth_s=t_gyro)
                nn = lp(np.vstack([tn, cz * d(tn, dt) + 2.0 * sz * thd * tn]), fs, fc)
                xn = np.zeros((idx.size, len(names)))
                xn[:, ka] = -nn[0][idx]
                xn[:, kk] = -nn[1][idx]
                yn = d(nn[0], dt)[idx]
                sxx += xn.T @ xn
                sxy += xn.T @ yn
            var = prep.gyro_noise_std ** 2 / len(prep.gyro_noise_unit)
            noise = (sxx * var, sxy * var)
        cache[key] = _lstsq("x2 (boom/joint)", bdd[idx], mech_cols, opts.cond_max, fs_reg, noise)
    mech = cache.get(key)

    # --- x3 (force): depends on the dead-volume correction only ----------------------------------
    v1 = g["v01_m3"] + dv + g["a1_m2"] * xl
    v2 = g["v02_m3"] + dv - g["a2_m2"] * xl
    if np.any(v1 <= 0) or np.any(v2 <= 0):
        raise IdentificationError("chamber volume went non-positive: stroke_at_l20_m / v01_m3 / v02_m3 do not "
                                  "match the recorded stroke")
    up = u_eff >= 0
    ps, pr = g["ps_pa"], g["pr_pa"]

    def ssqrt(x):  # signed root: the orifice flow reverses when a chamber exceeds Ps (overrunning load)
        return np.sign(x) * np.sqrt(np.abs(x))
    r1 = np.where(up, ssqrt(ps - pa), ssqrt(pa - pr))
    r2 = np.where(up, ssqrt(pb - pr), ssqrt(ps - pb))
    a1v1, a2v2 = g["a1_m2"] / v1, g["a2_m2"] / v2
    f31r = a1v1 * r1 + a2v2 * r2
    f31u = f31r * u_eff
    f31lap = f31r * np.sign(u_eff) * g["u_max_v"]   # valve lap/null-leak term (opening offset per land)
    f32 = (g["a1_m2"] * a1v1 + g["a2_m2"] * a2v2) * g1 * zd
    f33 = (a1v1 + a2v2) * (pa - pb)
    key = ("fdot", fc)
    if key not in cache:
        cache[key] = d(lp(force, fs, fc), dt)
    fdot = cache[key]
    f31u_f, f32_f, f33_f, lap_f = lp(np.vstack([f31u, f32, f33, f31lap]), fs, fc)
    hyd_cols = {"beta_e_k_u": f31u_f[idx], "beta_e": -f32_f[idx], "beta_e_c_t": -f33_f[idx],
                "beta_e_k_u_lap": lap_f[idx], "d2_0": -one}
    hyd = _lstsq("x3 (hydraulic)", fdot[idx], hyd_cols, opts.cond_max, fs_reg)
    if hyd_only:
        return hyd

    mi = {k: i for i, k in enumerate(mech.columns)}
    hi = {k: i for i, k in enumerate(hyd.columns)}
    b = mech.coef[mi["inv_i_p"]]
    vb = mech.cov[mi["inv_i_p"], mi["inv_i_p"]]
    if b <= 0:
        raise NotExcitingError(f"identified 1/I_P = {b:.3g} is not positive: the cylinder force does not explain "
                               "the boom acceleration (sign convention or sensors wrong, or no excitation)")
    est: dict[str, Estimate] = {}

    def mech_est(name, cols, unit):
        w = np.zeros(len(mech.columns))
        for c in cols:
            w[mi[c]] = 1.0
        est[name] = Estimate(name, float(w @ mech.coef), float(math.sqrt(max(w @ mech.cov @ w, 0.0))), unit)

    mech_est("theta1", ["theta1"], "1/s^2")
    # C_a beta' + C_z zeta' = (C_a + C_z) zeta' + C_a vartheta': the zeta' coefficient is the lumped theta2;
    # the aero part seen through vartheta' is a separate regressor so the pendulum's motion is not aliased
    mech_est("theta2", ["theta2"], "1/s")
    mech_est("theta3", ["theta3"], "1/s^2")
    mech_est("kappa", ["kappa"], "1")
    for th_name, col, unit in (("theta4", "beta_e_k_u", "m^3/(s V sqrt(Pa)) Pa/(kg m^2)"),
                               ("theta5", "beta_e", "Pa/(kg m^2)"), ("theta6", "beta_e_c_t", "m^3/(s Pa) Pa/(kg m^2)")):
        bj = hyd.coef[hi[col]]
        vj = hyd.cov[hi[col], hi[col]]
        val = bj * b
        est[th_name] = Estimate(th_name, float(val), float(math.sqrt(b * b * vj + bj * bj * vb)), unit)
    i_p = 1.0 / b
    est["i_p_kgm2"] = Estimate("i_p_kgm2", float(i_p), float(math.sqrt(vb) / b ** 2), "kg m^2")
    est = {k: est[k] for k in (*THETA_NAMES, "i_p_kgm2", "kappa")}

    # disturbance bounds from the residuals (Levant: L1 >= |D1''|, L2 >= |D2'| with D2 in x3 units)
    # The residuals are mostly sensor noise above the boom-roll band; differentiating them raw bounds the
    # noise, not the disturbance (lab: L1 = 400 instead of about 0.5, and the observer then amplifies the
    # noise, Me x3). So: low-pass to the band the observer is meant to track (D1: roll modes, below 2 Hz;
    # D2: below 10 Hz, the oil column) before differentiating, and take the 99.5th percentile, not the max.
    d1 = mech.residual
    d2 = hyd.residual * b
    d1f = dsp.zero_phase_lowpass(d1, fs_reg, min(2.0, 0.2 * fs_reg))
    d2f = dsp.zero_phase_lowpass(d2, fs_reg, min(10.0, 0.2 * fs_reg))
    dd1 = dsp.derivative(dsp.derivative(d1f, 1 / fs_reg), 1 / fs_reg)
    dd2 = dsp.derivative(d2f, 1 / fs_reg)
    k = max(1, int(0.5 * fs_reg))

    def p995(x: np.ndarray) -> float:
        return float(np.percentile(np.abs(x[k:-k]), 99.5))
    dist = {"d1_max_rad_s2": p995(d1), "d1_ddot_max_rad_s4": p995(dd1),
            "d2_max_per_m_s3": p995(d2), "d2_dot_max_per_m_s4": p995(dd2)}
    nuis: dict = {"imu_delay_s": opts.imu_delay_s, "coulomb_eps_rad_s": opts.coulomb_eps_rad_s,
                  "dead_volume_add_m3": dv, "gyro_noise_std_rad_s": prep.gyro_noise_std,
                  "pressure_offsets_pa": list(prep.offsets_pa)}
    if prep.spool_fit is not None:
        nuis["spool_model"] = {**prep.spool_fit.to_json(), "used": prep.spool is not None}
    return Identification(est, mech, hyd, fc, rec.duration_s, dist, rec.source, nuis)
