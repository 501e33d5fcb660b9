"""sbgECom parser: protocol-note vectors, the real Ellipse captures, and robustness to a damaged stream."""

from __future__ import annotations

import math
import random
from pathlib import Path

import pytest
import serial

from firmware.records import Inputs, SampleStatus
from hal import sbg as S

DATA = Path(__file__).resolve().parent / "data" / "sbg"  # real captures, see its README
CAPTURES = ("ulysse_EULER.raw", "ulysse_NAV.raw", "ulysse_UTC.raw")

EULER_V3 = bytes.fromhex(
    "ff5a06002800 15cd5b07 0000003e 000080bd 0000c03f 0000803a 0000803a 0000003c f42c0008 0000803c 0000803f 912433"
    .replace(" ", ""))
EULER_V2 = bytes.fromhex(
    "ff5a0600200015cd5b070000003e000080bd0000c03f0000803a0000803a0000003cf42c0008d44833")
IMU_SHORT = bytes.fromhex(
    "ff 5a 2c 00 20 00 15 cd 5b 07 ff 03 00 00 00 00 00 00 00 00 f7 17 63 ff 70 3d 0a 00 00 00 00 00 00 00 00 00"
    " 80 19 9d d4 33")
REAL_EULER = bytes.fromhex(
    "ff5a0600200088a432054bbd973cbf1a8dbeb51c823dbceb0f3bc93e0b3b00b4073e110100005cd033")


def collect(max_payload=S.MAX_PAYLOAD):
    out = []
    p = S.SbgParser(lambda m, c, b, o, n: out.append((m, c, bytes(b[o:o + n]))), max_payload)
    return p, out


def frames_of(data: bytes):
    p, out = collect()
    p.feed(data)
    p.flush()
    return out


def test_crc_check_value_and_table():
    assert S.crc16(b"123456789") == 0x2189
    assert S.CRC16_TABLE[1] == 0x1189 and S.CRC16_TABLE[255] == 0x0F78


@pytest.mark.parametrize("frame, crc", [(EULER_V3, 0x2491), (EULER_V2, 0x48D4), (IMU_SHORT, 0xD49D),
                                        (REAL_EULER, 0xD05C)])
def test_vector_crcs(frame, crc):
    assert S.crc16(frame, 2, len(frame) - 3) == crc
    assert len(frames_of(frame)) == 1


def test_builders_reproduce_vectors():
    v = (123456789, 0.125, -0.0625, 1.5, 2.0**-10, 2.0**-10, 2.0**-7, 0x08002CF4)
    assert S.build_frame(6, 0, S.encode_ekf_euler(*v, 2.0**-6, 1.0)) == EULER_V3
    assert S.build_frame(6, 0, S.encode_ekf_euler(*v)) == EULER_V2
    assert S.build_frame(44, 0, S.encode_imu_short(123456789, 0x3FF, (0, 0, -9.80665), (0.01, 0, 0), 25.5)) == IMU_SHORT
    assert S.build_output_conf(0, 6, 0, 1).hex() == "ff5a1e1005000006000100d8dd33"
    assert S.build_ack(0x1E, 0x10).hex() == "ff5a001004001e100000134d33"
    assert S.build_frame(4, 0x10).hex() == "ff5a04100000" + "79f733"
    assert S.build_output_conf_get(0, 6, 0).hex() == "ff5a1e1003000006004438" + "33"


def test_decode_vectors():
    (m, c, p), = frames_of(EULER_V3)
    name, f = S.decode_payload(m, c, p)
    assert name == "EKF_EULER" and f["ts_us"] == 123456789
    assert (f["roll_rad"], f["pitch_rad"], f["yaw_rad"]) == (0.125, -0.0625, 1.5)
    assert f["solution_mode"] == 4 and f["attitude_valid"] and f["mag_incl_rad"] == 1.0
    (m, c, p), = frames_of(EULER_V2)
    assert "mag_decl_rad" not in S.decode_payload(m, c, p)[1]
    (m, c, p), = frames_of(IMU_SHORT)
    name, f = S.decode_payload(m, c, p)
    assert f["imu_status"] == 0x3FF and f["temperature_c"] == 25.5
    assert math.isclose(f["accel_z_m_s2"], -9.80665, abs_tol=1e-6)
    assert math.isclose(f["gyro_x_rad_s"], 0.01, abs_tol=1e-7)
    (m, c, p), = frames_of(REAL_EULER)
    f = S.decode_payload(m, c, p)[1]
    assert f["ts_us"] == 87_205_000 and f["solution_status"] == 0x111 and f["solution_mode"] == 1
    assert math.degrees(f["roll_rad"]) == pytest.approx(1.061, abs=5e-4)
    assert math.degrees(f["pitch_rad"]) == pytest.approx(-15.790, abs=5e-4)
    assert math.degrees(f["yaw_rad"]) == pytest.approx(3.640, abs=5e-4)
    assert math.degrees(f["yaw_acc_rad"]) == pytest.approx(7.593, abs=5e-4)


def _captures() -> bytes:
    return b"".join((DATA / n).read_bytes() for n in CAPTURES)


def test_real_captures_150_of_150():
    p, out = collect()
    counts = {}
    for n in CAPTURES:
        p.feed((DATA / n).read_bytes())
    assert p.frames == 150 and p.crc_errors == 0 and p.etx_errors == 0 and p.bytes_dropped == 0
    for m, c, payload in out:
        name, _ = S.decode_payload(m, c, payload)
        counts[name] = counts.get(name, 0) + 1
        assert len(payload) == {"EKF_EULER": 32, "EKF_NAV": 72, "UTC_TIME": 21}[name]
    assert counts == {"EKF_EULER": 40, "EKF_NAV": 40, "UTC_TIME": 70}
    utc = [S.decode_payload(*f)[1] for f in out if f[0] == S.LOG_UTC_TIME][0]
    assert (utc["ts_us"], utc["time_status"], utc["year"], utc["month"], utc["day"]) == (36_785_000, 2, 2019, 4, 1)
    assert (utc["hour"], utc["minute"], utc["second"]) == (0, 0, 36)
    assert (utc["nanosecond_ns"], utc["gps_tow_ms"]) == (780_000_000, 36_780)


def _damaged_stream(rng: random.Random, frames: list[bytes]) -> bytes:
    """Valid frames with garbage, truncated frames and bit-flipped frames in between."""
    parts = []
    for f in frames:
        r = rng.random()
        if r < 0.2:
            parts.append(bytes(rng.getrandbits(8) for _ in range(rng.randrange(1, 60))))
        elif r < 0.35:
            bad = frames[rng.randrange(len(frames))]
            parts.append(bad[: rng.randrange(1, len(bad) - 1)])  # truncated
        elif r < 0.5:
            bad = bytearray(frames[rng.randrange(len(frames))])
            bit = rng.randrange(16, 8 * len(bad))  # keep the sync pair so the parser has to check
            bad[bit // 8] ^= 1 << (bit % 8)
            parts.append(bytes(bad))
        elif r < 0.55:
            parts.append(b"\xff\x5a" + bytes(rng.getrandbits(8) for _ in range(rng.randrange(0, 12))))
        parts.append(f)
    return b"".join(parts)


@pytest.mark.parametrize("seed", range(6))
def test_damaged_stream_yields_exactly_the_valid_frames(seed):
    rng = random.Random(seed)
    good = []
    p, out = collect()
    p.feed(_captures())
    good = [S.build_frame(m, c, pl) for m, c, pl in out]
    good += [EULER_V3, EULER_V2, IMU_SHORT]
    rng.shuffle(good)
    stream = _damaged_stream(rng, good)
    p, out = collect()
    i = 0
    while i < len(stream):  # split reads of random sizes
        k = rng.randrange(1, 200)
        p.feed(stream[i:i + k])
        i += k
    p.flush()
    got = [S.build_frame(m, c, pl) for m, c, pl in out]
    # a flipped-bit frame can only pass if its CRC still matches (then it *is* a valid frame)
    extra = [g for g in got if g not in good]
    assert not extra
    assert got == good
    assert p.crc_errors + p.etx_errors + p.bad_headers > 0


def test_parser_never_raises_and_counts():
    rng = random.Random(99)
    p, out = collect()
    total = 0
    for _ in range(200):
        chunk = bytes(rng.getrandbits(8) for _ in range(rng.randrange(0, 3000)))
        if rng.random() < 0.3:
            chunk = chunk.replace(b"\x00", b"\xff\x5a", 5)
        total += len(chunk)
        p.feed(chunk)
    p.flush()
    assert p.bytes_in == total
    assert p.pending == 0


def test_max_payload_does_not_stall_on_bad_length():
    bad_header = b"\xff\x5a\x06\x00\xe8\x03"  # claims 1000 bytes
    p, out = collect(max_payload=256)
    p.feed(bad_header + EULER_V3)
    assert len(out) == 1 and p.bad_headers == 1


def test_timestamp_unwrap():
    u = S.TsUnwrap()
    assert u(0xFFFFFF00) == 0xFFFFFF00
    assert u(0x00000100) == 0x100000100
    assert u(0x00001000) == 0x100001000


def test_driver_updates_inputs_and_validity():
    port = serial.serial_for_url("loop://", timeout=0)
    inp = Inputs()
    d = S.SbgDriver(port, inp)
    ok = S.encode_ekf_euler(1000, 0.1, 0, 0, 0.001, 0.001, 0.01, 0x12)
    port.write(S.build_frame(6, 0, ok))
    port.write(S.build_frame(44, 0, S.encode_imu_short(1000, 0x3FF, (0, 0, -9.8), (0.3, 0, 0), 20)))
    assert d.poll(5) == 2
    assert inp.imu_roll_rad.value == pytest.approx(0.1) and inp.imu_roll_rad.t_us == 5
    assert inp.imu_rate_rad_s.value == pytest.approx(0.3, abs=1e-6)
    # same timestamp again: not new data
    port.write(S.build_frame(6, 0, ok))
    d.poll(6)
    assert inp.imu_roll_rad.count == 1 and d.stats.old_ts == 1
    # attitude not valid, mode 0, large sigma: refused
    for st, acc in ((0x02, 0.001), (0x10, 0.001), (0x12, 0.5)):
        port.write(S.build_frame(6, 0, S.encode_ekf_euler(2000 + st, 0.2, 0, 0, acc, acc, 0.01, st)))
    d.poll(7)
    assert inp.imu_roll_rad.value == pytest.approx(0.1) and inp.imu_roll_rad.status == SampleStatus.DEVICE_ERROR
    assert d.stats.invalid_solution == 3
    port.write(S.build_frame(44, 0, S.encode_imu_short(3000, 0x3FF & ~S.IMU_GYRO_X_OK, (0, 0, 0), (1, 0, 0), 20)))
    d.poll(8)
    assert inp.imu_rate_rad_s.status == SampleStatus.DEVICE_ERROR
    port.write(S.build_frame(6, 0, b"\x00" * 10))  # too short
    d.poll(9)
    assert d.stats.too_short == 1
    port.close()


def test_configure_ack_and_nack():
    port = serial.serial_for_url("loop://", timeout=0)
    d = S.SbgDriver(port, Inputs())
    sent = []

    def device():  # a loop port echoes the command; answer it like a device would
        data = port.read(port.in_waiting)
        if data:
            sent.append(data)
            port.write(S.build_ack(S.CMD_OUTPUT_CONF, S.CLASS_CMD_0, 0))

    # the echoed command itself is parsed as a frame too; only the ACK completes the wait
    d.port = _Tap(port, device)
    d.configure(((6, 0, 1),), timeout_s=0.2)
    assert sent and S.build_output_conf(0, 6, 0, 1) in sent[0]
    port.close()


class _Tap:
    """Port wrapper that lets a fake device answer before the driver reads."""

    def __init__(self, port, device):
        self.port, self.device = port, device

    def write(self, data):
        self.port.write(data)
        self.device()

    @property
    def in_waiting(self):
        return self.port.in_waiting

    def read(self, n):
        return self.port.read(n)


def test_configure_raises_without_ack():
    port = serial.serial_for_url("loop://", timeout=0)
    d = S.SbgDriver(port, Inputs())
    with pytest.raises(S.SbgCommandError):
        d.configure(((6, 0, 1),), timeout_s=0.01, retries=2)
    port.close()


# EKF_QUAT (section 3.7): q = (0.5, -0.5, 0.5, 0.5), sigmas 2^-10, 2^-10, 2^-7 rad, status 0x08002CF4; the
# fw v3 payload adds MAG_DECL 2^-6 rad and MAG_INCL 1.0 rad (44 bytes). CRCs from an independent bitwise CRC.
QUAT_V2 = bytes.fromhex("ff5a0700240015cd5b070000003f000000bf0000003f0000003f0000803a0000803a0000003cf42c0008d81533")
QUAT_V3 = bytes.fromhex("ff5a07002c0015cd5b070000003f000000bf0000003f0000003f0000803a0000803a0000003cf42c0008"
                        "0000803c0000803f322533")


def test_ekf_quat_decodes_the_magnetic_fields_of_a_44_byte_payload():
    (m, c, p), = frames_of(QUAT_V3)
    assert len(p) == 44
    name, f = S.decode_payload(m, c, p)
    assert name == "EKF_QUAT" and f["ts_us"] == 123456789 and (f["q0"], f["q1"], f["q2"], f["q3"]) == (0.5, -0.5, 0.5, 0.5)
    assert (f["roll_acc_rad"], f["yaw_acc_rad"], f["solution_mode"]) == (2.0**-10, 2.0**-7, 4)
    assert (f["mag_decl_rad"], f["mag_incl_rad"]) == (2.0**-6, 1.0)
    (m, c, p), = frames_of(QUAT_V2)
    name, f2 = S.decode_payload(m, c, p)
    assert len(p) == 36 and "mag_decl_rad" not in f2 and f2["q1"] == -0.5
    assert S.decode_payload(m, c, p[:35]) is None  # below the minimum length


def test_output_conf_answer_decodes_as_the_configuration():
    # the answer to a get has the set's 5-byte form: port A, EKF_EULER (6, class 0), mode 1 (200 Hz)
    (m, c, p), = frames_of(bytes.fromhex("ff5a1e1005000006000100d8dd33"))
    assert S.decode_payload(m, c, p) == ("OUTPUT_CONF", {"port": 0, "msg": 6, "class": 0, "mode": 1})
    (m, c, p), = frames_of(bytes.fromhex("ff5a1e100300000600443833"))
    assert S.decode_payload(m, c, p) == ("OUTPUT_CONF_GET", {"port": 0, "msg": 6, "class": 0})
