"""The safe action beside the blocked valve: LIFT_REQ (hal/lift.py), the main-lift emulator (sim_target/lift.py)
and the request both cores make in SAFE (firmware/core.py ``_lift``, firmware/c/ob_core.c ``ob_core_lift``)."""

from __future__ import annotations

import pytest

from firmware.ccore import make_core
from firmware.records import LiftRequest, Mode
from hal.bus import open_bus
from hal.e2e import E2EChecker, E2EStatus
from hal.lift import LIFT_REQ, LiftDriver
from sim_target import lift as L


class _Plant:
    lift_m = 0.0


def _pair(name: str):
    a = open_bus(f"interface=virtual,channel={name}")
    b = open_bus(f"interface=virtual,channel={name}")
    return a, b


def test_driver_frames_are_e2e_protected_and_never_raise_unasked():
    d = LiftDriver()
    chk = E2EChecker(LIFT_REQ.data_id)
    for req in (LiftRequest.RAISE, LiftRequest.HOLD, 7, -1):
        data = bytes(d.encode(req))
        assert chk.check(data) in (E2EStatus.OK, E2EStatus.OKSOMELOST)
        want = int(req) if int(req) in (0, 1, 2) else 0
        assert LIFT_REQ.decode(data)[LIFT_REQ.index("Request")] == want


def test_emulator_raises_at_its_rate_only_on_fresh_good_raise_frames():
    ctrl, side = _pair("lift-test-1")
    try:
        pl = _Plant()
        emu = L.LiftEmulator(side, pl)
        d = LiftDriver()
        t = 0
        # 1 s of RAISE every 20 ms: nothing for the 150 ms delay, then 0.2 m/s
        for k in range(1, 1001):
            t = k * 1000
            if k % 20 == 0:
                d.send_request(ctrl, LiftRequest.RAISE)
            emu.step(t)
        assert pl.lift_m == pytest.approx(L.RAISE_M_S * (1.0 - L.DELAY_US / 1e6 - 0.02), abs=0.01)
        # HOLD stops it from the first HOLD frame on; corrupted RAISE frames are not used
        for k in range(1001, 1501):
            t = k * 1000
            if k % 20 == 0:
                d.send_request(ctrl, LiftRequest.HOLD)
            emu.step(t)
            if k == 1020:
                h = pl.lift_m
        assert pl.lift_m == h
        for k in range(1501, 1561):
            t = k * 1000
            if k % 20 == 0:
                data = bytearray(d.encode(LiftRequest.RAISE))
                data[0] ^= 0x5A
                d.msg.data = data
                ctrl.send(d.msg)
            emu.step(t)
        assert pl.lift_m == h and emu.errors >= 2
        # the stream lost (no good frame for 100 ms): the lift's own loss reaction raises for 4 s, then holds
        for k in range(1561, 8000):
            emu.step(k * 1000)
        assert emu.timeouts == 1
        assert pl.lift_m == pytest.approx(min(L.TRAVEL_M, h + L.RAISE_M_S * (L.LOST_RAISE_US - L.DELAY_US) / 1e6),
                                          abs=0.01)
    finally:
        ctrl.shutdown()
        side.shutdown()


@pytest.mark.parametrize("core", ["py", "c"])
def test_both_cores_request_raise_in_safe_then_hold(core):
    """SAFE (here from a caught exception, with no sensor ever seen): RAISE from that tick for 4 s, then HOLD;
    the same request on each tick from both cores. Before SAFE (INIT, no terminal): NONE."""
    from firmware.core import LIFT_RAISE_US
    c = make_core({}, core=core)
    c.tick(1000)
    assert c.mode == Mode.INIT and c.command.lift == LiftRequest.NONE
    c.note_exception(2000)
    assert c.mode == Mode.SAFE and c.command.lift == LiftRequest.RAISE
    seen = []
    for t in range(3000, 2000 + LIFT_RAISE_US + 50_000, 1000):
        c.tick(t)
        seen.append((t, int(c.command.lift)))
    assert all(r == LiftRequest.RAISE for t, r in seen if t - 2000 < LIFT_RAISE_US)
    assert all(r == LiftRequest.HOLD for t, r in seen if t - 2000 >= LIFT_RAISE_US)
