"""Ultrasonic tip-height drivers (US_LEFT, US_RIGHT): distance -> ``inputs.tip_left_m`` / ``tip_right_m``.

Third-party sensors without E2E: the echo status must be OK, the distance inside the DBC range, and the
rolling measurement counter must move (an unchanged counter is a repeated, frozen reading: not used).
"""

from __future__ import annotations

from firmware.records import Inputs, SampleStatus
from hal import protocol as P
from hal.candriver import CanDriver, accept

_L = P.US_LEFT
_I_DIST = _L.index("Distance")
_I_ECHO = _L.index("EchoStatus")
_I_CTR = _L.index("Counter")
_LO, _HI = _L.lo[_I_DIST], _L.hi[_I_DIST]
assert P.US_RIGHT.names == _L.names and P.US_RIGHT.lo == _L.lo and P.US_RIGHT.hi == _L.hi


class _Tip:
    __slots__ = ("sample", "last_counter", "stats")

    def __init__(self, sample, stats) -> None:
        self.sample = sample
        self.last_counter = -1
        self.stats = stats

    def on_values(self, v, now_us: int) -> bool | None:
        st = self.stats
        ctr = v[_I_CTR]
        if ctr == self.last_counter:
            return None  # frozen reading: not used, staleness shows it
        self.last_counter = ctr
        if v[_I_ECHO] != P.ECHO_OK:
            st.device_errors += 1
            self.sample.reject(SampleStatus.DEVICE_ERROR)
            return False
        if accept(self.sample, v[_I_DIST], _LO, _HI, now_us):
            return True
        st.range_errors += 1
        return False


class UltrasonicDriver(CanDriver):
    def __init__(self, inputs: Inputs) -> None:
        super().__init__(inputs)
        self.left = _Tip(inputs.tip_left_m, self.stats)
        self.right = _Tip(inputs.tip_right_m, self.stats)
        self.rx_left = self._add_rx(_L, self.left.on_values, (inputs.tip_left_m,))
        self.rx_right = self._add_rx(P.US_RIGHT, self.right.on_values, (inputs.tip_right_m,))
