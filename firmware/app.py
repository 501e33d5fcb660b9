"""The controller application: a HAL and the core on a 1 ms tick.

The HAL is injected (anything with ``poll(now_us)`` and ``send(command, telemetry, now_us)``), so this
module imports no driver and no hardware package; ``hal.boomctl`` builds the real one. Two ways to run:

- lockstep: the SIL runner calls ``step(now_us)`` with simulated time;
- real time: ``run_realtime`` keeps absolute deadlines on a monotonic clock (injected, so tests can fake
  it), counts overruns and jitter, and tells the supervisor how many periods each late tick missed.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from firmware.records import TICK_US

LATE_REPORT_US = 50  # a tick at least this late is reported to the supervisor (note_lateness; late_tick_us >= 50)


class LoopStats:
    """Real-time loop figures (us); ``late_us`` is a fixed histogram (no growth in the loop)."""

    __slots__ = ("ticks", "overruns", "missed_periods", "max_late_us", "late_hist", "max_work_us", "exceptions",
                 "hook_errors", "last_error", "kicks", "cpu_us")

    BINS_US = (10, 50, 100, 200, 500, 1000, 2000, 5000, 10**9)

    def __init__(self) -> None:
        self.ticks = 0
        self.overruns = 0  # ticks that started one period or more late
        self.missed_periods = 0  # whole periods skipped by those ticks (lateness // period)
        self.max_late_us = 0
        self.late_hist = [0] * len(self.BINS_US)
        self.max_work_us = 0
        self.exceptions = 0  # ticks in which the HAL or the core raised (each latches SAFE)
        self.hook_errors = 0  # on_tick hook failures (logging, monitor): counted, the loop goes on
        self.last_error = ""
        self.kicks = 0  # watchdog services
        # the process's CPU time over the loop (time.process_time_ns): with ticks, the CPU its tick needs, which
        # tells a host that did not give the loop the CPU from a loop whose own work did not fit its period
        self.cpu_us = 0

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
        return {"ticks": self.ticks, "overruns": self.overruns, "missed_periods": self.missed_periods,
                "max_late_us": self.max_late_us,
                "max_work_us": self.max_work_us, "late_p50_le_us": self.percentile_us(0.5),
                "late_p99_le_us": self.percentile_us(0.99),
                "late_hist_us": dict(zip([str(b) for b in self.BINS_US], self.late_hist)),
                "exceptions": self.exceptions, "hook_errors": self.hook_errors, "last_error": self.last_error,
                "watchdog_kicks": self.kicks, "cpu_us": self.cpu_us}


class NullWatchdog:
    """No hardware watchdog (bench, SIL without the model): kick() does nothing."""

    def kick(self) -> None:
        pass


class App:
    """One HAL, one core. ``step`` is the whole tick: poll inputs, run the core, send outputs."""

    PERIOD_US = TICK_US

    def __init__(self, hal, core, on_tick: Callable[[int], None] | None = None, watchdog=None,
                 nonce_seed: int | None = None) -> None:
        self.hal = hal
        self.core = core
        # the operator nonce's seed, taken once at start-up (firmware/nonce.py): os.urandom in boomctl, the
        # run's seed in the SIL; recorded in the seam log so a replay draws the same nonces
        self.nonce_seed = None if nonce_seed is None else int(nonce_seed) & 0xFFFFFFFF
        if self.nonce_seed is not None and hasattr(core, "seed_nonce"):
            core.seed_nonce(self.nonce_seed)
        # anything with kick(): hal.watchdog.LinuxWatchdog (/dev/watchdog), NullWatchdog, the SIL's model.
        # Kicked at the end of a tick only when that tick ran clean and on time and the core allows it
        # (Core.watchdog_ok: STANDBY/ACTIVE/DEGRADED with no critical monitor red), so SAFE, an overrun
        # or an exception stops the service and the external watchdog cuts the valve power.
        self.watchdog = watchdog
        self.late_periods = 0  # periods the current tick started late (set by run_realtime)
        self.on_tick = on_tick  # off-tick hook (logging ring drain), called after the outputs went out
        self.ops: Any = core  # where operator-level calls go (note_overrun): the core, or a seam-log writer
        self.stats = LoopStats()

    def step(self, now_us: int) -> None:
        """One tick. An exception from the HAL or the core does not end the loop: the core latches SAFE
        (TICK_EXCEPTION) with a neutral, disabled command, which still goes out, and logging goes on."""
        clean = True
        try:
            self.hal.poll(now_us)
            self.core.tick(now_us)
        except Exception as exc:  # noqa: BLE001 - any escape from the tick must end in the safe state
            self._failed(exc, now_us)
            clean = False
        try:
            self.hal.send(self.core.command, self.core.telemetry, now_us)
        except Exception as exc:  # noqa: BLE001 - the valve's own command timeout is the layer behind this
            self._failed(exc, now_us)
            clean = False
        wd = self.watchdog
        if wd is not None:
            if clean and self.late_periods == 0 and self.core.watchdog_ok():
                wd.kick()
                self.stats.kicks += 1
        self.late_periods = 0
        if self.on_tick is not None:
            try:
                self.on_tick(now_us)
            except Exception as exc:  # noqa: BLE001 - a logging/monitor hook must not stop the loop
                self.stats.hook_errors += 1
                self.stats.last_error = f"on_tick: {type(exc).__name__}: {exc}"

    def _failed(self, exc: Exception, now_us: int) -> None:
        self.core.note_exception(now_us)
        self.stats.exceptions += 1
        self.stats.last_error = f"{type(exc).__name__}: {exc}"

    def run_realtime(self, duration_s: float | None = None, clock_ns: Callable[[], int] = time.monotonic_ns,
                     sleep: Callable[[float], None] = time.sleep, should_stop: Callable[[], bool] = lambda: False,
                     spin_us: int = 200) -> LoopStats:
        """Absolute-deadline loop (``t_next += period``); sleep, then spin the last ``spin_us``.

        A tick that starts late by ``missed`` whole periods (lateness // period, so a 3 ms stall is 3, a
        500 ms stall 500) counts as one overrun and reports ``missed`` to the supervisor
        (``ops.note_overrun(missed)``) before that tick runs, so the late tick itself trips SAFE when
        ``missed >= overrun_max_cycles``. Missed deadlines are not made up: the schedule skips ahead so the
        loop never bursts.
        """
        period_ns = self.PERIOD_US * 1000
        cpu0 = time.process_time_ns()
        t0 = clock_ns()
        t_next = t0
        end = None if duration_s is None else t0 + int(duration_s * 1e9)
        note = getattr(self.ops, "note_overrun", None)
        # late ticks (sustained lateness is a fault of its own: Supervisor.note_lateness), through ops so a
        # seam log records them
        lateness = getattr(self.ops, "note_lateness", None)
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
            late_ns = start - t_next
            missed = late_ns // period_ns
            if missed > 0:
                self.stats.overruns += 1
                self.stats.missed_periods += missed
                if note is not None:
                    note(missed)
                self.late_periods = missed
                t_next += missed * period_ns  # skip the missed slots
            if lateness is not None and late_ns >= LATE_REPORT_US * 1000:
                lateness(late_ns // 1000)
            self.step((start - t0) // 1000)
            self.stats.note(late_ns // 1000, (clock_ns() - start) // 1000)
            t_next += period_ns
        self.stats.cpu_us += (time.process_time_ns() - cpu0) // 1000
        return self.stats
