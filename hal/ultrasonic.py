"""Ultrasonic tip-height drivers (US_LEFT, US_RIGHT): distance -> ``inputs.tip_left_m`` / ``tip_right_m``.

Third-party sensors without E2E: the echo status must be OK, the distance inside the DBC range, and the
rolling measurement counter must move (an unchanged counter is a repeated, frozen reading: not used).

Two more guards, because a sensor without E2E that sends garbage still gets about 3 % of random payloads
through the status and range checks, and one such reading (say 8.6 m at a 0.6 m boom) pulls the terrain
reference by a tenth of a radian within 20 ms:

- a reading more than ``JUMP_MAX_M`` both from the last used value and from the previous reading is a
  spike: not used (counted ``implausible``); a real step is used when the next reading confirms it, 20 ms
  later at 50 Hz;
- after a reading the device flags or the range check refuses, the next ``RECOVER_READINGS`` good
  readings are not used either: a sensor that has just failed proves itself before it steers the boom.
"""

from __future__ import annotations

from firmware.records import Inputs, SampleStatus
from hal import protocol as P
from hal.candriver import CanDriver

_L = P.US_LEFT
_I_DIST = _L.index("Distance")
_I_ECHO = _L.index("EchoStatus")
_I_CTR = _L.index("Counter")
_LO, _HI = _L.lo[_I_DIST], _L.hi[_I_DIST]
# a real ground or crop step under a tip is far smaller per 20 ms reading; a ditch edge is confirmed by the
# reading after it
JUMP_MAX_M = 0.5
RECOVER_READINGS = 5  # 100 ms at 50 Hz, below the 150 ms tip timeout
assert P.US_RIGHT.names == _L.names and P.US_RIGHT.lo == _L.lo and P.US_RIGHT.hi == _L.hi


class _Tip:
    __slots__ = ("sample", "last_counter", "stats", "last_m", "recover")

    def __init__(self, sample, stats) -> None:
        self.sample = sample
        self.last_counter = -1
        self.stats = stats
        self.last_m = -1.0  # previous in-range reading (m), -1: none yet
        self.recover = 0  # good readings still to skip after a failed one

    def on_values(self, v, now_us: int) -> bool | None:
        st = self.stats
        ctr = v[_I_CTR]
        if ctr == self.last_counter:
            return None  # frozen reading: not used, staleness shows it
        self.last_counter = ctr
        if v[_I_ECHO] != P.ECHO_OK:
            st.device_errors += 1
            self.sample.reject(SampleStatus.DEVICE_ERROR)
            self.recover = RECOVER_READINGS
            return False
        d = v[_I_DIST]
        if not (_LO <= d <= _HI):  # NaN fails too
            st.range_errors += 1
            self.sample.reject(SampleStatus.OUT_OF_RANGE)
            self.recover = RECOVER_READINGS
            return False
        prev = self.last_m
        self.last_m = d
        # used when it continues the last used value or confirms the previous reading (a new level)
        used = self.sample.value
        if prev >= 0.0 and abs(d - used) > JUMP_MAX_M and abs(d - prev) > JUMP_MAX_M:
            st.implausible += 1
            return False  # a spike: the sample keeps its last value and status, its age shows the gap
        if self.recover > 0:
            self.recover -= 1
            return False  # not used (counted invalid); the sample keeps the failed reading's status
        self.sample.update(float(d), now_us)  # range checked above
        return True


class UltrasonicDriver(CanDriver):
    def __init__(self, inputs: Inputs) -> None:
        super().__init__(inputs)
        self.left = _Tip(inputs.tip_left_m, self.stats)
        self.right = _Tip(inputs.tip_right_m, self.stats)
        self.rx_left = self._add_rx(_L, self.left.on_values, (inputs.tip_left_m,))
        self.rx_right = self._add_rx(P.US_RIGHT, self.right.on_values, (inputs.tip_right_m,))
