"""One identification fit at fixed nuisances (``fit_once``): the x2 and x3 regressors of eq. 14 (see
``host_tools.bench.identify`` for the model), least squares with column scaling and the errors-in-variables
correction (``lstsq``), confidence intervals (effective sample size, delta method, ``profile_sigma``)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from firmware.linkage import Linkage
from host_tools import dsp

from .recording import CHANNELS, IdentificationError, NotExcitingError, Recording
from .spool import SpoolModel

SF_SLOPE = 900.0  # paper §4.2: Sf(v) = (2/pi) arctan(900 v)
Z95 = 1.959963984540054

GEOMETRY_KEYS = ("l_pq_m", "l_pr_m", "l20_m", "stroke_at_l20_m", "a1_m2", "a2_m2", "v01_m3", "v02_m3",
                 "ps_pa", "pr_pa", "u_max_v")
THETA_NAMES = ("theta1", "theta2", "theta3", "theta4", "theta5", "theta6")


# --------------------------------------------------------------------------------------------------
# kinematics (eq. 1-2, 5; corrected denominator 2 lPQ lPR)
# --------------------------------------------------------------------------------------------------
def geometry(params: Mapping[str, float]) -> dict[str, float]:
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
# results
# --------------------------------------------------------------------------------------------------
@dataclass
class Estimate:
    name: str
    value: float
    std: float
    unit: str = ""
    # what the std is made of (name -> std): "regression" (the fit's own, shrinks as 1/sqrt(run length)),
    # each profiled nuisance ("dead_volume_add_m3", "imu_delay_s", "coulomb_eps_rad_s") and
    # "coulomb_prefilter" (model structure); the verdict names the largest (host_tools.bench.ident.verdict)
    parts: dict[str, float] = field(default_factory=dict)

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
            if e.parts:
                d["std_parts"] = dict(e.parts)
            if truth is not None and name in truth:
                d["true"] = float(truth[name])
            params[name] = d
        return {"params": params, "source": self.source, "duration_s": self.duration_s, "fc_hz": self.fc_hz,
                "fit": {"x2": self.mech.summary(), "x3": self.hyd.summary()},
                "disturbance": self.disturbance, "nuisance": self.options}


# --------------------------------------------------------------------------------------------------
# the regression
# --------------------------------------------------------------------------------------------------
def lstsq(name: str, y: np.ndarray, cols: dict[str, np.ndarray], cond_max: float, fs_hz: float,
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
    # samples with a chamber within this fraction of Ps - Pr of the supply are not used either: there the
    # orifice's pressure drop vanishes and its flow leaves the turbulent sqrt law of eq. 8-9 (laminar
    # transition, overrunning); a 15 m set driven to 0.9 Ps put theta4 11 % high with a 3 % interval
    p_supply_margin: float = 0.05
    sf_slope: float = SF_SLOPE
    imu_delay_s: float | None = None        # None: chosen by profile least squares
    # correction to both chamber volumes (fittings, hoses) against the data sheet. None: profiled (the
    # chamber volumes vary over the hold staircase, so beta_e and V separate); a number: a measured value
    dead_volume_add_m3: float | None = None
    coulomb_eps_rad_s: float | None = None  # None: chosen by profile least squares; 0: arctan shape
    eiv: bool = True               # compensate the gyro noise carried by the pendulum regressors
    # pre-filter of the joint rate inside the Coulomb shape, as a multiple of fc (see fit_once); the
    # estimates' spread over COULOMB_PREFILTER_SPREAD is added to their intervals as model structure
    coulomb_prefilter_k: float = 10.0
    spool_model: bool = True       # fit a spool model when the spool reports are slower than 400 Hz
    progress: bool = False


def auto_fc(rec: Recording, fs: float) -> float:
    """Cut-off: 2.5x the frequency below which 99 % of the command's power lies, in [3, 15] Hz."""
    f, a = dsp.amplitude_spectrum(rec.u_v, fs)
    p = np.cumsum(a ** 2)
    if p[-1] <= 0:
        return 5.0
    f99 = float(f[min(np.searchsorted(p, 0.99 * p[-1]), f.size - 1)])
    return float(min(max(2.5 * f99, 3.0), 15.0, 0.4 * fs))


@dataclass
class Prepared:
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


def profile_sigma(lo: Regression, mid: Regression, hi: Regression, h: float, floor: float) -> float:
    """Std of a profiled nuisance from three fits h apart (parabola through their RSS)."""
    a, b, c = (r.residual_rms ** 2 * r.n for r in (lo, mid, hi))
    curv = (a - 2 * b + c) / h ** 2
    s2 = mid.residual_rms ** 2 * mid.n / max(mid.n_eff, 1.0)   # RSS per effective sample
    sigma = math.sqrt(2.0 * s2 / curv) if curv > 0 else 2.0 * h
    return max(sigma, floor)


def fit_once(rec: Recording, prep: Prepared, calib: Mapping[str, float], opts: Options,
                   hyd_only: bool = False):
    """One fit at fixed nuisances; ``hyd_only`` returns just the x3 Regression (the spool-model profile)."""
    g = geometry(calib)
    fs = 1.0 / rec.dt_s
    if rec.duration_s < 4 * opts.trim_s + 5.0:
        raise NotExcitingError(f"{rec.source}: recording is only {rec.duration_s:.1f} s long; need at least "
                               f"{4 * opts.trim_s + 5.0:.0f} s of excitation")
    fc = opts.fc_hz if opts.fc_hz is not None else auto_fc(rec, fs)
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
    p_hi = g["ps_pa"] - opts.p_supply_margin * (g["ps_pa"] - g["pr_pa"])
    bad = (prep.p_a_pa < opts.p_min_pa) | (prep.p_b_pa < opts.p_min_pa) | (prep.p_a_pa > p_hi) | (prep.p_b_pa > p_hi)
    if np.any(bad):
        w = int(round(fs / fc))
        bad = np.convolve(bad.astype(float), np.ones(2 * w + 1), mode="same") > 0
        idx = idx[~bad[idx]]
    if idx.size < 20 * len(CHANNELS):
        raise NotExcitingError(f"only {idx.size} usable samples after removing cavitation (pressure < "
                               f"{opts.p_min_pa / 1e6:.2f} MPa), near the supply (> {p_hi / 1e6:.2f} MPa) and the ends; reduce "
                               "the --amplitude")
    fs_reg = fs / step
    one = np.ones(idx.size)

    # --- x2 (boom row): same zero-phase filter on every term, derivatives, decimation --------------
    key = ("mech", fc, dly, eps, opts.sf_slope, opts.cond_max, bool(prep.gyro_noise_unit), opts.coulomb_prefilter_k)
    if key not in cache and not hyd_only:
        # the IMU channels and the noise covariance below depend on the delay, not on eps or the Coulomb
        # pre-filter: computed once per delay (the same calls on the same arrays, so the same bits)
        ikey = ("imu", fc, dly)
        if ikey not in cache:
            cache[ikey] = (lp(advance(rec.imu_roll_rad), fs, fpre, desmooth_s=per.get("imu_roll_rad", 0.0)),
                           lp(advance(rec.imu_rate_rad_s), fs, fpre, desmooth_s=t_gyro))
        th, thd = cache[ikey]
        beta = zeta + th
        thdd = d(thd, dt)
        coul = sf(zdw, opts.sf_slope) if not eps else zdw / (np.abs(zdw) + eps)
        cz, sz = np.cos(zeta), np.sin(zeta)
        # the cylinder's seal friction acts on x_L, so its torque scales with g1 (viscous: g1^2): theta2 and
        # theta3 are the values at g1(0); the deviation over the stroke is a nuisance column each
        g10 = float(stroke_to_joint(np.array([g["stroke_at_l20_m"]]), g)[1][0])
        rg = g1 / g10
        # the filter works row by row (the same bits stacked or alone), so the rows that do not depend on
        # eps or the Coulomb pre-filter are filtered once per delay (kept at the regression samples)
        skey = ("mech_rows", fc, dly)
        if skey not in cache:
            sig = lp(np.vstack([zeta, thd, g1 * force, np.sin(beta), zd, cz * thdd + sz * thd ** 2,
                                (rg * rg - 1.0) * zd]), fs, fc)
            cache[skey] = (*(x[idx] for x in sig[1:]), (d(d(sig[0], dt), dt) + d(sig[1], dt))[idx])
        (thd_f, g1f_f, sinb_f, zd_f, pend_f, sv_f, bdd) = cache[skey]
        sf_f, sc_f = lp(np.vstack([coul, (rg - 1.0) * coul]), fs, fc)
        mech_cols = {"inv_i_p": g1f_f, "theta1": -sinb_f, "theta2": -zd_f,
                     "c_aero_vartheta": -thd_f, "theta3": -sf_f[idx], "kappa": -pend_f, "d1_0": -one,
                     "seal_viscous_g1": -sv_f, "seal_coulomb_g1": -sc_f[idx]}
        noise = None
        nkey = ("eiv", fc, dly)
        if prep.gyro_noise_unit and prep.gyro_noise_std > 0 and nkey in cache:
            noise = cache[nkey]
        elif prep.gyro_noise_unit and prep.gyro_noise_std > 0:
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
            noise = cache[nkey] = (sxx * var, sxy * var)
        cache[key] = lstsq("x2 (boom/joint)", bdd, mech_cols, opts.cond_max, fs_reg, noise)
    mech = cache.get(key)

    # --- x3 (force): depends on the dead-volume correction only ----------------------------------
    # (so the delay and eps profiles at one dv share one fit; not kept for the spool profile's many inputs)
    # id() is safe as a key: the ("u", fc, id) entry above holds that array, so its id is not reused
    hkey = ("hyd", fc, dv, id(prep.u_eff_v), opts.cond_max)
    hyd = None if hyd_only else cache.get(hkey)
    if hyd is None:
        v1 = g["v01_m3"] + dv + g["a1_m2"] * xl
        v2 = g["v02_m3"] + dv - g["a2_m2"] * xl
        if np.any(v1 <= 0) or np.any(v2 <= 0):
            raise IdentificationError("chamber volume went non-positive: stroke_at_l20_m / v01_m3 / v02_m3 "
                                      "do not match the recorded stroke")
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
        # f32 and f33 do not depend on the valve signal: filtered once per dv (the spool profile's many
        # inputs share them; the filter works row by row, so the same bits)
        vkey = ("f32_f33", fc, dv)
        if vkey not in cache:
            cache[vkey] = tuple(x[idx] for x in lp(np.vstack([f32, f33]), fs, fc))
        f32_f, f33_f = cache[vkey]
        f31u_f, lap_f = lp(np.vstack([f31u, f31lap]), fs, fc)
        hyd_cols = {"beta_e_k_u": f31u_f[idx], "beta_e": -f32_f, "beta_e_c_t": -f33_f,
                    "beta_e_k_u_lap": lap_f[idx], "d2_0": -one}
        hyd = lstsq("x3 (hydraulic)", fdot[idx], hyd_cols, opts.cond_max, fs_reg)
        if not hyd_only:
            cache[hkey] = hyd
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
