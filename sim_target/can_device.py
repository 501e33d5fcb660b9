"""Shared machinery of the CAN device emulators: wire faults, E2E fault injection, bus error injection.

Wire faults come from the channel's ``FaultKnob`` (``off``: nothing sent; ``intermittent``: frame dropped
with probability ``magnitude``; ``garbage``: payload replaced by random bytes with probability
``magnitude``, or always when it is 0). E2E faults are emulator-level hooks for the fault matrix:

``emu.e2e_fault = "repeat" | "skip" | "wrong_sequence" | "bad_crc" | "masquerade"`` and
``emu.e2e_fault_frames = N`` (frames to corrupt; -1 = until cleared). ``emu.inject_error_frames(n)`` and
``emu.inject_bus_off()`` put error frames on the bus at the next ``step``.
"""

from __future__ import annotations

import random

import can

from hal import protocol as P
from hal.bus import Frame, tick_io
from hal.e2e import E2ESender

SEND, DROP, GARBAGE = 0, 1, 2
E2E_FAULTS = ("repeat", "skip", "wrong_sequence", "bad_crc", "masquerade")


def wire_action(knob, t_s: float, rng: random.Random) -> int:
    if knob is None or not knob.active(t_s):
        return SEND
    kind = knob.kind
    if kind == "off":
        return DROP
    if kind == "intermittent":
        return DROP if rng.random() < knob.magnitude else SEND
    if kind == "garbage":
        p = knob.magnitude if knob.magnitude > 0 else 1.0
        return GARBAGE if rng.random() < p else SEND
    return SEND  # value faults are the sensor model's job


class CanEmulator:
    def __init__(self, bus: can.BusABC, seed: int = 0) -> None:
        self.bus = bus
        self._io_bus: can.BusABC | None = None  # the bus _io_calls belong to
        self._io_calls: tuple = ()
        self.rng = random.Random(seed)
        self.e2e_fault: str | None = None
        self.e2e_fault_frames = -1
        self.sent = 0
        self.dropped = 0
        self.garbled = 0
        self.send_failures = 0
        self._error_frames = 0
        self._bus_off = False
        # a higher-priority node holds the bus (a babbling node at ID 0): this device's frames lose every
        # arbitration and never go out (the matrix's babbling_node_high_prio)
        self.arbitration_lost = False

    # -- injection hooks --
    def inject_error_frames(self, n: int = 1) -> None:
        self._error_frames += n

    def inject_bus_off(self) -> None:
        self._bus_off = True

    def _flush_errors(self) -> None:
        while self._error_frames > 0:
            self._error_frames -= 1
            self._raw_send(Frame(arbitration_id=P.CAN_ERR_CRTL, is_error_frame=True, is_extended_id=False,
                                       data=bytes(8)))
        if self._bus_off:
            self._bus_off = False
            self._raw_send(Frame(arbitration_id=P.CAN_ERR_BUSOFF, is_error_frame=True, is_extended_id=False,
                                       data=bytes(8)))

    def _io(self) -> tuple:
        """(recv0, send0) for ``self.bus`` (hal.bus.tick_io: one system call a frame on SocketCAN, where
        the guest of make test-vcan pays 10-40 us for each); rebuilt when a test swaps the bus."""
        bus = self.bus
        if bus is not self._io_bus:
            self._io_bus = bus
            self._io_calls = tick_io(bus)
        return self._io_calls

    def _raw_send(self, msg: can.Message) -> None:
        try:
            self._io()[1](msg)
            self.sent += 1
        except (can.CanError, OSError):
            self.send_failures += 1

    def _take_e2e_fault(self) -> str | None:
        f = self.e2e_fault
        if f is None:
            return None
        if self.e2e_fault_frames == 0:
            self.e2e_fault = None
            return None
        if self.e2e_fault_frames > 0:
            self.e2e_fault_frames -= 1
        return f

    def send_frame(self, codec: P.Codec, values, sender: E2ESender | None, knob, now_us: int) -> None:
        """Encode, protect and send one frame, applying the knob's wire fault and any E2E fault."""
        action = DROP if self.arbitration_lost else wire_action(knob, now_us * 1e-6, self.rng)
        if action == DROP:
            if sender is not None:
                sender.counter = (sender.counter + 1) % 15  # the device still counted it
            self.dropped += 1
            return
        data = codec.encode(values)
        if sender is not None:
            fault = self._take_e2e_fault()
            if fault == "repeat":
                sender.counter = (sender.counter - 1) % 15  # same counter as the previous frame
            elif fault == "skip":
                sender.counter = (sender.counter + 1) % 15  # one counter value never sent
            elif fault == "wrong_sequence":
                sender.counter = (sender.counter + 7) % 15
            if fault == "masquerade":
                other = E2ESender(_other_data_id(codec.data_id))
                other.counter = sender.counter
                other.protect(data)
                sender.counter = (sender.counter + 1) % 15
            else:
                sender.protect(data)
            if fault == "bad_crc":
                data[0] ^= 0x5A
        if action == GARBAGE:
            data = bytearray(self.rng.getrandbits(8) for _ in range(codec.length))
            self.garbled += 1
        msg = Frame(arbitration_id=codec.frame_id, is_extended_id=False, data=data)
        msg.data = bytes(data)  # immutable payload: the virtual bus's per-receiver deepcopy skips copying it
        self._raw_send(msg)


def _other_data_id(data_id: int) -> int:
    """A DataID of another message on the bus (a masquerading sender)."""
    ids = sorted(c.data_id for c in P.CODECS.values() if c.data_id and c.data_id != data_id)
    return ids[0]


class Schedule:
    """Absolute cadence: ``due(now_us)`` is True once per period from ``phase_us``."""

    __slots__ = ("period_us", "next_us")

    def __init__(self, period_us: int, phase_us: int = 0) -> None:
        self.period_us = period_us
        self.next_us = phase_us

    def due(self, now_us: int) -> bool:
        if now_us < self.next_us:
            return False
        self.next_us += self.period_us
        if self.next_us <= now_us:  # stalled for more than a period: resync, don't burst
            self.next_us = now_us + self.period_us
        return True
