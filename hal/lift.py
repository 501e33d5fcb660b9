"""Main-lift driver: sends LIFT_REQ (E2E protected), the controller's request to the sprayer's main lift.

The core sets ``ValveCommand.lift`` (``firmware.records.LiftRequest``) every tick: RAISE while the roll joint
is blocked after a fault (SAFE) or with the cab terminal lost, NONE otherwise (docs/safety.md section 8). The
HAL sends it every 20 ms (the DBC's cycle). The lift has no status frame here: what it does is the
machine's (sim_target/lift.py emulates it).

By hand: ``d = LiftDriver()``; ``d.send_request(bus, LiftRequest.RAISE)``.
"""

from __future__ import annotations

import can

from firmware.records import LiftRequest
from hal import protocol as P
from hal.bus import Frame
from hal.e2e import E2ESender

LIFT_REQ = P.CODECS["LIFT_REQ"]
_I_REQ = LIFT_REQ.index("Request")
_REQ_HI = int(LIFT_REQ.hi[_I_REQ])


class LiftDriver:
    def __init__(self) -> None:
        self._sender = E2ESender(LIFT_REQ.data_id)
        self.msg = Frame(arbitration_id=LIFT_REQ.frame_id, is_extended_id=False,
                               data=bytearray(LIFT_REQ.length))
        self._values = [0] * len(LIFT_REQ.names)
        self.sent = 0
        self.send_failures = 0

    def encode(self, request: int) -> bytearray:
        """Fill the preallocated LIFT_REQ frame (E2E header included); a code outside the DBC's table is
        sent as NONE (never a raise the core did not ask for)."""
        r = int(request)
        self._values[_I_REQ] = r if 0 <= r <= _REQ_HI else int(LiftRequest.NONE)
        data = self.msg.data
        LIFT_REQ.encode_into(data, self._values)
        self._sender.protect(data)
        return data

    def send_request(self, bus: can.BusABC, request: int) -> bool:
        """Send one LIFT_REQ; a send failure is counted, never raised."""
        self.encode(request)
        try:
            bus.send(self.msg, timeout=0)
        except (can.CanError, OSError, ValueError):
            self.send_failures += 1
            return False
        self.sent += 1
        return True
