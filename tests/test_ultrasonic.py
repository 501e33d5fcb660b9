"""The ultrasonic tip driver's guards, through the real HAL dispatch and the DBC codecs: a spike is not used
until the next reading confirms it, and a sensor that just failed is not used for the next readings."""

from __future__ import annotations

import can

from firmware.records import Inputs, SampleStatus
from hal import protocol as P
from hal import ultrasonic as U
from hal.hal import Hal


class _Feed:
    def __init__(self) -> None:
        self.inp = Inputs()
        self.hal = Hal(None, None, self.inp)
        self.ctr = 0
        self.t_us = 0

    def send(self, dist_m: float, echo: int = P.ECHO_OK) -> None:
        self.ctr = (self.ctr + 1) % 16
        self.t_us += 20_000
        data = P.US_LEFT.encode([dist_m, echo, self.ctr, 100])
        self.hal.dispatch(can.Message(arbitration_id=P.US_LEFT.frame_id, is_extended_id=False, data=data),
                          self.t_us)

    @property
    def tip(self):
        return self.inp.tip_left_m


def test_a_spike_is_not_used_and_a_confirmed_step_is():
    f = _Feed()
    for _ in range(5):
        f.send(0.60)
    n = f.tip.count
    f.send(8.641)  # garbage that passes the status and range checks
    assert f.tip.value == 0.60 and f.tip.count == n and f.hal.ultrasonic.stats.implausible == 1
    f.send(0.61)  # back at the old level: used
    assert abs(f.tip.value - 0.61) < 1e-9 and f.tip.count == n + 1
    # a real step (a ditch edge): the first reading is held back, the confirming one is used
    f.send(1.20)
    assert abs(f.tip.value - 0.61) < 1e-9
    f.send(1.21)
    assert abs(f.tip.value - 1.21) < 1e-9 and f.tip.status == SampleStatus.OK


def test_a_failed_reading_holds_the_tip_bad_for_the_recovery_readings():
    f = _Feed()
    for _ in range(3):
        f.send(0.60)
    f.send(0.60, echo=P.ECHO_OK + 1)  # the device flags the reading
    assert f.tip.status == SampleStatus.DEVICE_ERROR
    for i in range(U.RECOVER_READINGS):
        f.send(0.60)
        assert f.tip.status == SampleStatus.DEVICE_ERROR, i  # still not trusted
    f.send(0.60)
    assert f.tip.status == SampleStatus.OK
