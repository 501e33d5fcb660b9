"""The C drivers against the Python HAL on the same random stream: every counter and every sample equal.

Each tick a random mix goes to both sides: good frames of every received message with random values (in and
out of range, device error bits), frames with a flipped bit, a repeated or skipped E2E counter, a wrong
DLC, foreign and unknown identifiers, error frames, and sbgECom bytes (good frames, garbage, cut frames,
random splits). The Python side is ``hal.hal.Hal.dispatch`` + its drivers' timeouts + ``SbgDriver.feed``;
the C side the whole application (``firmware.capp``). Bad input never crashes either; both count it the
same way and hold the same last good values."""

from __future__ import annotations

import random
import struct

import pytest

from firmware.records import Inputs
from hal import protocol as P
from hal import sbg as S
from hal.e2e import E2ESender
from hal.hal import Hal

capp = pytest.importorskip("firmware.capp")
from hal.capphal import CAppHal  # noqa: E402

RX = (P.CYL_POS, P.PRESS, P.VALVE_STATUS, P.US_LEFT, P.US_RIGHT, P.OPERATOR_CMD)


def _f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


class _Port:  # the SbgDriver is fed directly: no port is read
    in_waiting = 0


def _values(codec, rng):
    vals = []
    for s in codec.signals:
        if s.name in ("CRC", "Counter", "DataIdNibble") and codec.data_id:
            vals.append(0)
            continue
        lo, hi = s.minimum, s.maximum
        span = hi - lo
        r = rng.random()
        if r < 0.8:
            v = lo + span * rng.random()
        elif r < 0.9:
            v = lo - 0.1 * span
        else:
            v = hi + 0.1 * span
        if s.scale == 1 and s.offset == 0:
            v = int(round(v))
            if s.name in ("SensorStatus", "FaultBits", "EchoStatus") and rng.random() < 0.8:
                v = 0
        vals.append(v)
    return vals


def _stream(rng, senders, us_ctr, now):
    frames = []
    for _ in range(rng.randint(0, 6)):
        codec = rng.choice(RX)
        data = codec.encode(_values(codec, rng))
        if codec.name in ("US_LEFT", "US_RIGHT"):
            us_ctr[codec.name] = (us_ctr[codec.name] + rng.choice((0, 1, 1, 1, 2))) % 16
            data[2] = (data[2] & 0x0F) | (us_ctr[codec.name] << 4)
        if codec.data_id:
            snd = senders[codec.frame_id]
            r = rng.random()
            if r < 0.05:
                snd.counter = (snd.counter - 1) % 15  # repeated
            elif r < 0.1:
                snd.counter = (snd.counter + rng.randint(1, 6)) % 15  # lost / wrong sequence
            snd.protect(data)
        r = rng.random()
        fid = codec.frame_id
        if r < 0.05:
            data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
        elif r < 0.08:
            data = data[:-1] if len(data) > 1 else data + b"\0"
        elif r < 0.10:
            fid = rng.choice((0x7F0, P.VALVE_CMD.frame_id, P.CTRL_STATUS.frame_id, 0x123))
        elif r < 0.11:
            frames.append(("err", 0x40 if rng.random() < 0.1 else 0x04, b""))
            continue
        frames.append(("std", fid, bytes(data)))
    if now % 97_000 == 0:  # our own LIFT_REQ from another node (no draw from rng: the stream stays as it was)
        frames.append(("std", P.CODECS["LIFT_REQ"].frame_id, bytes(8)))
    serial = b""
    if now % 5000 == 0:
        ts = now
        e = S.build_frame(S.LOG_EKF_EULER, 0, S.encode_ekf_euler(ts, rng.uniform(-0.2, 0.2), 0, 0,
                                                                 rng.choice((0.001, 0.001, 0.5)), 0, 0,
                                                                 rng.choice((0x14, 0x14, 0x04, 0x10))))
        i = S.build_frame(S.LOG_IMU_SHORT, 0, S.encode_imu_short(ts, rng.choice((S.IMU_ALL_OK,) * 5 + (0,)),
                                                                  (0, 0, 9.8), (rng.uniform(-1, 1), 0, 0), 20.0))
        serial = e + i
        if rng.random() < 0.2:
            k = rng.randrange(len(serial))
            serial = serial[:k] + bytes([serial[k] ^ 0x10]) + serial[k + 1:]
        if rng.random() < 0.1:
            serial = bytes(rng.randrange(256) for _ in range(rng.randint(1, 40))) + serial
    return frames, serial


@pytest.mark.parametrize("seed", [1, 2])
def test_c_drivers_count_and_hold_what_the_python_hal_does(seed):
    rng = random.Random(seed)
    inputs = Inputs()
    hal = Hal(None, _Port(), inputs)
    app = capp.CApp(None, "nrcdc")
    chal = CAppHal(None, _Port(), app)  # poll is not called: the stream goes in by hand
    senders = {c.frame_id: E2ESender(c.data_id) for c in RX if c.data_id}
    us_ctr = {"US_LEFT": 0, "US_RIGHT": 0}
    import can
    pending = b""
    for k in range(1, 4001):
        now = 1000 * k
        frames, serial = _stream(rng, senders, us_ctr, now)
        c_frames = []
        for kind, fid, data in frames:
            if kind == "err":
                msg = can.Message(arbitration_id=fid, is_error_frame=True, data=b"")
                c_frames.append((capp.CAN_ERR | fid, b""))
            else:
                msg = can.Message(arbitration_id=fid, is_extended_id=False, data=data)
                c_frames.append((fid, data))
            hal.dispatch(msg, now)
        assert app.rx(c_frames, now) == len(c_frames)
        pending += serial
        cut = rng.randint(0, len(pending))  # any split of the byte stream
        chunk, pending = pending[:cut], pending[cut:]
        if chunk:
            hal.sbg.feed(chunk, now)
            app.rx_serial(chunk, now)
        for d in hal.drivers:
            d.check_timeouts(now)
        app.tick(now)
        app.tx()
        if k % 250 == 0 or k == 4000:
            for name in ("valve", "ionode", "ultrasonic", "operator"):
                assert getattr(chal, name).stats.as_dict() == getattr(hal, name).stats.as_dict(), (k, name)
            cb = chal.stats.as_dict()
            pb = hal.stats.as_dict()
            assert {n: cb[n] for n in ("unknown_ids", "bus_errors", "bus_off")} == \
                   {n: pb[n] for n in ("unknown_ids", "bus_errors", "bus_off")}, k
            assert chal.sbg.stats.as_dict() == hal.sbg.stats.as_dict(), k
            for n in ("crc_errors", "etx_errors", "bad_headers", "bytes_dropped", "frames"):
                assert getattr(chal.sbg.parser, n) == getattr(hal.sbg.parser, n), (k, n)
            ci = app.core.inputs
            for n in Inputs.__slots__:
                if n == "link":
                    continue
                ps, cs = getattr(inputs, n), getattr(ci, n)
                assert (cs.status, cs.count, cs.rejects, cs.t_us) == (ps.status, ps.count, ps.rejects, ps.t_us), (k, n)
                assert cs.value == _f32(ps.value), (k, n, cs.value, ps.value)
            for n in ("bus_off", "error_frames", "e2e_errors", "wrong_dlc", "unknown_ids", "serial_crc_errors",
                      "serial_bytes_dropped", "valve_fault", "valve_enabled", "foreign_frames", "foreign_sender"):
                assert getattr(ci.link, n) == getattr(inputs.link, n), (k, n)
    total = sum(getattr(hal, n).stats.frames for n in ("valve", "ionode", "ultrasonic", "operator"))
    assert total > 7000 and hal.ionode.stats.e2e_errors > 10 and hal.sbg.stats.euler > 300
    assert hal.stats.unknown_ids > 70 and hal.sbg.parser.crc_errors > 0 and inputs.link.foreign_frames >= 40
