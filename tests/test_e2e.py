"""E2E Profile 11 nibble mode: vectors of can_and_safety.md 3.3 and the receiver states."""

from __future__ import annotations

import pytest

from hal.e2e import E2EChecker, E2ESender, E2EStatus, crc8, crc8_sae_j1850, protect


def test_crc8_sae_j1850_check_value():
    assert crc8_sae_j1850(b"123456789") == 0x4B
    assert crc8(b"123456789") == 0x37  # the P11 effective variant (init 0, xorout 0)


@pytest.mark.parametrize("counter, expected", [(0, "2a10"), (1, "7711")])
def test_p11_nibble_vectors(counter, expected):
    f = bytearray(8)
    protect(f, 0x0123, counter)
    assert f[:2].hex() == expected
    assert f[2:] == bytes(6)


def _stream(data_id=0x0123):
    s = E2ESender(data_id)
    while True:
        f = bytearray(8)
        f[2] = 0x55
        s.protect(f)
        yield f


def test_receiver_states():
    gen = _stream()
    rx = E2EChecker(0x0123, max_delta=3)
    f0 = next(gen)
    assert rx.check(f0) is E2EStatus.OK
    assert rx.check(f0) is E2EStatus.REPEATED
    assert rx.check(next(gen)) is E2EStatus.OK
    next(gen)  # one lost
    assert rx.check(next(gen)) is E2EStatus.OKSOMELOST
    assert rx.lost == 1
    for _ in range(5):
        next(gen)
    assert rx.check(next(gen)) is E2EStatus.WRONGSEQUENCE
    assert rx.check(next(gen)) is E2EStatus.OK  # resynced on the wrong-sequence frame


def test_counter_wraps_0_to_14():
    gen = _stream()
    rx = E2EChecker(0x0123)
    counters = []
    for _ in range(40):
        f = next(gen)
        counters.append(f[1] & 0x0F)
        assert rx.check(f) is E2EStatus.OK
    assert max(counters) == 14 and counters[15] == 0


def test_errors_crc_nibble_masquerade_counter15():
    rx = E2EChecker(0x0123)
    f = next(_stream())
    bad = bytearray(f)
    bad[5] ^= 0x01
    assert rx.check(bad) is E2EStatus.ERROR
    bad = bytearray(f)
    bad[0] ^= 0xFF
    assert rx.check(bad) is E2EStatus.ERROR
    # masquerade: a valid frame of another DataID (same nibble, other low byte; and other nibble)
    assert rx.check(next(_stream(0x0124))) is E2EStatus.ERROR
    assert rx.check(next(_stream(0x0223))) is E2EStatus.ERROR
    g = bytearray(8)
    protect(g, 0x0123, 15)
    assert rx.check(g) is E2EStatus.ERROR
    assert rx.check(f) is E2EStatus.OK
