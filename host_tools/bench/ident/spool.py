"""The valve's spool against its command: a 2nd-order lag with a dead time (SpoolModel), fitted to the
spool reports, and the minimiser both spool fits use (a grid, then Nelder-Mead)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .recording import NotExcitingError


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
        return lag2(np.asarray(u_frac, dtype=float), dt_s, 2 * math.pi * self.freq_hz, self.damping, self.delay_s)

    def to_json(self) -> dict:
        return {"freq_hz": self.freq_hz, "damping": self.damping, "delay_ms": self.delay_s * 1e3,
                "fit_rms": self.rms, "reports": self.n, "x3_residual_ratio": self.rms_x3_ratio}


def lag2(u: np.ndarray, dt_s: float, w: float, z: float, tau: float, spec: np.ndarray | None = None) -> np.ndarray:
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
    """Least-squares fit of :class:`SpoolModel` to the spool reports (``minimise_lag2``)."""
    ts, vs = samples
    inside = (ts >= t_s[0]) & (ts <= t_s[-1])
    ts, vs = ts[inside], vs[inside]
    if ts.size < 50:
        raise NotExcitingError(f"only {ts.size} spool reports inside the recording; cannot fit the spool model")
    dt = float((t_s[-1] - t_s[0]) / (t_s.size - 1))
    spec = np.fft.rfft(u_frac - u_frac[0], 2 * u_frac.size)

    def cost(w: float, z: float, tau: float) -> float:
        y = lag2(u_frac, dt, w, z, tau, spec)
        e = np.interp(ts, t_s, y) - vs
        return float(np.mean(e * e))

    w, z, tau, c = minimise_lag2(cost, SPOOL_DAMPING_GRID, SPOOL_DELAY_GRID_S, SPOOL_FIT_EVALS)
    return SpoolModel(w / (2 * math.pi), z, tau, math.sqrt(c), int(ts.size))


def minimise_lag2(cost, dampings, delays, evals: int) -> tuple[float, float, float, float]:
    """(w rad/s, damping, delay s, cost) of the best 2nd-order lag: a grid (SPOOL_FREQ_GRID_HZ x dampings x
    delays), then Nelder-Mead in (ln freq, damping, delay ms). Coordinate descent stalled in the narrow
    delay valley (1 ms is 10 % on theta4), where the simplex does not."""
    c0, w0, z0, t0 = min((cost(2 * math.pi * f, z, tau), 2 * math.pi * f, z, tau) for f in SPOOL_FREQ_GRID_HZ
                         for z in dampings for tau in delays)

    def cost_p(p: np.ndarray) -> float:
        if not (0.05 <= p[1] <= 3.0 and 0.0 <= p[2] <= 20.0):
            return math.inf
        return cost(2 * math.pi * math.exp(p[0]), float(p[1]), float(p[2]) * 1e-3)
    p, c = nelder_mead(cost_p, np.array([math.log(w0 / (2 * math.pi)), z0, t0 * 1e3]), np.array([0.3, 0.15, 1.0]),
                        evals)
    if not c < c0:
        return w0, z0, t0, c0
    return 2 * math.pi * math.exp(p[0]), float(p[1]), float(p[2]) * 1e-3, c


def nelder_mead(f, x0: np.ndarray, step: np.ndarray, max_evals: int) -> tuple[np.ndarray, float]:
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
