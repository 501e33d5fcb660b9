"""Offline signal processing for identification: zero-phase Butterworth low-pass, derivatives, resampling.

numpy only (scipy is not a project dependency).

- :func:`zero_phase_lowpass` applies the magnitude response of a forward-backward (filtfilt) Butterworth
  filter of order ``order``, |H(f)|^2 = 1 / (1 + (f/fc)^(2 order)), in the frequency domain on an
  even-symmetric extension of the signal (so the circular FFT sees no jump at the ends). Zero phase, so
  the filtered signals keep their relative timing; the same filter is applied to every signal of a
  regression, which keeps a linear-in-parameters equation exact after filtering (an LTI filter commutes
  with the parameters and with differentiation).
- :func:`derivative` is the central difference (second order), also LTI in the interior, so
  ``derivative(zero_phase_lowpass(x)) == zero_phase_lowpass(derivative(x))`` up to the ends.
- :func:`resample_uniform` puts irregularly timed samples (CAN frames, 200 Hz IMU) on one uniform grid
  with zero-order hold (what the controller tick sees) or linear interpolation.
"""

from __future__ import annotations

import math

import numpy as np


class SignalError(ValueError):
    """A signal cannot be processed; the message names the problem."""


def zero_phase_lowpass(x: np.ndarray, fs_hz: float, fc_hz: float, order: int = 4,
                       desmooth_s: float = 0.0) -> np.ndarray:
    """Zero-phase Butterworth low-pass (forward-backward magnitude response), along the last axis.

    ``desmooth_s`` = T > 0 also undoes the linear interpolation of a channel sampled every T s onto the
    grid: that interpolation is a triangle filter, sinc^2(f T) (1.8 % down at 15 Hz for T = 5 ms), which
    otherwise tilts one channel's gain against the others' in the equations (the pendulum coupling of the
    field boom moved by 15 %). Its inverse is applied where sinc^2 > 0.5 (well above any pass band here).
    """
    x = np.asarray(x, dtype=float)
    if not (fs_hz > 0 and 0 < fc_hz < fs_hz / 2):
        raise SignalError(f"cut-off {fc_hz} Hz must be between 0 and half the sample rate {fs_hz / 2} Hz")
    if order < 1:
        raise SignalError(f"filter order must be >= 1, got {order}")
    n = x.shape[-1]
    if n < 4:
        raise SignalError(f"signal too short to filter ({n} samples)")
    # remove a straight line through the end points before mirroring (keeps the extension smooth)
    tt = np.linspace(0.0, 1.0, n)
    a = x[..., :1]
    b = x[..., -1:]
    line = a + (b - a) * tt
    r = x - line
    # odd extension of a zero-ended signal (C1 at both joins), as long as the next FFT-friendly length: a
    # record's 2n often has a large prime factor (65 061 samples: 2 * 3^2 * 7229), and pocketfft's
    # Bluestein path for it is 10x slower. The tail mirrors the end about n for its first half and the start
    # about 0 for its second; where the two meet, at least n/2 samples from the data, the small jump is
    # far outside any pass band's impulse response. For L = 2n this is the plain odd extension.
    m = _fast_len(2 * n) - n
    h = m // 2
    ext = np.concatenate([r, -r[..., n - 1:n - 1 - h:-1], -r[..., m - h - 1::-1]], axis=-1)
    f = np.fft.rfftfreq(ext.shape[-1], d=1.0 / fs_hz)
    h2 = 1.0 / (1.0 + (f / fc_hz) ** (2 * order))
    if desmooth_s > 0:
        h2 = h2 / np.maximum(np.sinc(f * desmooth_s) ** 2, 0.5)
    y = np.fft.irfft(np.fft.rfft(ext, axis=-1) * h2, n=ext.shape[-1], axis=-1)[..., :n]
    return y + line


def _fast_len(n: int) -> int:
    """The smallest 2^a 3^b 5^c >= n (a length pocketfft transforms without its slow prime path)."""
    best = 1 << max(0, (n - 1).bit_length())
    p5 = 1
    while p5 < best:
        p35 = p5
        while p35 < best:
            p = p35
            while p < n:
                p *= 2
            best = min(best, p)
            p35 *= 3
        p5 *= 5
    return best


def derivative(x: np.ndarray, dt_s: float) -> np.ndarray:
    """Central-difference derivative (one-sided second-order at the ends)."""
    x = np.asarray(x, dtype=float)
    if x.shape[-1] < 3:
        raise SignalError("need at least 3 samples to differentiate")
    return np.gradient(x, dt_s, axis=-1, edge_order=2)


def resample_uniform(t_s: np.ndarray, x: np.ndarray, grid_s: np.ndarray, method: str = "zoh") -> np.ndarray:
    """Values of the samples (t_s, x) on ``grid_s``: zero-order hold ('zoh') or linear ('linear')."""
    t_s = np.asarray(t_s, dtype=float)
    x = np.asarray(x, dtype=float)
    if t_s.shape != x.shape or t_s.ndim != 1:
        raise SignalError(f"time stamps {t_s.shape} and values {x.shape} must be 1-D of the same length")
    if t_s.size == 0:
        raise SignalError("no samples to resample")
    if np.any(np.diff(t_s) < 0):
        raise SignalError("time stamps are not monotonic")
    if method == "linear":
        return np.interp(grid_s, t_s, x)
    if method != "zoh":
        raise SignalError(f"resample method must be 'zoh' or 'linear', got {method!r}")
    idx = np.searchsorted(t_s, grid_s, side="right") - 1
    return x[np.clip(idx, 0, x.size - 1)]


def amplitude_spectrum(x: np.ndarray, fs_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """One-sided amplitude spectrum (Hann window, amplitude-corrected): (freq_hz, amplitude)."""
    x = np.asarray(x, dtype=float)
    x = x - x.mean()
    w = np.hanning(x.size)
    spec = np.abs(np.fft.rfft(x * w)) * 2.0 / max(w.sum(), 1e-300)
    return np.fft.rfftfreq(x.size, d=1.0 / fs_hz), spec


def effective_sample_size(res: np.ndarray, max_lag: int | None = None) -> float:
    """N_eff = N / (1 + 2 sum_k rho_k) from the residual autocorrelation (Bartlett-style, lags until the
    autocorrelation first drops below zero). Used to widen confidence intervals for coloured residuals."""
    r = np.asarray(res, dtype=float)
    r = r - r.mean()
    n = r.size
    if n < 8:
        return float(n)
    denom = float(np.dot(r, r))
    if denom <= 0:
        return float(n)
    m = 2 ** int(np.ceil(np.log2(2 * n)))
    fr = np.fft.rfft(r, n=m)
    acf = np.fft.irfft(fr * np.conj(fr), n=m)[:n] / denom
    max_lag = n // 4 if max_lag is None else min(max_lag, n - 1)
    s = 0.0
    for k in range(1, max_lag):
        if acf[k] <= 0:
            break
        s += acf[k]
    return float(max(1.0, n / (1.0 + 2.0 * s)))


def white_noise_std(values: np.ndarray) -> float:
    """Std of the white noise on a smooth signal, from its fifth differences (var = 252 sigma^2; robust:
    MAD). The fifth difference suppresses a 5 Hz pendulum motion sampled at 200 Hz by 1e-4; the third
    left enough of the field boom's motion in to read the gyro noise 30 % high."""
    d5 = np.diff(np.asarray(values, dtype=float), 5)
    if d5.size < 10:
        return 0.0
    mad = float(np.median(np.abs(d5 - np.median(d5))))
    return 1.4826 * mad / math.sqrt(252.0)
