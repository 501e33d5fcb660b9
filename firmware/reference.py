"""Reference generation (design.md tick step 4): x1d and its first three derivatives (Hypothesis 2, #16).

Kinds: hold, sine (analytic derivatives, phase on the absolute controller clock so it stays coherent with
the plant's time in lockstep: x1d = A sin(w (t - t0))), step, chirp and terrain following; step, chirp
and terrain go through a 3rd-order prefilter (triple pole w_f): x''' = w^3 (r - x) - 3 w^2 x' - 3 w x''.
"""

from __future__ import annotations

import math

from firmware.fmath import f32, sdiff_us
from firmware.records import H_S

REF_HOLD = 0
REF_SINE = 1
REF_STEP = 2
REF_CHIRP = 3
REF_TERRAIN = 4

KINDS = {"hold": REF_HOLD, "sine": REF_SINE, "step": REF_STEP, "chirp": REF_CHIRP, "terrain": REF_TERRAIN}


class Prefilter3:
    """3rd-order prefilter (Hypothesis 2): x, x', x'' states, x''' computed; semi-implicit Euler."""

    __slots__ = ("w", "c0", "c1", "c2", "x", "v", "a", "j")

    def __init__(self, w: float) -> None:
        self.set_bandwidth(w)
        self.x = self.v = self.a = self.j = 0.0

    def set_bandwidth(self, w: float) -> None:
        self.w = w
        self.c0 = w * w * w
        self.c1 = 3.0 * w * w
        self.c2 = 3.0 * w

    def reset(self, x: float) -> None:
        self.x = x
        self.v = self.a = self.j = 0.0

    def step(self, r: float) -> None:
        j = self.c0 * (r - self.x) - self.c1 * self.v - self.c2 * self.a
        self.j = j
        self.a += H_S * j
        self.v += H_S * self.a
        self.x += H_S * self.v

    def round32(self) -> None:
        self.x = f32(self.x)
        self.v = f32(self.v)
        self.a = f32(self.a)


class Reference:
    """Outputs r0 = x1d, r1 = x1d', r2 = x1d'', r3 = x1d''' (rad, rad/s, rad/s^2, rad/s^3)."""

    __slots__ = ("kind", "amp", "w", "phase", "t0_us", "offset", "f0", "f1", "dur", "pf", "lpf_a",
                 "slope_lpf", "r_max", "r0", "r1", "r2", "r3", "primed", "hold_terrain")

    def __init__(self, p: dict[str, float]) -> None:
        self.pf = Prefilter3(p["ref_prefilter_rad_s"])
        self.kind = REF_HOLD
        self.amp = self.w = self.phase = self.offset = 0.0
        self.f0 = self.f1 = 0.0
        self.dur = 1.0
        self.t0_us = 0
        self.slope_lpf = 0.0
        self.r0 = self.r1 = self.r2 = self.r3 = 0.0
        self.primed = False
        self.hold_terrain = False
        self.configure(p)

    def configure(self, p: dict[str, float]) -> None:
        self.pf.set_bandwidth(p["ref_prefilter_rad_s"])
        self.lpf_a = 1.0 - math.exp(-p["terrain_lpf_rad_s"] * H_S)
        self.r_max = p["ref_max_rad"]

    def set(self, kind: str, amplitude_rad: float = 0.05, freq_rad_s: float = 1.0, phase_rad: float = 0.0,
            t0_us: int = 0, offset_rad: float = 0.0, f0_hz: float = 0.05, f1_hz: float = 1.0,
            duration_s: float = 60.0) -> None:
        """Select a trajectory (not in the tick). Unknown kinds raise ValueError."""
        if kind not in KINDS:
            raise ValueError(f"unknown reference kind {kind!r}; known: {', '.join(KINDS)}")
        for name, v in (("amplitude_rad", amplitude_rad), ("freq_rad_s", freq_rad_s), ("offset_rad", offset_rad)):
            if not math.isfinite(v):
                raise ValueError(f"{name} = {v!r} is not finite")
        if abs(amplitude_rad) + abs(offset_rad) > self.r_max:
            raise ValueError(f"|amplitude| + |offset| = {abs(amplitude_rad) + abs(offset_rad)} rad exceeds ref_max_rad {self.r_max}")
        if kind == "sine" and abs(freq_rad_s) > self.pf.w:
            # the designed range of x1d' .. x1d''' (docs/ranges.md) is r_max w_f^n: a sine beyond the
            # prefilter's bandwidth would be a reference the prefilter itself never hands on
            raise ValueError(f"sine freq_rad_s {freq_rad_s} exceeds ref_prefilter_rad_s {self.pf.w}")
        self.kind = KINDS[kind]
        self.amp = amplitude_rad
        self.w = freq_rad_s
        self.phase = phase_rad
        self.t0_us = int(t0_us)
        self.offset = offset_rad
        self.f0 = f0_hz
        self.f1 = f1_hz
        self.dur = max(duration_s, 1e-3)
        self.primed = False

    def select(self, kind: int) -> None:
        """Switch to REF_TERRAIN or REF_HOLD (offset 0: boom level) in the tick, bumpless: the prefilter
        goes on from where the reference is (from the sine's own value and derivatives if it was not in
        use) and terrain following starts its low-pass there, moving to the ground slope at its rate."""
        pf = self.pf
        if self.kind == REF_SINE:
            pf.x = self.r0
            pf.v = self.r1
            pf.a = self.r2
        self.kind = kind
        self.offset = 0.0
        self.amp = 0.0
        self.slope_lpf = pf.x

    def reset_to(self, beta: float, ground_slope: float) -> None:
        """Start the prefilter and terrain low-pass from the current state (no jump at arming)."""
        self.pf.reset(beta)
        self.slope_lpf = ground_slope
        self.primed = True

    def update(self, now_us: int, beta: float, ground_slope: float, tips_ok: bool) -> None:
        """One reference step."""
        if not self.primed:
            self.reset_to(beta, ground_slope)
        k = self.kind
        if k == REF_SINE:
            t = sdiff_us(now_us, self.t0_us) * 1e-6  # modular uint32 clock
            w = self.w
            a = self.amp
            ph = w * t + self.phase
            s = math.sin(ph)
            c = math.cos(ph)
            self.r0 = self.offset + a * s
            self.r1 = a * w * c
            self.r2 = -a * w * w * s
            self.r3 = -a * w * w * w * c
            return
        if k == REF_STEP:
            r = self.offset + self.amp
        elif k == REF_CHIRP:
            t = sdiff_us(now_us, self.t0_us) * 1e-6  # modular uint32 clock
            if t < 0.0:
                t = 0.0
            tt = t if t < self.dur else self.dur
            ph = 2.0 * math.pi * (self.f0 * tt + 0.5 * (self.f1 - self.f0) * tt * tt / self.dur)
            r = self.offset + self.amp * math.sin(ph)
        elif k == REF_TERRAIN:
            if tips_ok:  # hold the last estimate when a tip is lost (can_and_safety 4.5)
                self.slope_lpf += self.lpf_a * (ground_slope - self.slope_lpf)
            r = self.slope_lpf + self.offset
        else:
            r = self.offset
        rm = self.r_max
        r = -rm if r < -rm else (rm if r > rm else r)
        pf = self.pf
        pf.step(r)
        self.r0 = pf.x
        self.r1 = pf.v
        self.r2 = pf.a
        self.r3 = pf.j

    def round32(self) -> None:
        self.pf.round32()
        self.slope_lpf = f32(self.slope_lpf)
