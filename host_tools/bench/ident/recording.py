"""Recording: the seam between a log and the fit (1 ms grid, per slow channel its raw samples and
interpolation period), and the identification errors. ``recording_from_seam`` (here: a seam log's
excitation span; ``boom-bench identify --log`` and the information check read logs through it) and
``sil_ident.simulate_direct`` both build it."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


class IdentificationError(ValueError):
    """The recording or the options are invalid; the message names the problem."""


class NotExcitingError(IdentificationError):
    """The recording does not excite the model enough to identify it."""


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


def recording_from_seam(path: str) -> tuple[Recording, dict]:
    """The excitation span (valve enabled) of a seam log as a Recording; plus the header's params."""
    from firmware import seamlog
    try:
        log = seamlog.read(path)
    except seamlog.SeamLogError as e:
        raise IdentificationError(str(e)) from e
    a = log.arrays()
    if a["now_us"].size == 0:
        raise IdentificationError(f"{path}: no tick records")
    on = np.flatnonzero(a["enable"] != 0)
    if on.size < 1000:
        raise IdentificationError(f"{path}: the valve was enabled for only {on.size} ms; nothing to identify")
    sl = slice(int(on[0]), int(on[-1]) + 1)
    t_us = a["now_us"]
    t = t_us[sl] * 1e-6

    def samples(name: str) -> tuple[np.ndarray, np.ndarray]:
        # each new sample (count changed) at its own accept time t_us
        cnt = a[f"{name}.count"]
        new = np.flatnonzero(np.diff(cnt, prepend=cnt[0] - 1) != 0)
        ts = a[f"{name}.t_us"][new].astype(float)
        vs = np.asarray(a[f"{name}.value"][new], dtype=float)
        keep = np.concatenate(([True], np.diff(ts) > 0))
        if keep.sum() < 2:
            raise IdentificationError(f"{path}: channel {name} has fewer than two samples")
        return ts[keep], vs[keep]

    def channel(name: str) -> np.ndarray:
        # linearly interpolated onto the 1 ms grid: undoes the zero-order hold of the slower channels
        # (pressures/stroke 2 ms, IMU 5 ms, spool 10 ms)
        ts, vs = samples(name)
        return np.interp(t_us[sl].astype(float), ts, vs)

    def raw(name: str) -> tuple[np.ndarray, np.ndarray]:
        ts, vs = samples(name)
        inside = (ts >= t_us[sl][0]) & (ts <= t_us[sl][-1])
        return ts[inside] * 1e-6, vs[inside]

    def period(name: str) -> float:
        ts, _ = samples(name)
        return float(np.median(np.diff(ts))) * 1e-6

    ch = {k: channel(k) for k in CHANNELS if k != "u_v"}
    periods = {k: period(k) for k in ch}
    periods["spool"] = period("valve_spool")
    rec = Recording(t_s=t, u_v=np.asarray(a["u_v"][sl], dtype=float), spool=channel("valve_spool"),
                          spool_samples=raw("valve_spool"), imu_rate_samples=raw("imu_rate_rad_s"),
                          interp_period_s=periods, source=path, **ch)
    return rec, dict(log.header["params"])
