"""hal_poll_us: the drivers' work for one tick's worth of traffic stays within the 20 us budget."""

from host_tools.dev.perf_hal import measure_hal_poll_us


def test_hal_poll_within_budget():
    us = measure_hal_poll_us(windows=200, repeats=2)
    assert 0 < us <= 20.0, us
