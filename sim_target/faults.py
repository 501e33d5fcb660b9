"""Fault knobs for sensors and devices, with PX4's failure taxonomy.

One ``FaultKnob`` per device channel. Value faults (stuck, wrong, slow, delayed) are applied by the sensor
model in ``sim_target.sensors``; wire faults (off, garbage, intermittent) by the emulator that puts the
frames or bytes on the bus or port, so the real driver sees exactly what a broken device would send.
"""

from __future__ import annotations

from dataclasses import dataclass

KINDS = ("ok", "off", "stuck", "garbage", "wrong", "slow", "delayed", "intermittent")
VALUE_FAULTS = ("stuck", "wrong", "slow", "delayed")
WIRE_FAULTS = ("off", "garbage", "intermittent")


@dataclass(slots=True)
class FaultKnob:
    """``kind`` active from ``start_s`` to ``end_s`` (plant time, s).

    ``magnitude`` means, by kind: wrong -> additive offset in the channel's SI unit; slow -> the factor by
    which the update rate drops (e.g. 10 = one update in ten); delayed -> extra latency in s;
    intermittent -> probability that a frame or byte chunk is dropped; garbage -> probability that a frame
    is replaced by random bytes. Unused by off and stuck.
    """

    kind: str = "ok"
    start_s: float = 0.0
    end_s: float = float("inf")
    magnitude: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"fault kind {self.kind!r} is not one of {', '.join(KINDS)}")
        if not self.end_s >= self.start_s:
            raise ValueError(f"fault window end_s={self.end_s} is before start_s={self.start_s}")

    def active(self, t_s: float) -> bool:
        return self.kind != "ok" and self.start_s <= t_s < self.end_s

    def is_(self, kind: str, t_s: float) -> bool:
        return self.kind == kind and self.start_s <= t_s < self.end_s
