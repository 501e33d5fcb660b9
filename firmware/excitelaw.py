"""Bench law "excite": identification excitation on the valve, riding on a hold loop on the joint angle.

    u = kp (zeta_ref(k) - zeta) + u_exc(k)          (then the core's saturation, rate limit and mode override)

``zeta_ref`` is the hold position plus a staircase of up to four offsets (equal shares of the run), so
the chamber volumes vary over the run; ``u_exc`` is a PRBS (maximum-length LFSR, order 9, taps 9/5,
``bit_ticks`` per bit, cosine-free linear taper in/out), a logarithmic chirp f0 -> f1, or a slow linear
``ramp`` from -amplitude to +amplitude over the run (no taper; with ``kp_v_rad = 0`` an open-loop valve
ramp for ``boom-bench zero --valve-ramp``: valve null and deadband). Time is the
law's own tick counter since arming (the core is ticked every 1 ms), so a replay reproduces it exactly.
The plan is set between ticks with ``set_plan`` (the seam log records it as an operator event). After
``settle_ticks + run_ticks`` the excitation stops, the hold stays and ``done`` is True.

Safety is the core's: the supervisor's monitors still run and any fault drops to SAFE (valve neutral,
enable off); the bench tool adds the plan's angle and rate limits and disarms. Allocation-free update.
"""

from __future__ import annotations

import math

from firmware.laws import Law
from firmware.records import H_S

_TWO_PI = 2.0 * math.pi
PRBS = 0
CHIRP = 1
RAMP = 2
_KINDS = {"prbs": PRBS, "chirp": CHIRP, "ramp": RAMP}


class Excite(Law):
    __slots__ = ("kind", "kp", "amp", "u_lim", "hold", "s0", "s1", "s2", "s3", "n_steps", "settle", "run",
                 "bit_ticks", "taper", "lfsr", "seed_state", "bit", "f", "f_mul", "phase", "k", "done",
                 "u_exc", "_f0")

    uses_observers = False
    uses_pressures = False

    def __init__(self, p: dict[str, float]) -> None:
        super().__init__(p)
        self.set_plan()

    def set_plan(self, kind: str = "prbs", kp_v_rad: float = 40.0, amplitude_v: float = 1.0,
                 u_limit_v: float = 4.0, hold_rad: float = 0.0, steps_rad: tuple = (0.0,),
                 settle_s: float = 2.0, duration_s: float = 60.0, bit_s: float = 0.3, seed: int = 1,
                 f0_hz: float = 0.05, f1_hz: float = 3.0, taper_s: float = 0.5) -> None:
        """Configure (between ticks, not while ticking). Units SI; angles rad; ``steps_rad`` <= 4 offsets."""
        if kind not in _KINDS:
            raise ValueError(f"excite kind must be prbs, chirp or ramp, got {kind!r}")
        steps = tuple(float(s) for s in steps_rad)
        if not 1 <= len(steps) <= 4:
            raise ValueError(f"steps_rad needs 1..4 offsets, got {len(steps)}")
        self.kind = _KINDS[kind]
        self.kp = float(kp_v_rad)
        self.amp = float(amplitude_v)
        self.u_lim = float(u_limit_v)
        self.hold = float(hold_rad)
        padded = steps + (steps[-1],) * (4 - len(steps))
        self.s0, self.s1, self.s2, self.s3 = padded
        self.n_steps = len(steps)
        self.settle = int(round(settle_s / H_S))
        self.run = max(1, int(round(duration_s / H_S)))
        self.bit_ticks = max(1, int(round(bit_s / H_S)))
        self.taper = max(1, int(round(taper_s / H_S)))
        self.seed_state = (int(seed) % 511) + 1  # nonzero 9-bit state
        self.f = float(f0_hz)
        self.f_mul = math.exp(math.log(f1_hz / f0_hz) / self.run) if f1_hz > f0_hz > 0 else 1.0
        self._f0 = float(f0_hz)
        self.reset()

    def reset(self) -> None:
        super().reset()
        self.k = 0
        self.lfsr = self.seed_state
        self.bit = 1.0 if self.lfsr & 1 else -1.0
        self.f = self._f0
        self.phase = 0.0
        self.done = False
        self.u_exc = 0.0

    def update(self, est, ref, obs) -> float:
        k = self.k
        self.k = k + 1
        j = k - self.settle
        off = self.s0
        exc = 0.0
        if j >= 0:
            if j < self.run:
                i = (j * self.n_steps) // self.run
                off = self.s0 if i == 0 else (self.s1 if i == 1 else (self.s2 if i == 2 else self.s3))
                if self.kind == PRBS:
                    if j % self.bit_ticks == 0 and j > 0:
                        s = self.lfsr
                        fb = ((s >> 8) ^ (s >> 4)) & 1  # taps 9 and 5 of a 9-bit Fibonacci LFSR
                        s = ((s << 1) | fb) & 0x1FF
                        self.lfsr = s
                        self.bit = 1.0 if s & 1 else -1.0
                    exc = self.amp * self.bit
                elif self.kind == CHIRP:
                    self.phase += _TWO_PI * self.f * H_S
                    if self.phase > _TWO_PI:
                        self.phase -= _TWO_PI
                    self.f *= self.f_mul
                    exc = self.amp * math.sin(self.phase)
                else:  # RAMP: -amp .. +amp over the run
                    exc = self.amp * (2.0 * j / (self.run - 1) - 1.0) if self.run > 1 else 0.0
                w = min(j, self.run - 1 - j)
                if w < self.taper and self.kind != RAMP:
                    exc *= w / self.taper
            else:
                off = self.s0 if self.n_steps == 1 else (self.s1 if self.n_steps == 2 else
                                                          (self.s2 if self.n_steps == 3 else self.s3))
                self.done = True
        self.u_exc = exc
        u = self.kp * (self.hold + off - est.zeta) + exc
        lim = self.u_lim
        if u > lim:
            u = lim
        elif u < -lim:
            u = -lim
        self.m2 = 0.0
        return u
