"""Profile least squares over the nuisances (``identify``): the IMU latency and the Coulomb width on the
x2 residual, the dead-volume correction and (a valve without spool feedback) the spool model on the x3
residual; what they leave uncertain is added to every interval."""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Mapping

import numpy as np

from host_tools.dsp import white_noise_std

from .fit import Identification, Options, Prepared, fit_once, profile_sigma
from .recording import IdentificationError, Recording
from .spool import SPOOL_PROFILE_EVALS, SpoolModel, fit_spool_model, lag2, minimise_lag2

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


# floors on the profiled nuisances' standard deviations (model structure the profile cannot see): the
# IMU's latency is a sample-timing quantity of a 5 ms stream (a quarter millisecond); the dead-volume
# profile moved by up to 2 % of the chamber volume in the SIL between noise-free and noisy, sampled runs
DEAD_VOLUME_STEP = 0.05
COULOMB_PREFILTER_SPREAD = (5.0, 20.0)
DEAD_VOLUME_FLOOR = 0.02
IMU_DELAY_FLOOR_S = 0.0


def _progress(opts: Options, frac: float, what: str) -> None:
    if not opts.progress:
        return
    n = 30
    k = int(round(frac * n))
    sys.stderr.write(f"\ridentify [{'#' * k}{'.' * (n - k)}] {frac * 100:5.1f}% {what:<28}")
    if frac >= 1:
        sys.stderr.write("\n")
    sys.stderr.flush()


def _prepare(rec: Recording, calib: Mapping[str, float], opts: Options) -> Prepared:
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
    prep = Prepared(rec.p_a_pa - oa, rec.p_b_pa - ob, np.asarray(u_eff, dtype=float), None, sigma,
                     unit if opts.eiv else [], (oa, ob))
    if u_model is not None:
        # the model is kept only if it explains the chamber dynamics better than the interpolated reports:
        # a spool faster than the reports' Nyquist rate (lab valve: 60 Hz against 50 Hz) is not identifiable
        # from them, and a wrong spool phase costs more than the interpolation does (1 ms is 10 % on theta4)
        probe = dataclasses.replace(opts, imu_delay_s=0.0, coulomb_eps_rad_s=2e-3, dead_volume_add_m3=0.0,
                                    eiv=False, progress=False)
        with_model = dataclasses.replace(prep, u_eff_v=u_model, spool=spool, gyro_noise_unit=[], cache={})
        try:
            r_int = fit_once(rec, dataclasses.replace(prep, gyro_noise_unit=[], cache={}), calib, probe)
            r_mod = fit_once(rec, with_model, calib, probe)
        except IdentificationError:
            return prep
        spool.rms_x3_ratio = r_mod.hyd.residual_rms / r_int.hyd.residual_rms
        if r_mod.hyd.residual_rms < r_int.hyd.residual_rms:
            prep = dataclasses.replace(prep, u_eff_v=u_model, spool=spool, cache={})
        prep.spool_fit = spool
    elif opts.spool_model and (rec.spool is None or not opts.use_spool):
        prep = _profile_spool_model(rec, prep, calib, opts, u_max)
    return prep


def _profile_spool_model(rec: Recording, prep: Prepared, calib: Mapping[str, float], opts: Options,
                         u_max: float) -> Prepared:
    """A valve without spool feedback: the flow follows the spool, not the command (the field valve lags by
    13 ms), and treating them as one put theta4 77 % low. So the spool model is profiled on the x3
    residual itself (grid, then Nelder-Mead: ``minimise_lag2``), and kept if it beats the bare command."""
    probe = dataclasses.replace(opts, imu_delay_s=0.0, coulomb_eps_rad_s=2e-3, dead_volume_add_m3=0.0,
                                eiv=False, progress=False)
    u_frac = rec.u_v / u_max
    spec = np.fft.rfft(u_frac - u_frac[0], 2 * u_frac.size)
    base = dataclasses.replace(prep, gyro_noise_unit=[], cache={})

    def cost(w: float, z: float, tau: float) -> float:
        u = lag2(u_frac, rec.dt_s, w, z, tau, spec) * u_max
        try:
            return float(fit_once(rec, dataclasses.replace(base, u_eff_v=u), calib, probe, hyd_only=True)
                         .residual_rms)
        except IdentificationError:
            return math.inf
    try:
        bare = float(fit_once(rec, base, calib, probe, hyd_only=True).residual_rms)
    except IdentificationError:
        return prep
    w, z, tau, c = minimise_lag2(cost, (0.6, 0.9), (0.0, 2e-3), SPOOL_PROFILE_EVALS)
    model = SpoolModel(w / (2 * math.pi), z, tau, math.nan, 0, c / bare)
    out = dataclasses.replace(prep, spool_fit=model, cache={})
    if c < bare:
        out = dataclasses.replace(out, u_eff_v=lag2(u_frac, rec.dt_s, w, z, tau, spec) * u_max, spool=model)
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
        return fit_once(rec, prep, calib, dataclasses.replace(quiet, imu_delay_s=dly, coulomb_eps_rad_s=eps,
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
        spreads["imu_delay_s"] = (profile_sigma(lo.mech, best.mech, hi.mech, h, IMU_DELAY_FLOOR_S), lo, hi, h)
    if opts.coulomb_eps_rad_s is None and eps > 0:
        he = 0.25 * eps
        lo, hi = once(dly, eps - he, dv), once(dly, eps + he, dv)
        spreads["coulomb_eps_rad_s"] = (profile_sigma(lo.mech, best.mech, hi.mech, he, 0.0), lo, hi, he)
    if dv_fixed is None:
        hv = DEAD_VOLUME_STEP * min(float(calib["v01_m3"]), float(calib["v02_m3"]))
        spreads["dead_volume_add_m3"] = (sigma_dv, once(dly, eps, dv - hv), once(dly, eps, dv + hv), hv)
    # model structure: the Coulomb regressor needs the joint rate's fast edges (wide pre-filter) but then
    # carries its noise (which attenuates theta3); no bandwidth is right for both, so the estimates' spread
    # over a factor 2 either side is part of their uncertainty (sigma = half the range)
    alt = [fit_once(rec, prep, calib, dataclasses.replace(quiet, imu_delay_s=dly, coulomb_eps_rad_s=eps,
                                                                dead_volume_add_m3=dv, coulomb_prefilter_k=k))
           for k in COULOMB_PREFILTER_SPREAD]
    for e in best.estimates.values():
        parts = {"regression": e.std}
        for key, (sigma, lo, hi, hh) in spreads.items():
            slope = (hi.estimates[e.name].value - lo.estimates[e.name].value) / (2 * hh)
            parts[key] = abs(slope * sigma)
        vals = [e.value] + [a.estimates[e.name].value for a in alt]
        parts["coulomb_prefilter"] = 0.5 * (max(vals) - min(vals))
        e.parts = parts
        e.std = math.sqrt(sum(v * v for v in parts.values()))
    best.options["dead_volume_note"] = dv_note
    edges = {}
    if opts.imu_delay_s is None and (dly <= IMU_DELAY_GRID_S[0] or dly >= IMU_DELAY_GRID_S[-1]):
        edges["imu_delay_s"] = (f"IMU delay {dly * 1e3:.1f} ms is on the edge of its grid "
                                f"({IMU_DELAY_GRID_S[0] * 1e3:.0f}..{IMU_DELAY_GRID_S[-1] * 1e3:.0f} ms)")
    if opts.coulomb_eps_rad_s is None and eps >= COULOMB_EPS_GRID_RAD_S[-1]:
        edges["coulomb_eps_rad_s"] = (f"friction eps {eps * 1e3:.1f} mrad/s is on the upper edge of its grid "
                                      "(the friction is smoother than the model allows)")
    if dv_note != "profiled" and dv_note != "given":
        edges["dead_volume_add_m3"] = ("dead-volume profile: " + dv_note)
    best.options["grid_edges"] = edges
    if profile:
        best.options["dead_volume_profile"] = profile
    best.options["nuisance_std"] = {k: v[0] for k, v in spreads.items()}
    _progress(opts, 1.0, "done")
    return best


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
        return dv, profile_sigma(lo.hyd, mid.hyd, hi.hyd, h, floor), "profiled"
    return 0.0, 0.5 * (grid[-1] - grid[0]), "minimum on the edge of the grid: data-sheet volume kept"
