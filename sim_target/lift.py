"""Main-lift emulator: the sprayer's boom height ram, driven by LIFT_REQ (hal/lift.py sends it).

The main lift carries the whole suspension (pivot O, pendulum, boom) up and down the mast; the plant adds
its height ``plant.lift_m`` (above the working position) to the tips (``Plant._p_pos``). It raises while
fresh RAISE frames with a good E2E check arrive: after ``DELAY_US`` (the lift valve switching and the ram's
dead volume filling) at ``RAISE_M_S`` up to ``TRAVEL_M``. HOLD, NONE or a bad frame stop it where it is: the
ram's own check valve holds it, and it never lowers on its own (lowering is the operator's, on the lift's own
cab control). Its loss reaction, like the valve's command timeout (docs/safety.md section 2): a request stream
that stops (no good frame for ``TIMEOUT_US`` after one was seen: a dead controller, a bus held by another
node) raises for ``LOST_RAISE_US`` and then holds, the controller's own bound (firmware/core.py
LIFT_RAISE_US), since the roll valve has then blocked the joint on its own timeout.

The figures are assumed (no lift of the shipped machines was measured): 0.2 m/s is a single-acting
parallelogram ram on the tractor's circuit taking ~6 s over a 1.2 m range, the order of a headland lift's
catalogue times; 150 ms for a 12 V on/off lift valve and the first oil into the ram.

By hand: ``emu = LiftEmulator(open_bus("interface=virtual,channel=sil"), plant)``; each ms
``emu.step(now_us)``. The emulator drains its bus object: give it its own handle on the channel. Or
``LiftEmulator(None, plant, clock_us=...)`` and hand it the frames another reader drains, ``emu.on_frame(data)``
(the lockstep plant side: the valve emulator's drain; one handle fewer on the bus, every frame one copy fewer).
"""

from __future__ import annotations

import can

from firmware.records import LiftRequest
from hal.e2e import E2EChecker, E2EStatus
from hal.lift import LIFT_REQ

RAISE_M_S = 0.2
TRAVEL_M = 1.2
DELAY_US = 150_000
TIMEOUT_US = 100_000
LOST_RAISE_US = 4_000_000
_I_REQ = LIFT_REQ.index("Request")
LIFT_REQ_ID = LIFT_REQ.frame_id


class LiftEmulator:
    def __init__(self, bus: can.BusABC | None, plant, clock_us=None) -> None:
        self.bus = bus
        self.clock_us = clock_us  # with bus None: the time on_frame stamps a good frame with
        self.plant = plant
        self.request = int(LiftRequest.NONE)
        self.last_ok_us = -1
        self.raise_since_us = -1
        self.frames = 0
        self.errors = 0
        self.raised_m = 0.0  # total travel up (for the matrix's notes)
        self.timeouts = 0
        self.lost_us = -1  # the stream was lost at this time (-1: not lost)
        self._checker = E2EChecker(LIFT_REQ.data_id)

    def _on_req(self, data, now_us: int) -> None:
        self.frames += 1
        if len(data) != LIFT_REQ.length:
            self.errors += 1
            return
        st = self._checker.check(data)
        if st is not E2EStatus.OK and st is not E2EStatus.OKSOMELOST:
            self.errors += st is not E2EStatus.REPEATED
            return
        self.request = int(LIFT_REQ.decode(data)[_I_REQ])
        self.last_ok_us = now_us

    def on_frame(self, data) -> None:
        """A LIFT_REQ frame (not error, not extended) from another reader of the bus, in this millisecond."""
        self._on_req(data, self.clock_us())

    def step(self, now_us: int) -> None:
        bus = self.bus
        while bus is not None:
            try:
                msg = bus.recv(0)
            except (can.CanError, OSError):
                break
            if msg is None:
                break
            if msg.arbitration_id == LIFT_REQ.frame_id and not msg.is_error_frame and not msg.is_extended_id:
                self._on_req(msg.data, now_us)
        fresh = self.last_ok_us >= 0 and now_us - self.last_ok_us <= TIMEOUT_US
        if fresh:
            self.lost_us = -1
        elif self.last_ok_us >= 0 and self.lost_us < 0:
            self.lost_us = now_us
            self.timeouts += 1
        lost_raise = self.lost_us >= 0 and now_us - self.lost_us < LOST_RAISE_US
        if not ((fresh and self.request == LiftRequest.RAISE) or lost_raise):
            self.raise_since_us = -1
            return
        if self.raise_since_us < 0:
            self.raise_since_us = now_us
        pl = self.plant
        if now_us - self.raise_since_us >= DELAY_US and pl.lift_m < TRAVEL_M:
            dh = min(RAISE_M_S * 1e-3, TRAVEL_M - pl.lift_m)
            pl.lift_m += dh
            self.raised_m += dh
