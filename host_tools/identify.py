"""Least-squares identification of the eq. 14 parameters theta1..theta6 from recorded bench signals.

What is measured (the rig's sensors, as the HAL delivers them): cylinder stroke, both chamber pressures,
the IMU roll angle and rate of the pendulum (vartheta, vartheta_dot), the valve command u (V) and, where
the valve reports it, the spool position (-1..1). Geometry and hydraulic constants (linkage, areas, dead
volumes, Ps, Pr, u_max) come from the calibration (data sheet); they are not identified.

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
central-difference derivative), decimated, and the first/last ``trim_s`` discarded (filter ends).

Confidence intervals
--------------------
cov = s^2 (X^T X)^-1 * N / N_eff, s^2 = RSS/(N - p), N_eff from the residual autocorrelation (coloured
residuals carry fewer independent samples than N); 95 % = +- t * sqrt(diag), t = 1.96 (N_eff is large).
Derived parameters (theta4..6 = B * b) use the delta method with the two equations' estimates treated as
independent.

Refusal
-------
The data is refused (:class:`NotExcitingError`) if either regressor matrix, with its columns scaled to
unit RMS, has a condition number above ``cond_max`` (the message names the most collinear columns), or
if the joint rate or the valve command barely moved.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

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
    c0 = (g["l_pq_m"] ** 2 + g["l_pr_m"] ** 2 - g["l20_m"] ** 2) / (2 * g["l_pq_m"] * g["l_pr_m"])
    if not -1 < c0 < 1:
        raise IdentificationError(f"linkage l_pq_m/l_pr_m/l20_m is not a triangle (cos zeta0 = {c0:.4g})")
    g["zeta0_rad"] = math.acos(c0)
    return g


def stroke_to_joint(stroke_m: np.ndarray, g: Mapping[str, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(zeta_rad, g1_m_rad, x_l_m) from the cylinder stroke."""
    l2 = g["l20_m"] + (np.asarray(stroke_m, dtype=float) - g["stroke_at_l20_m"])
    c = (g["l_pq_m"] ** 2 + g["l_pr_m"] ** 2 - l2 ** 2) / (2 * g["l_pq_m"] * g["l_pr_m"])
    ang = np.arccos(np.clip(c, -1.0, 1.0))
    zeta = ang - g["zeta0_rad"]
    g1 = g["l_pq_m"] * g["l_pr_m"] * np.sin(ang) / l2
    return zeta, g1, l2 - g["l20_m"]


def sf(v: np.ndarray, slope: float = SF_SLOPE) -> np.ndarray:
    return (2.0 / math.pi) * np.arctan(slope * v)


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
    options: dict[str, float] = field(default_factory=dict)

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
def _lstsq(name: str, y: np.ndarray, cols: dict[str, np.ndarray], cond_max: float, fs_hz: float) -> Regression:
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
    beta_s, *_ = np.linalg.lstsq(Xs, y, rcond=None)
    coef = beta_s / scale
    res = y - X @ coef
    n, p = X.shape
    rss = float(res @ res)
    tss = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - rss / tss if tss > 0 else 0.0
    n_eff = dsp.effective_sample_size(res)
    s2 = rss / max(n - p, 1)
    xtx_inv = np.linalg.inv(Xs.T @ Xs) / np.outer(scale, scale)
    cov = s2 * xtx_inv * (n / max(n_eff, p + 1.0))
    f, a = dsp.amplitude_spectrum(res, fs_hz)
    peaks = []
    if a.size > 3:
        order = np.argsort(a[1:])[::-1][:5] + 1
        peaks = [(float(f[i]), float(a[i])) for i in sorted(order)]
    return Regression(name, names, coef, cov, r2, cond, n, n_eff, res, float(math.sqrt(rss / n)), fs_hz, peaks)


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
    # a known correction to both chamber volumes (fittings measured at the machine). Not profiled: the x3
    # residual is too flat in it (SIL: the minimum lands anywhere within +-3e-5 m^3, i.e. +-10 % on theta5)
    dead_volume_add_m3: float = 0.0
    coulomb_eps_rad_s: float | None = None  # None: chosen by profile least squares; 0: arctan shape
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


def identify(rec: Recording, calib: Mapping[str, float], opts: Options | None = None) -> Identification:
    """Identify theta1..theta6 (and I_P, the pendulum coupling and offsets) from one recording.

    Two nuisance quantities are chosen by profile least squares (smallest x2-equation residual): the IMU's
    latency against the CAN signals (0..10 ms every 1 ms, refined by +-0.5 ms; 5 ms in the SIL) and the
    width of the Coulomb friction shape v/(|v| + eps) (eps = 0 means the controller's arctan shape).
    """
    import dataclasses
    opts = opts or Options()
    quiet = dataclasses.replace(opts, progress=False)
    delays = IMU_DELAY_GRID_S if opts.imu_delay_s is None else (opts.imu_delay_s,)
    epss = COULOMB_EPS_GRID_RAD_S if opts.coulomb_eps_rad_s is None else (opts.coulomb_eps_rad_s,)
    best = None
    n_total = len(delays) + len(epss) + (len(IMU_DELAY_REFINE_S) if opts.imu_delay_s is None else 0)
    i = 0
    eps0 = epss[0] if len(epss) == 1 else 2e-3
    for dly in delays:
        i += 1
        _progress(opts, 0.9 * i / n_total, f"IMU delay {dly * 1e3:.0f} ms")
        r = _identify_once(rec, calib, dataclasses.replace(quiet, imu_delay_s=dly, coulomb_eps_rad_s=eps0))
        if best is None or r.mech.residual_rms < best.mech.residual_rms:
            best = r
    dly = best.options["imu_delay_s"]
    if opts.imu_delay_s is None:
        for off in IMU_DELAY_REFINE_S:
            if dly + off < 0:
                continue
            r = _identify_once(rec, calib, dataclasses.replace(quiet, imu_delay_s=dly + off, coulomb_eps_rad_s=eps0))
            if r.mech.residual_rms < best.mech.residual_rms:
                best = r
        dly = best.options["imu_delay_s"]
    for eps in epss:
        i += 1
        _progress(opts, 0.9 * i / n_total, f"friction eps {eps * 1e3:.1f} mrad/s")
        if eps == eps0:
            continue
        r = _identify_once(rec, calib, dataclasses.replace(quiet, imu_delay_s=dly, coulomb_eps_rad_s=eps))
        if r.mech.residual_rms < best.mech.residual_rms:
            best = r
    _progress(opts, 1.0, "done")
    return best


def _identify_once(rec: Recording, calib: Mapping[str, float], opts: Options) -> Identification:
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
    pass

    # --- stage 1: clean measured signals, derived joint and hydraulic quantities -------------------
    stroke = lp(rec.stroke_m, fs, fpre)
    pa = lp(rec.p_a_pa, fs, fpre)
    pb = lp(rec.p_b_pa, fs, fpre)
    th_raw, thd_raw = rec.imu_roll_rad, rec.imu_rate_rad_s
    if opts.imu_delay_s > 0:  # advance the IMU channels by their latency (fractional: linear interpolation)
        tt = rec.t_s + opts.imu_delay_s
        th_raw = np.interp(tt, rec.t_s, th_raw)
        thd_raw = np.interp(tt, rec.t_s, thd_raw)
    th = lp(th_raw, fs, fpre)
    thd = lp(thd_raw, fs, fpre)
    zeta, g1, xl = stroke_to_joint(stroke, g)
    zd = d(zeta, dt)
    beta = zeta + th
    bd = zd + thd
    thdd = d(thd, dt)
    force = g["a1_m2"] * pa - g["a2_m2"] * pb
    dv = opts.dead_volume_add_m3 or 0.0
    v1 = g["v01_m3"] + dv + g["a1_m2"] * xl
    v2 = g["v02_m3"] + dv - g["a2_m2"] * xl
    if np.any(v1 <= 0) or np.any(v2 <= 0):
        raise IdentificationError("chamber volume went non-positive: stroke_at_l20_m / v01_m3 / v02_m3 do not "
                                  "match the recorded stroke")
    if opts.use_spool and rec.spool is not None:
        u_eff = lp(rec.spool, fs, fpre) * g["u_max_v"]
    else:
        u_eff = lp(rec.u_v, fs, fpre)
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


    # excitation checks on the raw-ish signals (inside the trimmed window)
    sl = slice(int(opts.trim_s * fs), rec.t_s.size - int(opts.trim_s * fs))
    zrms = float(np.sqrt(np.mean((zd[sl] - zd[sl].mean()) ** 2)))
    urms = float(np.sqrt(np.mean((u_eff[sl] - u_eff[sl].mean()) ** 2)))
    if zrms < opts.min_zeta_rate_rms or urms < opts.min_u_rms_v:
        raise NotExcitingError(
            f"not exciting enough: joint rate RMS {zrms:.2e} rad/s (need >= {opts.min_zeta_rate_rms:.1e}) and "
            f"valve command RMS {urms:.3f} V (need >= {opts.min_u_rms_v}); run boom-bench excite with a larger "
            "--amplitude")

    # --- stage 2: same zero-phase filter on every equation term, derivatives, decimation ----------
    sig = np.vstack([zeta, th, thd, g1 * force, np.sin(beta), bd, zd, (sf(zd, opts.sf_slope) if not opts.coulomb_eps_rad_s else zd / (np.abs(zd) + opts.coulomb_eps_rad_s)),
                     np.cos(zeta) * thdd + np.sin(zeta) * thd ** 2, force, f31u, f32, f33, f31lap])
    sig = lp(sig, fs, fc)
    (zeta_f, _th_f, thd_f, g1f_f, sinb_f, bd_f, zd_f, sf_f, pend_f, force_f, f31u_f, f32_f, f33_f, lap_f) = sig
    bdd = d(d(zeta_f, dt), dt) + d(thd_f, dt)
    fdot = d(force_f, dt)
    step = max(1, int(round(fs / opts.fs_reg_hz)))
    idx = np.arange(sl.start, sl.stop, step)
    # drop samples near cavitation (the chamber equation does not hold at the pressure floor), widened by
    # the filter's impulse-response length
    bad = (rec.p_a_pa < opts.p_min_pa) | (rec.p_b_pa < opts.p_min_pa)
    if np.any(bad):
        w = int(round(fs / fc))
        bad = np.convolve(bad.astype(float), np.ones(2 * w + 1), mode="same") > 0
        idx = idx[~bad[idx]]
    if idx.size < 20 * len(CHANNELS):
        raise NotExcitingError(f"only {idx.size} usable samples after removing cavitation (pressure < "
                               f"{opts.p_min_pa / 1e6:.2f} MPa) and the ends; reduce the --amplitude")
    fs_reg = fs / step


    one = np.ones(idx.size)
    mech_cols = {"inv_i_p": g1f_f[idx], "theta1": -sinb_f[idx], "theta2": -zd_f[idx], "c_aero_vartheta": -(bd_f - zd_f)[idx],
                 "theta3": -sf_f[idx], "kappa": -pend_f[idx], "d1_0": -one}
    mech = _lstsq("x2 (boom/joint)", bdd[idx], mech_cols, opts.cond_max, fs_reg)
    hyd_cols = {"beta_e_k_u": f31u_f[idx], "beta_e": -f32_f[idx], "beta_e_c_t": -f33_f[idx],
                "beta_e_k_u_lap": lap_f[idx], "d2_0": -one}
    hyd = _lstsq("x3 (hydraulic)", fdot[idx], hyd_cols, opts.cond_max, fs_reg)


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
    return Identification(est, mech, hyd, fc, rec.duration_s, dist, rec.source,
                          {"imu_delay_s": opts.imu_delay_s, "coulomb_eps_rad_s": opts.coulomb_eps_rad_s})
