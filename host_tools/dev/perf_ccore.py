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
from host_tools.dev.perf_core import _stream

_NAMES = ("stroke_m", "p_a_pa", "p_b_pa", "tip_left_m", "tip_right_m", "imu_roll_rad", "imu_rate_rad_s",
          "valve_spool")


def _armed(law: str, rec) -> CCore:
    # as perf_core._core: the stream does not answer the commands, so the motion monitors (evaluated every
    # tick all the same) are set where they cannot fire
    c = CCore({"mon_spool_tol": 0.8, "mon_stuck_swing": 0.5, "mon_dir_min": 0.8, "track_err_max_rad": 0.2}, law)
    c.waive_test_stroke()  # nor a test stroke (perf_core._core)
    c.set_reference("sine", amplitude_rad=0.05, freq_rad_s=1.0)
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


# the synthetic stream does not follow the commands: within the monitors' safety limits (the C core has no
# safety_limits=False) the motion monitor trips after about 5 s, so the ticks are timed in runs of this many
# ACTIVE ticks, each on a freshly armed core
CHUNK = 4000


def measure_c_tick(law: str = "nrcdc", n: int = 20_000) -> dict[str, float]:
    """Tick time in us (median, p99, max) of ob_core_tick alone, timed in C."""
    rec = _stream(CHUNK + 20)
    times: list[int] = []
    for _ in range(max(1, n // CHUNK)):
        c = _armed(law, rec)
        arr = (CInputs * CHUNK)()
        base = c.inputs.stroke_m.count
        for k in range(CHUNK):
            now = (k + 21) * 1000
            for j, name in enumerate(_NAMES):
                smp = getattr(arr[k], name)
                smp.value = rec[k + 20][j]
                smp.t_us = now
                smp.status = 1
                smp.count = base + k + 1
        ns = (ctypes.c_uint32 * CHUNK)()
        c._lib.ob_b_tick_times(c._ptr, arr, CHUNK, 21 * 1000, ns)
        if c.mode.name not in ("ACTIVE", "DEGRADED"):
            raise RuntimeError(f"C core left ACTIVE during the bench: {c.mode.name}")
        times += list(ns)
    return _pct(times)


def measure_binding_tick(law: str = "nrcdc", n: int = 10_000) -> dict[str, float]:
    """Tick time in us of CCore.tick (the SIL's path: Python records in, C tick, records out)."""
    rec = _stream(CHUNK + 20)
    times: list[int] = []
    pc = time.perf_counter_ns
    for _ in range(max(1, n // CHUNK)):
        c = _armed(law, rec)
        s = tuple(getattr(c.inputs, nm) for nm in _NAMES)
        was = gc.isenabled()
        gc.disable()
        try:
            for k in range(CHUNK):
                now = (k + 21) * 1000
                r = rec[k + 20]
                for j in range(8):
                    s[j].update(r[j], now)
                t0 = pc()
                c.tick(now)
                times.append(pc() - t0)
        finally:
            if was:
                gc.enable()
        if c.mode.name not in ("ACTIVE", "DEGRADED"):
            raise RuntimeError(f"C core left ACTIVE during the binding bench: {c.mode.name}")
    return _pct(times)


if __name__ == "__main__":
    for law in ("nrcdc", "flc", "rfc", "vfpi"):
        print(law, "C loop", measure_c_tick(law), "binding", measure_binding_tick(law))
