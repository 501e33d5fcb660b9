"""Bench of the C core: the raw tick in a C loop, the tick through the ctypes binding, the M4 figures.

The input stream is bench_core's (closed-loop-like, noisy), prepared before timing. ``measure_c_tick``
times each ``ob_core_tick`` with CLOCK_MONOTONIC inside C (firmware/c/ob_binding.c ob_b_tick_times);
``measure_binding_tick`` times ``CCore.tick`` (copy in, C tick, copy out) with perf_counter_ns.
"""

from __future__ import annotations

import ctypes
import gc
import time

from firmware.ccore import CCore, CInputs
from firmware.core import Core
from host_tools.dev.perf_core import _stream

_NAMES = ("stroke_m", "p_a_pa", "p_b_pa", "tip_left_m", "tip_right_m", "imu_roll_rad", "imu_rate_rad_s",
          "valve_spool")


# as perf_core._core, but within the safety limits (params.SAFETY_LIMITS: the C core enforces them): the
# motion monitors (evaluated every tick all the same) where the stream's joint cannot reach them (its rate
# stays under 0.1 rad/s)
_PARAMS = {"mon_spool_tol": 0.8, "mon_stuck_swing": 0.5, "mon_dir_min": 0.8, "mon_dir_rate_tol_rad_s": 0.2,
           "track_err_max_rad": 0.2}


def _answered(law: str, n: int) -> list[tuple[float, ...]]:
    """perf_core's stream with the valve's spool echo answering the commands: the spool the supervisor's
    model expects (its residual check, SPOOL), from a twin Python core run on the same stream (one design).
    The fixed 0.1 sin t echo the law's growing command leaves behind tripped SPOOL after about 5 s."""
    rec = _stream(n)
    c = Core(_PARAMS, law, float32=True)
    c.set_reference("sine", amplitude_rad=0.05, freq_rad_s=1.0)
    c.waive_test_stroke()
    s = tuple(getattr(c.inputs, nm) for nm in _NAMES)
    out = []
    for k in range(n):
        now = (k + 1) * 1000
        r = rec[k][:7] + (c.sup.spool_model,)
        out.append(r)
        for j in range(8):
            s[j].update(r[j], now)
        c.tick(now)
        if k == 19:
            c.arm()
    return out


def _armed(law: str, rec) -> CCore:
    c = CCore(_PARAMS, law)
    c.set_reference("sine", amplitude_rad=0.05, freq_rad_s=1.0)
    c.waive_test_stroke()  # open loop: the stream answers no test stroke; the bench times ACTIVE
    i = c.inputs
    s = tuple(getattr(i, n) for n in _NAMES)
    for k in range(20):
        now = (k + 1) * 1000
        for j in range(8):
            s[j].update(rec[k][j], now)
        c.tick(now)
    if not c.arm():
        raise RuntimeError(c.arm_reason())
    return c


def _pct(times: list[int]) -> dict[str, float]:
    times.sort()
    n = len(times)
    return {"median": times[n // 2] / 1000.0, "p99": times[int(n * 0.99)] / 1000.0, "max": times[-1] / 1000.0}


def measure_c_tick(law: str = "nrcdc", n: int = 20_000) -> dict[str, float]:
    """Tick time in us (median, p99, max) of ob_core_tick alone, timed in C."""
    rec = _answered(law, n + 20)
    c = _armed(law, rec)
    arr = (CInputs * n)()
    base = c.inputs.stroke_m.count
    for k in range(n):
        now = (k + 21) * 1000
        for j, name in enumerate(_NAMES):
            smp = getattr(arr[k], name)
            smp.value = rec[k + 20][j]
            smp.t_us = now
            smp.status = 1
            smp.count = base + k + 1
    ns = (ctypes.c_uint32 * n)()
    c._lib.ob_b_tick_times(c._ptr, arr, n, 21 * 1000, ns)
    if c.mode.name not in ("ACTIVE", "DEGRADED"):
        raise RuntimeError(f"C core left ACTIVE during the bench: {c.mode.name}")
    return _pct(list(ns))


def measure_binding_tick(law: str = "nrcdc", n: int = 10_000) -> dict[str, float]:
    """Tick time in us of CCore.tick (the SIL's path: Python records in, C tick, records out)."""
    rec = _answered(law, n + 20)
    c = _armed(law, rec)
    s = tuple(getattr(c.inputs, nm) for nm in _NAMES)
    times = [0] * n
    pc = time.perf_counter_ns
    was = gc.isenabled()
    gc.disable()
    try:
        for k in range(n):
            now = (k + 21) * 1000
            r = rec[k + 20]
            for j in range(8):
                s[j].update(r[j], now)
            t0 = pc()
            c.tick(now)
            times[k] = pc() - t0
    finally:
        if was:
            gc.enable()
    if c.mode.name not in ("ACTIVE", "DEGRADED"):
        raise RuntimeError(f"C core left ACTIVE during the binding bench: {c.mode.name}")
    return _pct(times)


if __name__ == "__main__":
    for law in ("nrcdc", "flc", "rfc", "vfpi"):
        print(law, "C loop", measure_c_tick(law), "binding", measure_binding_tick(law))
