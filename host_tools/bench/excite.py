"""Excitation signals for identification runs: pure functions, no I/O, no clock.

The valve of a valve-controlled cylinder integrates (command -> velocity), so an open-loop signal on the
valve walks the cylinder into an end stop. The excitation therefore rides on a proportional hold loop on
the joint angle around a hold position:

    u = clip(kp (zeta_ref(t) - zeta) + u_exc(t), -amplitude_limit, +amplitude_limit)

with ``u_exc`` a chirp or a PRBS (amplitude ``amplitude_v``) and ``zeta_ref`` the hold position plus an
optional staircase of hold offsets (several stroke positions make the chamber volumes vary). The guard
:func:`check_limits` says when the run must abort to the safe state: joint angle beyond
``hold_rad +- angle_limit_rad``, or a measured rate beyond ``rate_limit_rad_s``.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np


class ExciteError(ValueError):
    """An excitation plan is invalid; the message names the offending field and its allowed range."""


KINDS = ("chirp", "prbs")


def chirp(t_s, f0_hz: float, f1_hz: float, duration_s: float, amplitude: float, taper_s: float = 1.0):
    """Logarithmic sweep f0 -> f1 over ``duration_s`` (amplitude, cosine taper in and out; 0 outside)."""
    if not (0 < f0_hz < f1_hz):
        raise ExciteError(f"chirp needs 0 < f0 < f1, got f0={f0_hz} Hz, f1={f1_hz} Hz")
    if duration_s <= 0:
        raise ExciteError(f"chirp duration must be positive, got {duration_s} s")
    t = np.asarray(t_s, dtype=float)
    k = math.log(f1_hz / f0_hz) / duration_s
    phase = 2 * math.pi * f0_hz * (np.expm1(k * np.clip(t, 0, duration_s)) / k)
    y = amplitude * np.sin(phase)
    return y * _taper(t, duration_s, taper_s)


def _taper(t: np.ndarray, duration_s: float, taper_s: float) -> np.ndarray:
    t = np.atleast_1d(t)
    w = np.ones_like(t)
    if taper_s > 0:
        a = np.clip(t / taper_s, 0, 1)
        b = np.clip((duration_s - t) / taper_s, 0, 1)
        w = 0.5 - 0.5 * np.cos(math.pi * np.minimum(a, b))
    w[(t < 0) | (t > duration_s)] = 0.0
    return w


# primitive polynomial taps (Fibonacci LFSR, bits numbered from 1) for maximum-length sequences
_TAPS = {5: (5, 3), 6: (6, 5), 7: (7, 6), 8: (8, 6, 5, 4), 9: (9, 5), 10: (10, 7), 11: (11, 9)}


@functools.lru_cache(maxsize=32)
def _mls(order: int) -> tuple[float, ...]:
    n = (1 << order) - 1
    state = 1
    out = []
    taps = _TAPS[order]
    for _ in range(n):
        out.append(1.0 if state & 1 else -1.0)
        fb = 0
        for tp in taps:
            fb ^= (state >> (order - tp)) & 1
        state = (state >> 1) | (fb << (order - 1))
    return tuple(out)


def mls(order: int, seed: int = 1) -> np.ndarray:
    """Maximum-length sequence of +-1 values, length 2^order - 1 (order 5..11); ``seed`` rotates it."""
    if order not in _TAPS:
        raise ExciteError(f"PRBS order must be one of {sorted(_TAPS)}, got {order}")
    out = np.array(_mls(order))
    return np.roll(out, int(seed) % out.size)


def prbs(t_s, bit_s: float, amplitude: float, order: int = 9, seed: int = 1, duration_s: float | None = None,
         taper_s: float = 0.0):
    """PRBS (maximum-length) with bit time ``bit_s``; repeats after (2^order - 1) bits; 0 outside [0, T]."""
    if bit_s <= 0:
        raise ExciteError(f"PRBS bit time must be positive, got {bit_s} s")
    t = np.asarray(t_s, dtype=float)
    seq = mls(order, seed)
    k = np.floor(np.clip(t, 0, None) / bit_s).astype(np.int64) % seq.size
    y = amplitude * seq[k]
    if duration_s is not None:
        y = y * _taper(t, duration_s, taper_s)
    else:
        y = np.where(t < 0, 0.0, y)
    return y


@dataclass(frozen=True)
class Plan:
    """A validated identification excitation (SI units; angles in rad)."""

    kind: str = "chirp"
    duration_s: float = 60.0
    amplitude_v: float = 2.0          # excitation amplitude on the valve
    u_limit_v: float = 6.0            # |u| never exceeds this (hold + excitation)
    hold_rad: float = 0.0             # joint angle (zeta) to hold around
    angle_limit_rad: float = 0.08     # abort if |zeta - hold| exceeds this
    rate_limit_rad_s: float = 0.5     # abort if |zeta_dot| exceeds this
    kp_v_rad: float = 60.0            # hold loop gain (V per rad of joint error)
    f0_hz: float = 0.05
    f1_hz: float = 3.0
    bit_s: float = 0.25               # PRBS bit time
    steps_rad: tuple[float, ...] = (0.0, 0.03, -0.03, 0.0)  # hold-offset staircase over the run
    seed: int = 1
    settle_s: float = 2.0             # hold only, before the excitation starts

    def __post_init__(self) -> None:
        def need(cond: bool, msg: str) -> None:
            if not cond:
                raise ExciteError(msg)
        need(self.kind in KINDS, f"kind must be one of {', '.join(KINDS)}, got {self.kind!r}")
        need(0 < self.duration_s <= 3600, f"duration_s must be in (0, 3600] s, got {self.duration_s}")
        need(0 < self.u_limit_v <= 24, f"u_limit_v must be in (0, 24] V, got {self.u_limit_v}")
        need(0 < self.amplitude_v <= self.u_limit_v,
             f"amplitude_v must be in (0, u_limit_v={self.u_limit_v}] V, got {self.amplitude_v}")
        need(0 < self.angle_limit_rad <= 0.2, f"angle_limit_rad must be in (0, 0.2] rad, got {self.angle_limit_rad}")
        need(abs(self.hold_rad) <= 0.15, f"hold_rad must be within +-0.15 rad, got {self.hold_rad}")
        need(0 < self.rate_limit_rad_s <= 2.0, f"rate_limit_rad_s must be in (0, 2] rad/s, got {self.rate_limit_rad_s}")
        need(0 < self.kp_v_rad <= 1e4, f"kp_v_rad must be in (0, 1e4] V/rad, got {self.kp_v_rad}")
        need(0 < self.f0_hz < self.f1_hz <= 50, f"need 0 < f0_hz < f1_hz <= 50 Hz, got {self.f0_hz}, {self.f1_hz}")
        need(0.001 <= self.bit_s <= 10, f"bit_s must be in [0.001, 10] s, got {self.bit_s}")
        need(self.settle_s >= 0, f"settle_s must be >= 0, got {self.settle_s}")
        need(len(self.steps_rad) >= 1, "steps_rad needs at least one hold offset")
        for s in self.steps_rad:
            need(abs(s) < 0.8 * self.angle_limit_rad,
                 f"hold offset {s} rad must stay within 80 % of angle_limit_rad={self.angle_limit_rad}")

    @property
    def total_s(self) -> float:
        return self.settle_s + self.duration_s


def reference(plan: Plan, t_s):
    """Hold reference zeta_ref(t): the hold position plus the staircase of offsets (rad)."""
    t = np.asarray(t_s, dtype=float) - plan.settle_s
    n = len(plan.steps_rad)
    k = np.clip(np.floor(t / plan.duration_s * n), 0, n - 1).astype(np.int64)
    return plan.hold_rad + np.asarray(plan.steps_rad, dtype=float)[k]


def signal(plan: Plan, t_s):
    """The excitation part u_exc(t) in V (zero during the settle time and after the run)."""
    t = np.asarray(t_s, dtype=float) - plan.settle_s
    if plan.kind == "chirp":
        return chirp(t, plan.f0_hz, plan.f1_hz, plan.duration_s, plan.amplitude_v)
    return prbs(t, plan.bit_s, plan.amplitude_v, seed=plan.seed, duration_s=plan.duration_s, taper_s=0.5)


def command(plan: Plan, t_s: float, zeta_rad: float) -> float:
    """Valve command (V) at time ``t_s`` for the measured joint angle: hold loop + excitation, clipped."""
    return hold_command(plan, float(np.ravel(reference(plan, t_s))[0]), float(np.ravel(signal(plan, t_s))[0]),
                        zeta_rad)


def hold_command(plan: Plan, zeta_ref_rad: float, u_exc_v: float, zeta_rad: float) -> float:
    """The same with precomputed reference and excitation samples (for a 1 kHz loop)."""
    u = plan.kp_v_rad * (zeta_ref_rad - zeta_rad) + u_exc_v
    return float(min(max(u, -plan.u_limit_v), plan.u_limit_v))


def check_limits(plan: Plan, zeta_rad: float, zeta_dot_rad_s: float) -> str | None:
    """None while safe; otherwise the reason the run must abort to the safe state."""
    if not (math.isfinite(zeta_rad) and math.isfinite(zeta_dot_rad_s)):
        return "joint angle or rate is not finite"
    if abs(zeta_rad - plan.hold_rad) > plan.angle_limit_rad:
        return (f"joint angle {math.degrees(zeta_rad):.2f} deg outside hold {math.degrees(plan.hold_rad):.2f} "
                f"+- {math.degrees(plan.angle_limit_rad):.2f} deg")
    if abs(zeta_dot_rad_s) > plan.rate_limit_rad_s:
        return f"joint rate {zeta_dot_rad_s:.3f} rad/s beyond the limit {plan.rate_limit_rad_s} rad/s"
    return None
