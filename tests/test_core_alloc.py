"""Allocation-free tick (style.md 8.2): no retained growth from 1 000 to 10 000 ticks (tracemalloc filtered
to the project's files) and no GC-tracked container (list, dict, tuple, set, bound method) created in the
tick; tracemalloc peak per tick is small enough that no bytes/array buffer can hide in it."""

import gc
import os
import threading
import tracemalloc

import pytest
from core_plant1dof import Plant1

from firmware.core import Core

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def stream(n):
    """A recorded closed-loop input stream from the eq. 14 test plant (recorded outside the timing)."""
    core = Core({}, "nrcdc")
    core.set_reference("sine", amplitude_rad=0.05, freq_rad_s=1.0)
    pl = Plant1()
    rec = []
    u = 0.0
    for k in range(1, n + 1):
        now = k * 1000
        pl.step(u)
        pl.feed(core.inputs, now, u)
        i = core.inputs
        rec.append((i.stroke_m.value, i.p_a_pa.value, i.p_b_pa.value, i.tip_left_m.value, i.tip_right_m.value,
                    i.imu_roll_rad.value, i.imu_rate_rad_s.value, i.valve_spool.value))
        u = core.tick(now).u_v
        if k == 5:
            core.waive_test_stroke()  # open loop
            core.arm()
    return rec


REC = None


def prepared(law):
    global REC
    if REC is None:
        REC = stream(600)
    # the recorded stream (NRCDC's run) does not answer this law's commands: the motion monitors, evaluated
    # every tick all the same, set where they cannot fire (as host_tools/dev/perf_core.py)
    c = Core({"mon_spool_tol": 2.0, "mon_stuck_swing": 1.0, "mon_dir_min": 1.0, "track_err_max_rad": 1.0}, law,
             safety_limits=False)
    c.set_reference("sine", amplitude_rad=0.05, freq_rad_s=1.0)
    return c


def play(c, k0, n):
    inp = c.inputs
    s = (inp.stroke_m, inp.p_a_pa, inp.p_b_pa, inp.tip_left_m, inp.tip_right_m, inp.imu_roll_rad,
         inp.imu_rate_rad_s, inp.valve_spool)
    m = len(REC)
    for k in range(k0, k0 + n):
        now = k * 1000
        r = REC[k % m]
        for j in range(8):
            s[j].update(r[j], now)
        c.tick(now)
        if k == 5:
            c.waive_test_stroke()  # open loop
            c.arm()


def project_bytes(snap):
    f = [tracemalloc.Filter(True, os.path.join(ROOT, "firmware", "*"))]
    return sum(st.size for st in snap.filter_traces(f).statistics("filename"))


@pytest.mark.parametrize("law", ["nrcdc", "flc", "rfc", "vfpi"])
def test_retained_memory_does_not_scale(law):
    c = prepared(law)
    play(c, 1, 500)
    assert c.mode.name == "ACTIVE"
    growth = []
    for n in (1000, 10000):
        gc.collect()
        tracemalloc.start(1)   # the filter and the statistics read the newest frame only; 5 frames cost 3x
        s0 = tracemalloc.take_snapshot()
        play(c, 600, n)
        s1 = tracemalloc.take_snapshot()
        tracemalloc.stop()
        growth.append(project_bytes(s1) - project_bytes(s0))
    assert growth[1] <= max(512, 2 * growth[0]), growth  # no per-tick retention (10x ticks, not 10x bytes)
    assert growth[1] < 2048


@pytest.mark.parametrize("law", ["nrcdc", "flc", "rfc", "vfpi"])
def test_no_container_created_in_tick(law):
    """With gen-0 count at 1 and threshold 1, allocating any GC-tracked object starts a collection.

    A collection runs in the thread whose allocation triggered it, so only this thread's are counted: under
    pytest-xdist the worker's channel thread unpickles queued test items at any moment (CI saw one)."""
    c = prepared(law)
    play(c, 1, 500)
    inp = c.inputs
    starts = []
    me = threading.get_ident()

    def cb(phase, info):
        if phase == "start" and threading.get_ident() == me:
            starts.append(info["generation"])
    r = REC[0]
    samples = (inp.stroke_m, inp.p_a_pa, inp.p_b_pa, inp.tip_left_m, inp.tip_right_m, inp.imu_roll_rad,
               inp.imu_rate_rad_s, inp.valve_spool)
    old = gc.get_threshold()
    gc.callbacks.append(cb)
    try:
        for k in range(600, 800):
            for j in range(8):
                samples[j].update(r[j] + 1e-7 * (k % 5), k * 1000)
            gc.collect(0)  # the youngest generation only: fast, and leaves its count at 0
            keep = [k]  # gen-0 count is now 1 (this list)
            gc.set_threshold(1)
            starts.clear()
            c.tick(k * 1000)
            gc.set_threshold(*old)
            assert not starts, f"tick {k} allocated a GC-tracked object"
            del keep
    finally:
        gc.set_threshold(*old)
        gc.callbacks.remove(cb)


def test_probe_detects_a_list():
    """The probe above really fires on a container allocation."""
    starts = []

    def cb(phase, info):
        if phase == "start":
            starts.append(1)
    old = gc.get_threshold()
    gc.callbacks.append(cb)
    try:
        gc.collect()
        keep = [0]
        gc.set_threshold(1)
        x = [1, 2]
        gc.set_threshold(*old)
    finally:
        gc.set_threshold(*old)
        gc.callbacks.remove(cb)
    assert starts and x and keep


def test_peak_per_tick_small():
    c = prepared("nrcdc")
    play(c, 1, 500)
    peaks = []
    tracemalloc.start()
    for k in range(600, 900):
        tracemalloc.reset_peak()
        base = tracemalloc.get_traced_memory()[0]
        play(c, k, 1)
        peaks.append(tracemalloc.get_traced_memory()[1] - base)
    tracemalloc.stop()
    peaks.sort()
    assert peaks[len(peaks) // 2] < 400, peaks[-5:]
