"""Cab terminal link: OPERATOR_CMD (E2E protected) in both directions of the seam.

``OperatorDriver`` (the controller's receive side, one of the Hal's drivers): a good frame writes
``inputs.op_height_mode``, ``inputs.op_nonce`` and ``inputs.op_request`` (same time stamp, their ``count``
advances together; the core acts on op_request's);
a frame failing E2E (CRC, DataID nibble: a masqueraded frame, wrong sequence) or the DLC is not used and
counted like every other E2E error (``link.e2e_errors``, the supervisor's rate monitor); a REPEATED
counter (a frozen terminal) carries no new data, so the operator timeout shows it; a code outside the
DBC's value table is refused (OUT_OF_RANGE). The core acts on the samples in its tick (firmware/core.py).

``CabTerminal`` (the terminal's send side: ``boomctl run --arm``, ``boom-bench operator``, and the SIL
emulator ``sim_target.operator`` build on it): ``step(now_us)`` sends the cyclic frame every 100 ms
(the DBC's cycle); ``press(request)`` sends one frame carrying the request at once (after one NONE frame
when the last one sent was not NONE, so that it is an edge); the key's release (NONE) follows
``release_us`` later from ``step`` (the controller reads the press frame in a poll of its own), and the
cyclic frames carry NONE. Every frame carries the operator nonce the terminal last read from the
controller's CTRL_STATUS2 (E2E checked, its state machine VALID; ``nonce``): ARM and RESET are valid only
with the current one, once (firmware/nonce.py). ``press`` first reads what is waiting, so it sends the
freshest nonce.
"""

from __future__ import annotations

import can

from firmware.records import OP_HEIGHT_FIXED, OP_NONE, OP_RESET, Inputs, SampleStatus
from hal import protocol as P
from hal.bus import Frame
from hal.candriver import CanDriver
from hal.e2e import E2EChecker, E2ESender

_C = P.OPERATOR_CMD
_I_REQ = _C.index("Request")
_I_HM = _C.index("HeightMode")
_I_NONCE = _C.index("Nonce")
_S2 = P.CTRL_STATUS2
_S2_NONCE = _S2.index("Nonce")
REQUESTS = {"none": 0, "arm": 1, "disarm": 2, "reset": 3}
HEIGHT_MODES = {"keep": 0, "terrain": 1, "fixed": 2}
_DRAIN_MAX = 256
_DRAIN_EVERY_US = 10_000  # 10 ms of a full 500 kbit/s bus is ~40 frames: far below _DRAIN_MAX


class OperatorDriver(CanDriver):
    def __init__(self, inputs: Inputs) -> None:
        super().__init__(inputs)
        self._req = inputs.op_request
        self._hm = inputs.op_height_mode
        self._nonce = inputs.op_nonce
        self.cmd = self._add_rx(_C, self._on_cmd, (inputs.op_request, inputs.op_height_mode, inputs.op_nonce))

    def _on_cmd(self, v, now_us: int) -> bool:
        req, hm = v[_I_REQ], v[_I_HM]
        if not (0 <= req <= OP_RESET and 0 <= hm <= OP_HEIGHT_FIXED):
            self.stats.range_errors += 1
            self._req.reject(SampleStatus.OUT_OF_RANGE)
            self._hm.reject(SampleStatus.OUT_OF_RANGE)
            self._nonce.reject(SampleStatus.OUT_OF_RANGE)
            return False
        # height mode and nonce first: the core sees a new frame by op_request.count
        self._hm.update(float(hm), now_us)
        self._nonce.update(float(v[_I_NONCE]), now_us)
        self._req.update(float(req), now_us)
        return True


class CabTerminal:
    """The cab terminal's sender of OPERATOR_CMD on ``bus`` (any python-can bus from ``open_bus``)."""

    def __init__(self, bus: can.BusABC, height_mode: int = 0, data_id: int | None = None,
                 release_us: int = 20_000, on_frame=None) -> None:
        self.bus = bus
        self.height_mode = int(height_mode)
        self.sender = E2ESender(_C.data_id if data_id is None else data_id)
        self.period_us = _C.cycle_us
        self.next_us = 0
        self.last_request = OP_NONE
        self.sent = 0
        self.send_failures = 0
        self.presses = 0
        self.nonce = 0  # the operator nonce carried in OPERATOR_CMD: the last CTRL_STATUS2.Nonce read
        self.status2_seen = 0
        self._s2 = E2EChecker(_S2.data_id, _S2.e2e)
        self.release_after_us = release_us
        self.release_at = -1
        self.now_us = 0
        self.on_frame = on_frame  # optional callable(msg) for every frame this handle receives
        self._drain_at = 0

    def frame(self, request: int) -> can.Message:
        data = _C.encode([0, 0, 0, int(request), self.height_mode, self.nonce])
        self.sender.protect(data)
        return Frame(arbitration_id=_C.frame_id, is_extended_id=False, data=data)

    def send(self, request: int) -> bool:
        try:
            self.bus.send(self.frame(request), timeout=0.01)
        except (can.CanError, OSError, ValueError):
            self.send_failures += 1
            return False
        self.sent += 1
        self.last_request = int(request)
        return True

    def on_status2(self, data) -> None:
        """A CTRL_STATUS2 frame from the controller: take its nonce when E2E says the data is good."""
        if len(data) == _S2.length:
            self._s2.check(data)
            if self._s2.use:
                self.nonce = int(_S2.decode(data)[_S2_NONCE])
                self.status2_seen += 1

    def _drain(self) -> None:
        if self.bus is None:
            return
        for _ in range(_DRAIN_MAX):
            try:
                msg = self.bus.recv(0)
            except (can.CanError, OSError, ValueError):
                break
            if msg is None:
                break
            if msg.arbitration_id == _S2.frame_id and not msg.is_error_frame and not msg.is_extended_id:
                self.on_status2(msg.data)
            if self.on_frame is not None:
                self.on_frame(msg)

    def step(self, now_us: int) -> None:
        """The key's release after a press, and the cyclic frame (request NONE) when due. Also drains what
        the terminal's own bus handle received, every 10 ms (CTRL_STATUS2's nonce; a virtual bus would queue
        the rest forever; not every tick: each empty read is a system call, costly inside user-mode Linux)."""
        self.now_us = now_us
        if now_us >= self._drain_at:
            self._drain()
            self._drain_at = now_us + _DRAIN_EVERY_US
        if self.release_at >= 0:
            if now_us < self.release_at:
                return
            self.release_at = -1
            self.send(OP_NONE)
        if now_us >= self.next_us:
            self.next_us = now_us + self.period_us
            self.send(OP_NONE)

    def press(self, request: int) -> bool:
        """One key press: the request in a frame of its own, now (an edge after the NONE before it)."""
        self.presses += 1
        self._drain()  # the freshest nonce
        if self.last_request != OP_NONE:
            self.send(OP_NONE)
        ok = self.send(request)
        self.release_at = self.now_us + self.release_after_us
        return ok
