"""Bench of the controller core tick: measure_tick(law) and measure_tick_alloc(law).

The input stream is synthetic but closed-loop-like (0.05 sin t boom motion, noisy stroke/pressures/IMU,
20 Hz tips), precomputed before timing; each sample is written into core.inputs outside the timed region,
then tick() alone is timed with perf_counter_ns, GC disabled, after a warm-up.
python -m host_tools.dev.perf_core  prints both for every law.
"""

from __future__ import annotations

import gc
import math
import random
import time
import tracemalloc

from firmware.core import Core
from firmware.laws import LAW_NAMES


def _stream(n: int, seed: int = 1) -> list[tuple[float, ...]]:
    rng = random.Random(seed)
    out = []
    for k in range(n):
        t = k * 1e-3
        beta = 0.05 * math.sin(t)
        th = 0.01 * math.sin(3.0 * t)
        zeta = beta - th
        stroke = 0.09 + 0.54 * zeta + rng.uniform(-2.5e-6, 2.5e-6)
        pa = 3.5e6 + 4e5 * math.sin(t + 0.3) + rng.gauss(0, 2e4)
        pb = 5.0e6 - 3e5 * math.sin(t + 0.3) + rng.gauss(0, 2e4)
        tl = 1.2 - 14.0 * math.sin(beta) + rng.gauss(0, 1e-3)
        tr = 1.2 + 14.0 * math.sin(beta) + rng.gauss(0, 1e-3)
        roll = th + rng.gauss(0, 4e-4)
        rate = 0.03 * math.cos(3.0 * t) + rng.gauss(0, 5e-4)
        out.append((stroke, pa, pb, tl, tr, roll, rate, 0.1 * math.sin(t)))
    return out


def _core(law: str) -> tuple[Core, tuple]:
    # the synthetic stream does not answer the commands, so the motion monitors (evaluated every tick all
    # the same) are set where they cannot fire: a spool residual is at most 2, an opening at most 1
    c = Core({"mon_spool_tol": 2.0, "mon_stuck_swing": 1.0, "mon_dir_min": 1.0, "track_err_max_rad": 1.0}, law,
             safety_limits=False)
    c.waive_test_stroke()  # the stream does not answer a test stroke either: ARM goes straight to ACTIVE
    c.set_reference("sine", amplitude_rad=0.05, freq_rad_s=1.0)
    c.waive_test_stroke()  # open loop: the synthetic stream answers no test stroke; the bench times ACTIVE
    i = c.inputs
    s = (i.stroke_m, i.p_a_pa, i.p_b_pa, i.tip_left_m, i.tip_right_m, i.imu_roll_rad, i.imu_rate_rad_s,
         i.valve_spool)
    return c, s


def measure_tick(law: str = "nrcdc", n: int = 10_000, warmup: int = 1_000) -> dict[str, float]:
    """Tick time in us: median, p99, max over n ticks (full tick: supervisor ... telemetry)."""
    rec = _stream(n + warmup)
    c, s = _core(law)
    times = [0] * n
    pc = time.perf_counter_ns
    gc.collect()
    was = gc.isenabled()
    gc.disable()
    try:
        for k in range(n + warmup):
            now = (k + 1) * 1000
            r = rec[k]
            for j in range(8):
                s[j].update(r[j], now)
            if k % 5:  # IMU at 200 Hz, tips at 20 Hz: leave those samples as they are
                s[5].t_us = s[6].t_us = now - 1000 * (k % 5)
            t0 = pc()
            c.tick(now)
            t1 = pc()
            if k == 10:
                if not c.arm():
                    raise RuntimeError(c.arm_reason())
            if k >= warmup:
                times[k - warmup] = t1 - t0
    finally:
        if was:
            gc.enable()
    if c.mode.name not in ("ACTIVE", "DEGRADED"):
        raise RuntimeError(f"core left ACTIVE during the bench: {c.mode.name} faults {c.telemetry.faults:#x}")
    times.sort()
    return {"median": times[n // 2] / 1000.0, "p99": times[int(n * 0.99)] / 1000.0, "max": times[-1] / 1000.0}


def measure_tick_alloc(law: str = "nrcdc", n: int = 2_000, warmup: int = 500) -> int:
    """tracemalloc peak above the current traced memory, per tick, median over n ticks (bytes)."""
    rec = _stream(n + warmup)
    c, s = _core(law)
    peaks = [0] * n
    for k in range(warmup):
        now = (k + 1) * 1000
        for j in range(8):
            s[j].update(rec[k][j], now)
        c.tick(now)
        if k == 10:
            c.arm()
    gc.collect()
    tracemalloc.start()
    try:
        for k in range(warmup, warmup + n):
            now = (k + 1) * 1000
            r = rec[k]
            for j in range(8):
                s[j].update(r[j], now)
            tracemalloc.reset_peak()
            base = tracemalloc.get_traced_memory()[0]
            c.tick(now)
            peaks[k - warmup] = tracemalloc.get_traced_memory()[1] - base
    finally:
        tracemalloc.stop()
    peaks.sort()
    return int(peaks[n // 2])


def main() -> None:
    for law in LAW_NAMES:
        t = measure_tick(law)
        a = measure_tick_alloc(law)
        print(f"{law:6s} tick median {t['median']:.2f} us  p99 {t['p99']:.2f} us  max {t['max']:.1f} us  "
              f"alloc/tick {a} B", flush=True)


if __name__ == "__main__":
    main()
