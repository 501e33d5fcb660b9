"""The plant process must not grow: `boom-sim serve` runs until SIGINT, so every piece of per-step state
(excitation profile, sensor truth histories, emulator buffers) has to be bounded. Not timed: memory only."""

from __future__ import annotations

import gc
import os
import sys
import tracemalloc

import pytest

from hal.bus import open_bus
from sim_target.excitation import _CHUNK, _KEEP, make_excitation
from sim_target.lockstep import PlantSide
from sim_target.params import load_plant
from sim_target.plant import Plant
from sim_target.scenarios import SCENARIOS
from sim_target.sensors import SensorSuite

PROJECT = [tracemalloc.Filter(True, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                                                 d, "*")) for d in ("sim_target", "hal", "firmware")]


def _project_bytes(snap: tracemalloc.Snapshot) -> int:
    return sum(s.size for s in snap.filter_traces(PROJECT).statistics("filename"))


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["field"])  # both excitations share the chunk window (Excitation)
def test_excitation_and_sensor_history_do_not_grow(scenario):
    """Excitation + sensor models driven along the plant's time index (no RK4: the state is what matters)."""
    ps = load_plant(scenario)
    exc = make_excitation(scenario, seed=1, half_span_m=ps.truth["half_span_m"])
    plant = Plant(ps.truth, exc, seed=1)
    sensors = SensorSuite(plant, ps.truth, seed=1)
    # Tracing starts at step 19 000 (it costs 10x the steps): before the oldest piece of state alive at the
    # first snapshot was allocated (the chunk from 20 000 on, computed at step 19 999; the sensor histories'
    # 4 s), so both snapshots see the whole live set, as with tracing from step 1. What is older is in
    # neither snapshot, except what was freed in between: invisible now, so the growth can only read higher.
    start = 19_000
    assert start < 40_000 - (_KEEP - 1) * _CHUNK - 1 and start < 40_000 - 5_000
    try:
        snaps = {}
        for k in range(1, 80_001):
            if k == start:
                tracemalloc.start(1)
            plant.k = k
            exc.at_index(k + 1)
            sensors.measure_all(k * 1000)
            if k in (40_000, 80_000):
                gc.collect()
                snaps[k] = _project_bytes(tracemalloc.take_snapshot())
    finally:
        tracemalloc.stop()
    assert exc.retained <= _KEEP * _CHUNK
    assert max(len(m._hist) for m in sensors.models().values()) <= 4097
    growth = snaps[80_000] - snaps[40_000]  # the old leak: ~9 MB here
    assert growth < 64_000, f"project memory grew {growth} B over 40 000 steps ({snaps})"


@pytest.mark.slow
def test_plant_side_retained_memory_is_flat():
    """The whole serve half (plant, sensors, emulators on a virtual bus, IMU to /dev/null), 20 000 vs
    110 000 steps (11 excitation chunks, past the 3-chunk window): the interpreter's allocated blocks must
    not grow by more than 1 per 9 steps (the unbounded excitation grew by ~7 blocks per step, 630 000 here;
    the bound per step is the one the 200 000-step run had, 20 000 over 180 000)."""
    bus = open_bus(f"interface=virtual,channel=memtest-{os.getpid()}")
    fd = os.open(os.devnull, os.O_WRONLY)
    try:
        side = PlantSide(bus, fd, SCENARIOS["lab"], 1, "nrcdc")
        blocks = {}
        for k in range(1, 110_001):
            side.step(k * 1000)
            if k in (20_000, 110_000):
                gc.collect()
                blocks[k] = sys.getallocatedblocks()
        assert side.plant.exc.retained <= _KEEP * _CHUNK
        growth = blocks[110_000] - blocks[20_000]
        assert growth < 10_000, f"allocated blocks grew by {growth} over 90 000 steps ({blocks})"
    finally:
        os.close(fd)
        bus.shutdown()


def test_excitation_window_is_bit_identical_and_rewinds():
    """The bounded window gives exactly the values of an unbounded (prefetched) profile, also when read
    behind the window (recomputed chunk-aligned)."""
    a = make_excitation("field", seed=3)
    b = make_excitation("field", seed=3)
    b.prefetch(45_000)
    for k in (0, 9_999, 10_000, 44_999):
        assert a.at_index(k) == b.at_index(k)
    assert a.retained <= _KEEP * _CHUNK and b.retained == 50_000
    assert a.at_index(5) == b.at_index(5)  # behind the window: recomputed
    assert a.ground_left_m(19.9995) == b.ground_left_m(19.9995)  # lerp across a chunk edge
    assert a.roll_rad(29.9996) == b.roll_rad(29.9996)
    assert a.roll_max_rad(60.0) == make_excitation("field", seed=3).roll_max_rad(60.0)
