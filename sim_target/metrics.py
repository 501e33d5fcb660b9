"""Tracking-error indices: the paper's Me, mu, sigma (after Yao et al.), RMS and share-within-band.

Definitions (``e`` is the signed error sample sequence inside the window, N samples, uniformly sampled;
the indices are sample statistics, so a non-uniform time base weights every sample equally):

- ``Me``    = max_k |e_k|                                 maximum absolute error
- ``mu``    = (1/N) sum_k |e_k|                           mean of the absolute error
- ``sigma`` = sqrt((1/N) sum_k (|e_k| - mu)^2)            standard deviation of the absolute error
                                                           (population form, 1/N, as in Yao et al.)
- ``rms``   = sqrt((1/N) sum_k e_k^2)                     root mean square of the signed error
                                                           (note rms^2 = mu^2 + sigma^2)
- ``share_within(e, band)`` = (1/N) #{k : |e_k| <= band}  fraction (0..1) of samples inside +-band;
  ``f10`` and ``f25`` are this fraction for band = 0.10 m and 0.25 m of tip-height error (the field's
  "share of samples within 10 cm / 25 cm of target").

- ``saturation_indices(u, u_max)``: ``sat_pct`` (share of samples with |u| >= 0.999 u_max), the number of
  saturation episodes longer than 50 ms, the command's dominant frequency and its share of variance above
  2 Hz, the rate of rail-to-rail swings (``rail_cycle_hz``), and ``limit_cycle``: the valve saturated
  (>= 1 % of the time) while the command's dominant oscillation is above 2 Hz, or most of its variance is,
  or it swings from rail to rail at 1 Hz or more (a bang-bang cycle, not tracking a slow disturbance).

Units are whatever the error is in (rad for roll, m for tip height); convert to degrees only for display
(:func:`to_deg`). A window ``(t_start_s, t_end_s)`` selects samples with t_start <= t <= t_end (either end
may be None for open). Non-finite samples are an error by default (``nan="raise"``); ``nan="omit"`` drops
them (a sensor dropout in a measured log) and the count of dropped samples is reported.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

F10_BAND_M = 0.10
F25_BAND_M = 0.25

__all__ = [
    "F10_BAND_M",
    "F25_BAND_M",
    "ErrorIndices",
    "MetricsError",
    "error_indices",
    "rms",
    "share_within",
    "tip_height_metrics",
    "roll_metrics_deg",
    "saturation_indices",
    "command_spectrum",
    "window_mask",
    "to_deg",
]


class MetricsError(ValueError):
    """The error signal or window cannot be evaluated; the message names the problem."""


@dataclass(frozen=True, slots=True)
class ErrorIndices:
    """Me, mu, sigma of |e| and the RMS of e, in the unit of the input; ``n`` samples used."""

    me: float
    mu: float
    sigma: float
    rms: float
    n: int
    n_dropped: int = 0

    def scaled(self, factor: float) -> ErrorIndices:
        """The same indices in another unit (e.g. ``factor = 180/pi`` for degrees)."""
        return ErrorIndices(self.me * factor, self.mu * factor, self.sigma * factor, self.rms * factor,
                            self.n, self.n_dropped)

    def as_dict(self) -> dict[str, float | int]:
        return asdict(self)


def to_deg(x_rad: float) -> float:
    return float(x_rad) * 180.0 / math.pi


def window_mask(t: Sequence[float] | np.ndarray, window: tuple[float | None, float | None] | None) -> np.ndarray:
    """Boolean mask of samples with ``window[0] <= t <= window[1]`` (None = open end)."""
    tt = np.asarray(t, dtype=float)
    if tt.ndim != 1:
        raise MetricsError(f"time base must be 1-D, got shape {tt.shape}")
    if not np.all(np.isfinite(tt)):
        raise MetricsError("time base contains non-finite values")
    mask = np.ones(tt.shape, dtype=bool)
    if window is None:
        return mask
    if len(window) != 2:
        raise MetricsError(f"window must be (t_start_s, t_end_s), got {window!r}")
    lo, hi = window
    if lo is not None and hi is not None and hi < lo:
        raise MetricsError(f"window end {hi} s is before its start {lo} s")
    if lo is not None:
        mask &= tt >= lo
    if hi is not None:
        mask &= tt <= hi
    return mask


def _select(e, t, window, nan: str) -> tuple[np.ndarray, int]:
    ee = np.asarray(e, dtype=float)
    if ee.ndim != 1:
        raise MetricsError(f"error signal must be 1-D, got shape {ee.shape}")
    if window is not None:
        if t is None:
            raise MetricsError("a window needs the time base t")
        tt = np.asarray(t, dtype=float)
        if tt.shape != ee.shape:
            raise MetricsError(f"time base has {tt.size} samples but the error has {ee.size}")
        ee = ee[window_mask(tt, window)]
    elif t is not None and np.asarray(t).shape != ee.shape:
        raise MetricsError(f"time base has {np.asarray(t).size} samples but the error has {ee.size}")
    finite = np.isfinite(ee)
    dropped = int(ee.size - np.count_nonzero(finite))
    if dropped:
        if nan == "raise":
            raise MetricsError(f"error signal has {dropped} non-finite sample(s) of {ee.size} "
                               "(pass nan='omit' to drop them)")
        if nan != "omit":
            raise MetricsError(f"nan must be 'raise' or 'omit', got {nan!r}")
        ee = ee[finite]
    if ee.size == 0:
        raise MetricsError("no samples in the window" if window is not None else "empty error signal")
    return ee, dropped


def error_indices(e, t=None, window=None, nan: str = "raise") -> ErrorIndices:
    """Me, mu, sigma (of |e|) and RMS (of e) over the window. See the module doc for definitions."""
    ee, dropped = _select(e, t, window, nan)
    a = np.abs(ee)
    mu = float(a.mean())
    sigma = float(math.sqrt(max(float(np.mean((a - mu) ** 2)), 0.0)))
    return ErrorIndices(me=float(a.max()), mu=mu, sigma=sigma, rms=float(math.sqrt(float(np.mean(ee * ee)))),
                        n=int(ee.size), n_dropped=dropped)


def rms(e, t=None, window=None, nan: str = "raise") -> float:
    ee, _ = _select(e, t, window, nan)
    return float(math.sqrt(float(np.mean(ee * ee))))


def share_within(e, band: float, t=None, window=None, nan: str = "raise") -> float:
    """Fraction (0..1) of samples with |e| <= band (band > 0, same unit as e)."""
    if not (isinstance(band, int | float) and math.isfinite(band) and band > 0):
        raise MetricsError(f"band must be a positive finite number, got {band!r}")
    ee, _ = _select(e, t, window, nan)
    return float(np.count_nonzero(np.abs(ee) <= band)) / ee.size


def tip_height_metrics(err_m, t=None, window=None, nan: str = "raise",
                       bands_m: tuple[float, ...] = (F10_BAND_M, F25_BAND_M)) -> dict[str, float | int]:
    """Tip-height error figures in metres: ``rms_m, me_m, mu_m, sigma_m, n`` and ``f10, f25``.

    ``err_m`` is tip height minus target height. Extra bands are reported as ``f{cm}`` (cm rounded).
    """
    idx = error_indices(err_m, t, window, nan)
    out: dict[str, float | int] = {"rms_m": idx.rms, "me_m": idx.me, "mu_m": idx.mu, "sigma_m": idx.sigma,
                                   "n": idx.n, "n_dropped": idx.n_dropped}
    for b in bands_m:
        out[f"f{round(b * 100)}"] = share_within(err_m, b, t, window, nan)
    return out


def roll_metrics_deg(err_rad, t=None, window=None, nan: str = "raise") -> dict[str, float]:
    """The paper's table row for a roll error in rad: ``Me_deg, mu_deg, sigma_deg, rms_deg``."""
    d = error_indices(err_rad, t, window, nan).scaled(180.0 / math.pi)
    return {"Me_deg": d.me, "mu_deg": d.mu, "sigma_deg": d.sigma, "rms_deg": d.rms}


SAT_EPISODE_S = 0.050
LIMIT_CYCLE_HZ = 2.0
LIMIT_CYCLE_SAT_PCT = 1.0
RAIL_CYCLE_HZ = 1.0  # rail-to-rail more than once a second is an oscillation, not tracking a chassis roll


def command_spectrum(u, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """One-sided amplitude spectrum (Hann window, mean removed) of a uniformly sampled command: (f_hz, amp)."""
    uu = np.asarray(u, dtype=float)
    if uu.ndim != 1 or uu.size < 8:
        raise MetricsError(f"command needs at least 8 samples, got {uu.size}")
    w = np.hanning(uu.size)
    amp = np.abs(np.fft.rfft((uu - uu.mean()) * w)) * 2.0 / w.sum()
    return np.fft.rfftfreq(uu.size, dt_s), amp


def saturation_indices(u, u_max: float, dt_s: float = 1e-3, episode_s: float = SAT_EPISODE_S,
                       lc_hz: float = LIMIT_CYCLE_HZ) -> dict[str, float | int | bool]:
    """sat_pct, sat_episodes (on one rail longer than episode_s), u_dom_hz, u_hf_share (variance above lc_hz) and the
    limit_cycle flag of a command sampled every dt_s (see the module doc)."""
    uu = np.asarray(u, dtype=float)
    if uu.size == 0:
        raise MetricsError("empty command")
    lim = 0.999 * u_max
    sat = np.abs(uu) >= lim
    n_sat = int(np.count_nonzero(sat))
    # run lengths of saturated stretches, per rail (a jump from one rail to the other ends an episode)
    episodes = 0
    for rail in (uu >= lim, uu <= -lim):
        edges = np.diff(np.concatenate(([0], rail.astype(np.int8), [0])))
        starts = np.flatnonzero(edges == 1)
        ends = np.flatnonzero(edges == -1)
        episodes += int(np.count_nonzero((ends - starts) * dt_s > episode_s))
    dom, hf = 0.0, 0.0
    if uu.size >= 8:
        f, a = command_spectrum(uu, dt_s)
        p = a * a
        keep = f > 0.05
        if np.any(keep) and float(p[keep].sum()) > 0.0:
            dom = float(f[keep][int(np.argmax(p[keep]))])
            hf = float(p[f > lc_hz].sum() / p[keep].sum())
    sat_pct = 100.0 * n_sat / uu.size
    # rail-to-rail swings: saturated stretches that alternate between the two rails, as cycles per second
    side = np.sign(uu[sat]) if n_sat else np.zeros(0)
    swings = int(np.count_nonzero(np.diff(side) != 0)) if side.size > 1 else 0
    rail_hz = 0.5 * swings / (uu.size * dt_s)
    lc = bool(sat_pct >= LIMIT_CYCLE_SAT_PCT and (dom > lc_hz or hf > 0.5 or rail_hz >= RAIL_CYCLE_HZ))
    return {"sat_pct": sat_pct, "sat_episodes": episodes, "u_dom_hz": dom, "u_hf_share": hf,
            "rail_cycle_hz": rail_hz, "limit_cycle": lc}
