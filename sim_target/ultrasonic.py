"""Ultrasonic tip sensor emulators: US_LEFT and US_RIGHT at 50 Hz, staggered by 10 ms (acoustic sequencing).

Takes the sensor suite (``sensors.tip_left``, ``sensors.tip_right``). A reading that is non-finite or
beyond the sensor's range is sent with EchoStatus NO_ECHO (a negative one: TOO_CLOSE), like a real
sensor that lost its echo. Wire faults from each tip's knob.
"""

from __future__ import annotations

import math

import can

from hal import protocol as P
from sim_target.can_device import CanEmulator, Schedule

_LO, _HI = P.US_LEFT.signal("Distance").minimum, P.US_LEFT.signal("Distance").maximum


class UltrasonicEmulator(CanEmulator):
    def __init__(self, bus: can.BusABC, sensors, *, seed: int = 0, quality: int = 95) -> None:
        super().__init__(bus, seed)
        self.sensors = sensors
        self.quality = quality
        half = P.US_LEFT.cycle_us // 2
        # the sensor models by name, looked up at each reading: a fault kit's Warped model set on the suite
        # (host_tools/sim/fault_kit._warp) after the emulator was built must be the one read
        self._tips = ((P.US_LEFT, Schedule(P.US_LEFT.cycle_us, 0), "tip_left"),
                      (P.US_RIGHT, Schedule(P.US_RIGHT.cycle_us, half), "tip_right"))
        self._counters = [0, 0]

    def step(self, now_us: int) -> None:
        self._flush_errors()
        for i, (codec, sched, name) in enumerate(self._tips):
            if not sched.due(now_us):
                continue
            sensor = getattr(self.sensors, name)
            d = sensor.measure(now_us)
            echo = P.ECHO_OK
            if not math.isfinite(d) or d > _HI:
                echo, d = P.ECHO_NO_ECHO, 0.0
            elif d < _LO:
                echo, d = P.ECHO_TOO_CLOSE, 0.0
            ctr = self._counters[i]
            self._counters[i] = (ctr + 1) & 0x0F
            self.send_frame(codec, (d, echo, ctr, self.quality if echo == P.ECHO_OK else 0), None, sensor.knob,
                            now_us)
