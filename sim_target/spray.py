"""Spray deposition from flat-fan nozzles along the boom, and the paper's Table 4 coverage CV.

Model (all assumed; the paper gives only the Table 4 results):
- Nozzles every ``spacing_m`` (0.5 m) across the boom, 110 deg flat fans pointing along the boom normal.
- A nozzle at height h, tilted by gamma (boom angle relative to the ground line), spreads its flow over
  fan angles alpha in +/-55 deg with a parabolic angular density rho(alpha) = 3/(4 a) (1 - (alpha/a)^2)
  (a flat-fan pattern that tapers to its edges). On the ground, u = h tan(alpha + gamma), so the lateral
  density is rho(alpha) h / (h^2 + u^2): height-dependent width and peak.
- A height-dependent deposition efficiency eta(h) = 1 / (1 + (h / h_drift)^2), h_drift = 1.5 m: fine
  droplets lost to drift and evaporation grow with release height.
- The fan is thin along travel, so a strip of ground at travel distance s gets the lateral pattern of the
  instant the boom passes over it: deposit(s, x) = sum over nozzles at t = s / v.
CV at X (Table 4's 2, 3, 4 m left/right of the centre): the ground is tiled with ``card_m`` square
"water-sensitive papers"; CV(X) = std / mean (%) of the card deposits over all cards whose centres lie
in the band X +/- ``band_m`` across the whole pass (along-travel and across-band variation together).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

POSITIONS_M = {"L2": -2.0, "L3": -3.0, "L4": -4.0, "R2": 2.0, "R3": 3.0, "R4": 4.0}


def nozzle_positions(half_span_m: float, spacing_m: float = 0.5) -> np.ndarray:
    n = int(math.floor(2 * half_span_m / spacing_m + 1e-9))
    return (np.arange(n) - (n - 1) / 2.0) * spacing_m


def lateral_pattern(x: np.ndarray, xn: np.ndarray, h: np.ndarray, gamma: np.ndarray | float = 0.0,
                    fan_deg: float = 110.0, h_drift_m: float = 1.5) -> np.ndarray:
    """Deposit density per metre across the boom at ground points ``x`` from nozzles ``xn`` (unit flow each).

    ``h`` (per nozzle) in m, ``gamma`` boom-to-ground tilt in rad. Returns shape (len(x),).
    """
    a = math.radians(fan_deg) / 2.0
    h = np.maximum(np.asarray(h, float), 0.05)
    u = x[:, None] - xn[None, :]
    alpha = np.arctan2(u, h[None, :]) - gamma
    rho = np.where(np.abs(alpha) < a, 0.75 / a * (1.0 - (alpha / a) ** 2), 0.0)
    eta = 1.0 / (1.0 + (h / h_drift_m) ** 2)
    return (rho * (h[None, :] / (h[None, :] ** 2 + u ** 2)) * eta[None, :]).sum(axis=1)


def deposit_pass(tip_left_m: Sequence[float], tip_right_m: Sequence[float], dt_s: float, speed_m_s: float,
                 half_span_m: float, spacing_m: float = 0.5, fan_deg: float = 110.0, card_m: float = 0.1,
                 h_drift_m: float = 1.5) -> tuple[np.ndarray, np.ndarray]:
    """Deposit grid over a pass from tip-height time series (boom assumed straight between the tips).

    Returns (x_centres, cards): cards[i, j] is the mean deposit on the card at travel row i, lateral
    column j (arbitrary units: nozzle flow 1 per second).
    """
    hl = np.asarray(tip_left_m, float)
    hr = np.asarray(tip_right_m, float)
    t = np.arange(len(hl)) * dt_s
    length = t[-1] * speed_m_s
    sub = 2                                              # two pattern rows per card along travel
    ds = card_m / sub
    s = np.arange(0.0, length, ds)
    ts = s / speed_m_s
    hls, hrs = np.interp(ts, t, hl), np.interp(ts, t, hr)
    xn = nozzle_positions(half_span_m, spacing_m)
    dx = card_m / 5.0
    ncol = int(round(2 * half_span_m / card_m))
    x = (np.arange(ncol * 5) + 0.5) * dx - half_span_m
    frac = (xn + half_span_m) / (2 * half_span_m)
    rows = np.empty((len(s), len(x)))
    for i in range(len(s)):
        h = hls[i] + frac * (hrs[i] - hls[i])
        gamma = math.atan2(hrs[i] - hls[i], 2 * half_span_m)
        rows[i] = lateral_pattern(x, xn, h, gamma, fan_deg, h_drift_m)
    nrow = len(s) // sub
    rows = rows[: nrow * sub].reshape(nrow, sub, ncol, 5).mean(axis=(1, 3)) / speed_m_s
    xc = (np.arange(ncol) + 0.5) * card_m - half_span_m
    return xc, rows


def cv_at(xc: np.ndarray, cards: np.ndarray, x_m: float, band_m: float = 0.5) -> float:
    """CV (%) of the card deposits with centres in x_m +/- band_m."""
    sel = cards[:, np.abs(xc - x_m) <= band_m + 1e-9]
    m = float(sel.mean())
    return 100.0 * float(sel.std()) / m if m > 0 else float("inf")


def cv_table(tip_left_m: Sequence[float], tip_right_m: Sequence[float], dt_s: float, speed_m_s: float,
             half_span_m: float, band_m: float = 0.5, **kw) -> dict[str, float]:
    """Table 4 CVs: keys L2 L3 L4 R2 R3 R4 (percent)."""
    xc, cards = deposit_pass(tip_left_m, tip_right_m, dt_s, speed_m_s, half_span_m, **kw)
    return {k: cv_at(xc, cards, x, band_m) for k, x in POSITIONS_M.items()}


def rigid_cv(scenario: str = "field", seed: int = 1, duration_s: float = 60.0, dt_s: float = 0.01) -> dict[str, float]:
    """Baseline: the unsuspended boom (fixed to the chassis) in the scenario's excitation."""
    from .plant import Plant
    p = Plant.from_scenario(scenario, seed=seed, rigid=True)
    every = int(round(dt_s / 1e-3))
    hl, hr = [], []
    for k in range(int(round(duration_s / 1e-3))):
        p.step(0.0, False)
        if k % every == 0:
            hl.append(p.tip_left_height_m)
            hr.append(p.tip_right_height_m)
    speed = getattr(p.exc, "speed_m_s", 4.0 / 3.6)
    return cv_table(hl, hr, dt_s, speed, p.p["half_span_m"])
