"""The controller application: a HAL and the core on a 1 ms tick.

The HAL is injected (anything with ``poll(now_us)`` and ``send(command, telemetry, now_us)``), so this
module imports no driver and no hardware package; ``hal.boomctl`` builds the real one. Two ways to run:

- lockstep: the SIL runner calls ``step(now_us)`` with simulated time;
- real time: ``run_realtime`` keeps absolute deadlines on a monotonic clock (injected, so tests can fake
  it), counts overruns and jitter, and tells the supervisor about overruns of more than two periods.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from firmware.records import TICK_US


class LoopStats:
    """Real-time loop figures (us); ``late_us`` is a fixed histogram (no growth in the loop)."""

    __slots__ = ("ticks", "overruns", "max_late_us", "late_hist", "max_work_us")

    BINS_US = (10, 50, 100, 200, 500, 1000, 2000, 5000, 10**9)

    def __init__(self) -> None:
        self.ticks = 0
        self.overruns = 0  # ticks that started more than one period late
        self.max_late_us = 0
        self.late_hist = [0] * len(self.BINS_US)
        self.max_work_us = 0

    def note(self, late_us: int, work_us: int) -> None:
        self.ticks += 1
        if late_us > self.max_late_us:
            self.max_late_us = late_us
        if work_us > self.max_work_us:
            self.max_work_us = work_us
        i = 0
        while late_us > self.BINS_US[i]:
            i += 1
        self.late_hist[i] += 1

    def percentile_us(self, q: float) -> int:
        """Upper bin edge below which a share ``q`` of the ticks started (coarse, from the histogram)."""
        target = q * max(1, self.ticks)
        acc = 0
        for edge, n in zip(self.BINS_US, self.late_hist):
            acc += n
            if acc >= target:
                return edge
        return self.BINS_US[-1]

    def as_dict(self) -> dict:
        return {"ticks": self.ticks, "overruns": self.overruns, "max_late_us": self.max_late_us,
                "max_work_us": self.max_work_us, "late_p50_le_us": self.percentile_us(0.5),
                "late_p99_le_us": self.percentile_us(0.99),
                "late_hist_us": dict(zip([str(b) for b in self.BINS_US], self.late_hist))}


class App:
    """One HAL, one core. ``step`` is the whole tick: poll inputs, run the core, send outputs."""

    PERIOD_US = TICK_US

    def __init__(self, hal, core, on_tick: Callable[[int], None] | None = None) -> None:
        self.hal = hal
        self.core = core
        self.on_tick = on_tick  # off-tick hook (logging ring drain), called after the outputs went out
        self.ops: Any = core  # where operator-level calls go (note_overrun): the core, or a seam-log writer
        self.stats = LoopStats()

    def step(self, now_us: int) -> None:
        self.hal.poll(now_us)
        self.core.tick(now_us)
        self.hal.send(self.core.command, self.core.telemetry, now_us)
        if self.on_tick is not None:
            self.on_tick(now_us)

    def run_realtime(self, duration_s: float | None = None, clock_ns: Callable[[], int] = time.monotonic_ns,
                     sleep: Callable[[float], None] = time.sleep, should_stop: Callable[[], bool] = lambda: False,
                     spin_us: int = 200) -> LoopStats:
        """Absolute-deadline loop (``t_next += period``); sleep, then spin the last ``spin_us``.

        A tick that starts more than one period late counts as an overrun; more than two periods late is
        reported to the supervisor (``core.note_overrun``), which treats it as a fault. Missed deadlines
        are not made up: the schedule skips ahead so the loop never bursts.
        """
        period_ns = self.PERIOD_US * 1000
        t0 = clock_ns()
        t_next = t0
        end = None if duration_s is None else t0 + int(duration_s * 1e9)
        while not should_stop():
            now = clock_ns()
            wait_ns = t_next - now
            if wait_ns > spin_us * 1000:
                sleep((wait_ns - spin_us * 1000) / 1e9)
            while clock_ns() < t_next:
                pass
            start = clock_ns()
            if end is not None and start >= end:
                break
            late_us = (start - t_next) // 1000
            if late_us > self.PERIOD_US:
                self.stats.overruns += 1
                if late_us > 2 * self.PERIOD_US and hasattr(self.ops, "note_overrun"):
                    self.ops.note_overrun()
                t_next += ((start - t_next) // period_ns) * period_ns  # skip the missed slots
            self.step((start - t0) // 1000)
            self.stats.note(late_us, (clock_ns() - start) // 1000)
            t_next += period_ns
        return self.stats
