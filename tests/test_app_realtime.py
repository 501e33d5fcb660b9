"""App.run_realtime on an injected clock: missed periods counted from the lateness (a 3, 50 or 500 ms
stall, three 3 ms stalls 10 ms apart -> SAFE, one late period -> stays ACTIVE), and an exception in the
tick caught by App.step (SAFE with TICK_EXCEPTION, neutral/disabled command still sent, logging on).

The HAL here is a small stand-in that writes fresh, plausible samples into the core's inputs (the loop
logic is under test; the fault matrix runs the same stalls through the real drivers and the plant)."""

from __future__ import annotations

import pytest

from firmware.app import App
from firmware.core import Core
from firmware.params import defaults
from firmware.records import Fault, Mode
from sim_target.lockstep import SimClock


class FeedHal:
    """Fresh samples every poll; records every command sent; ``raise_at_us`` makes poll raise."""

    def __init__(self, inputs) -> None:
        self.inp = inputs
        self.sent: list[tuple[int, float, bool]] = []
        self.raise_from_us = None
        self.raise_to_us = None

    def poll(self, now_us: int) -> None:
        if self.raise_from_us is not None and self.raise_from_us <= now_us < self.raise_to_us:
            raise RuntimeError("injected")
        dz = 1e-6 * ((now_us // 1000) % 7)
        for name, v in (("stroke_m", 0.09 + dz), ("p_a_pa", 3.5e6 + dz), ("p_b_pa", 5.0e6 + dz),
                        ("tip_left_m", 0.8 + dz), ("tip_right_m", 0.8 + dz), ("imu_roll_rad", dz),
                        ("imu_rate_rad_s", dz), ("valve_spool", 0.0)):
            getattr(self.inp, name).update(v, now_us)

    def send(self, command, telemetry, now_us: int) -> None:
        self.sent.append((now_us, command.u_v, command.enable))


def make_app():
    core = Core(defaults(), "nrcdc")
    core.set_reference("hold")
    hal = FeedHal(core.inputs)
    ticks: list[int] = []

    def on_tick(now_us: int) -> None:
        ticks.append(now_us)
        if now_us == 30_000:
            core.waive_test_stroke()  # open loop: no plant answers a test stroke
            assert core.arm(), core.arm_reason()

    app = App(hal, core, on_tick=on_tick)
    return app, core, hal, ticks


def run(app, clock, seconds=0.2):
    return app.run_realtime(seconds, clock_ns=clock, sleep=clock.sleep, spin_us=0)


@pytest.mark.parametrize("stalls", [[(100_000, 3000)], [(100_000, 50_000)], [(100_000, 500_000)],
                                    [(100_000, 3000), (110_000, 3000), (120_000, 3000)]],
                         ids=["3ms", "50ms", "500ms", "3x3ms_10ms_apart"])
def test_a_stall_is_counted_in_missed_periods_and_goes_safe_in_the_late_tick(stalls):
    app, core, hal, ticks = make_app()
    clock = SimClock()
    for t_us, stall_us in stalls:
        clock.stall_at(t_us, stall_us)
    seconds = 0.2 + sum(s for _, s in stalls) / 1e6
    stats = run(app, clock, seconds)
    t0, s0 = stalls[0]
    late_tick = t0 + s0
    assert late_tick in ticks and t0 + 1000 not in ticks  # the skipped slots are not made up
    assert stats.missed_periods == sum(s // 1000 for _, s in stalls)
    assert core.mode == Mode.SAFE and core.sup.latched & Fault.OVERRUN
    assert core.sup.trip_us == late_tick  # SAFE in the late tick itself
    sent = {t: (u, en) for t, u, en in hal.sent}
    assert sent[late_tick] == (0.0, False)


def test_one_late_period_and_scattered_ones_are_benign():
    app, core, hal, ticks = make_app()
    clock = SimClock()
    for t in (100_000, 300_000, 500_000):
        clock.stall_at(t, 1000)
    stats = run(app, clock, 0.7)
    assert stats.overruns == 3 and stats.missed_periods == 3
    assert core.mode == Mode.ACTIVE


def test_an_exception_in_the_tick_latches_safe_sends_neutral_and_keeps_logging():
    app, core, hal, ticks = make_app()
    hal.raise_from_us, hal.raise_to_us = 100_000, 105_000
    clock = SimClock()
    stats = run(app, clock, 0.5)
    assert stats.exceptions == 5 and "RuntimeError: injected" in stats.last_error
    assert core.mode == Mode.SAFE and core.sup.latched & Fault.TICK_EXCEPTION
    assert core.sup.trip_us == 100_000
    assert all(u == 0.0 and not en for t, u, en in hal.sent if t >= 100_000)
    assert ticks[-1] == 499_000 and len(ticks) == 500  # the loop and the on_tick hook went on
    # red for EXC_HOLD_TICKS after the last exception, then a reset is accepted: the test stroke runs
    assert core.reset() and core.mode == Mode.TEST


def test_an_exception_in_the_core_is_caught_too():
    app, core, hal, ticks = make_app()
    clock = SimClock()

    class BrokenLaw:  # a bug in the law: every update divides by zero
        def __init__(self, law):
            self._law = law

        def update(self, *a):
            raise ZeroDivisionError("float division by zero")

        def __getattr__(self, name):
            return getattr(self._law, name)

    def on_tick(now_us, orig=app.on_tick):
        orig(now_us)
        if now_us == 60_000:
            core.law = BrokenLaw(core.law)
    app.on_tick = on_tick
    run(app, clock, 0.1)
    assert core.mode == Mode.SAFE and core.sup.latched & Fault.TICK_EXCEPTION
    assert not core.reset()  # TICK_EXCEPTION stays red for EXC_HOLD_TICKS after the last one
    assert hal.sent[-1][1:] == (0.0, False) and app.stats.hook_errors == 0
    assert app.stats.exceptions == 1 and "ZeroDivisionError" in app.stats.last_error


class CountingWatchdog:
    def __init__(self):
        self.kicks: list[int] = []
        self.now = 0

    def kick(self):
        self.kicks.append(self.now)


def make_wd_app():
    app, core, hal, ticks = make_app()
    wd = CountingWatchdog()
    app.watchdog = wd
    orig_poll = hal.poll

    def poll(now_us):
        wd.now = now_us
        orig_poll(now_us)
    hal.poll = poll
    return app, core, hal, wd


def test_the_watchdog_is_kicked_every_clean_tick_and_stops_on_an_overrun_and_on_safe():
    app, core, hal, wd = make_wd_app()
    clock = SimClock()
    clock.stall_at(100_000, 1000)  # one late period: benign, but that tick is not serviced
    clock.stall_at(200_000, 3000)  # a 3 ms stall: SAFE
    run(app, clock, 0.3)
    kicks = set(wd.kicks)
    assert {0, 29_000, 50_000} <= kicks  # STANDBY (fresh inputs from the first tick) and ACTIVE: every tick
    assert 101_000 not in kicks and 102_000 in kicks  # the late tick skipped, the next one serviced
    assert core.mode == Mode.SAFE and core.sup.trip_us == 203_000
    assert max(kicks) == 199_000  # never again after the trip
    assert app.stats.kicks == len(wd.kicks)


def test_the_watchdog_stops_on_an_exception():
    app, core, hal, wd = make_wd_app()
    hal.raise_from_us, hal.raise_to_us = 100_000, 101_000
    run(app, SimClock(), 0.2)
    assert core.mode == Mode.SAFE and max(wd.kicks) == 99_000


def test_linux_watchdog_writes_a_keepalive_per_kick_and_the_magic_close(tmp_path):
    from hal.watchdog import LinuxWatchdog
    dev = tmp_path / "watchdog"
    dev.write_bytes(b"")
    wd = LinuxWatchdog(str(dev))
    for _ in range(3):
        wd.kick()
    wd.close(disarm=True)
    assert dev.read_bytes() == b"\0\0\0V" and wd.kicks == 3
    dev.write_bytes(b"")
    wd2 = LinuxWatchdog(str(dev))
    wd2.kick()
    wd2.close(disarm=False)  # a failed loop leaves it armed: the hardware will act
    assert dev.read_bytes() == b"\0"
