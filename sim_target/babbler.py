"""A babbling node: a third node on the bus that floods it (can_and_safety.md 5.2, "babbling node / bus
overload"), for the fault matrix and anyone joining a SIL bus by hand:
``BabblingNode(open_bus(f"interface=virtual,channel={rig.channel}"), 0x7F0, per_ms=4)``.

``step(now_us)`` sends ``per_ms`` frames (8 bytes, standard ``frame_id``) each millisecond from
``start_us`` to ``end_us``. ``FULL_LOAD_PER_MS``: an 8-byte standard frame takes 111-135 bit times, so a
500 kbit/s bus (the DBC's) carries about 4 frames per ms: at 4 the babbler alone fills the bus. A virtual
bus has no bit rate, so a higher ``per_ms`` is a node faster than any CAN bus (a gateway forwarding from
a faster link): a backlog that the controller's per-tick receive budget (``hal.hal.RX_BUDGET``) cannot
drain. The node reads nothing; its own handle is drained every step (a virtual bus queues every frame for
every handle).
"""

from __future__ import annotations

import math

import can

FULL_LOAD_PER_MS = 4  # 500 kbit/s, 8-byte standard frames (~125 bit times each)


class BabblingNode:
    def __init__(self, bus: can.BusABC, frame_id: int, per_ms: int = FULL_LOAD_PER_MS, start_us: int = 0,
                 end_us: float = math.inf) -> None:
        if not 0 <= frame_id <= 0x7FF:
            raise ValueError(f"babbling node: frame_id 0x{frame_id:X} is not a standard 11-bit ID")
        if per_ms < 1:
            raise ValueError(f"babbling node: per_ms must be >= 1, not {per_ms}")
        self.bus = bus
        self.per_ms = int(per_ms)
        self.start_us, self.end_us = start_us, end_us
        self.msg = can.Message(arbitration_id=frame_id, is_extended_id=False, data=bytes(8))
        self.sent = 0
        self.send_failures = 0

    def step(self, now_us: int) -> None:
        bus = self.bus
        while True:  # what the node's handle received (it reads nothing)
            try:
                if bus.recv(0) is None:
                    break
            except (can.CanError, OSError):
                break
        if not self.start_us <= now_us < self.end_us:
            return
        for _ in range(self.per_ms):
            try:
                bus.send(self.msg)
                self.sent += 1
            except (can.CanError, OSError):
                self.send_failures += 1
