"""host_tools.dsp: the zero-phase low-pass on an FFT-friendly extension equals the plain odd extension."""

import numpy as np
import pytest

from host_tools import dsp


def _plain(x, fs, fc, order=4):
    """The textbook form: odd extension of the detrended signal to exactly 2n, |H|^2 of eq. filtfilt."""
    n = x.size
    line = x[0] + (x[-1] - x[0]) * np.linspace(0.0, 1.0, n)
    r = x - line
    ext = np.concatenate([r, -r[::-1]])
    f = np.fft.rfftfreq(2 * n, d=1.0 / fs)
    return np.fft.irfft(np.fft.rfft(ext) / (1.0 + (f / fc) ** (2 * order)), n=2 * n)[:n] + line


@pytest.mark.parametrize("n", [65061, 4099, 1000])  # 2n = 2 * 3^2 * 7229 (slow prime), a prime, smooth
def test_fast_length_extension_matches_the_odd_extension(n):
    rng = np.random.default_rng(n)
    t = np.arange(n) / 1000.0
    x = np.sin(2 * np.pi * 0.7 * t) + 0.3 * t + 0.05 * rng.standard_normal(n)
    y = dsp.zero_phase_lowpass(x, 1000.0, 3.0)
    ref = _plain(x, 1000.0, 3.0)
    # ends included (both joins are kept); the far jump leaks 2e-8 into a 4 s record at 3 Hz, 1e-11 at 65 s
    assert np.max(np.abs(y - ref)) < 1e-7 * np.max(np.abs(ref))
    assert np.std(y - np.sin(2 * np.pi * 0.7 * t) - 0.3 * t) < 0.01  # and it does filter the noise


@pytest.mark.parametrize("n", [4, 5, 7, 11, 64, 65061])
def test_fast_len_is_5_smooth_and_not_shorter(n):
    m = dsp._fast_len(2 * n)
    assert m >= 2 * n and m <= 2 * 2 * n
    k = m
    for p in (2, 3, 5):
        while k % p == 0:
            k //= p
    assert k == 1, m
