"""The whole C controller (firmware/c/ob_app.c through firmware.capp): frames and bytes in, frames out.

Frames are built with the project's codecs and E2E senders (hal.protocol, hal.e2e) and the IMU bytes with
hal.sbg's frame builders, as the emulators do; the C application decodes and checks them itself."""

from __future__ import annotations

import struct

import pytest

from firmware import calimage as CI
from firmware.params import defaults
from firmware.records import Fault, Mode
from hal import protocol as P
from hal import sbg as S
from hal.e2e import E2ESender

capp = pytest.importorskip("firmware.capp")

SOL_OK = 4 | S.SOL_ATTITUDE_VALID  # full-navigation mode, attitude valid


class Feeder:
    """The sensor side of a bench: every device's frames at its DBC cycle, and the IMU's bytes."""

    def __init__(self) -> None:
        self.snd = {c.frame_id: E2ESender(c.data_id) for c in (P.CYL_POS, P.PRESS, P.VALVE_STATUS,
                                                               P.OPERATOR_CMD) if c.data_id}
        self.us_ctr = 0
        self.imu_ts = 0
        self.nonce = 0  # the operator nonce read from the controller's CTRL_STATUS2 (firmware/nonce.py)
        self.echo = 15  # the valve's CmdCounterEcho: the counter of the last VALVE_CMD it took (15: none yet)

    def frame(self, codec, values) -> tuple[int, bytes]:
        data = codec.encode(values)
        if codec.frame_id in self.snd:
            self.snd[codec.frame_id].protect(data)
        return codec.frame_id, bytes(data)

    def frames(self, now_us: int, request: int = 0) -> list[tuple[int, bytes]]:
        k = now_us // 1000
        out = []
        if k % 2 == 0:
            out.append(self.frame(P.CYL_POS, [0, 0, 0, 0.09 + 1e-6 * (k % 5), 0]))
            out.append(self.frame(P.PRESS, [0, 0, 0, 3.5e6 + 1e3 * (k % 3), 5.0e6 + 1e3 * (k % 4), 0]))
        if k % 10 == 0:
            out.append(self.frame(P.VALVE_STATUS, [0, 0, 0, 0.0, 2, 0, 0, 0, self.echo]))
        if k % 20 == 0:
            self.us_ctr = (self.us_ctr + 1) % 16
            for c in (P.US_LEFT, P.US_RIGHT):
                out.append(self.frame(c, [0.8 + 0.001 * (k % 3), 0, self.us_ctr, 90]))
        if k % 100 == 0 or request:
            out.append(self.frame(P.OPERATOR_CMD, [0, 0, 0, request, 0, self.nonce]))
        return out

    def imu(self, now_us: int) -> bytes:
        if (now_us // 1000) % 5:
            return b""
        self.imu_ts += 5000
        d = 1e-5 * ((self.imu_ts // 5000) % 7)  # real sensors are never bit-identical (the stuck monitors)
        e = S.build_frame(S.LOG_EKF_EULER, 0, S.encode_ekf_euler(self.imu_ts, 0.001 + d, 0, 0, 0.001, 0.001, 0.01,
                                                                 SOL_OK))
        i = S.build_frame(S.LOG_IMU_SHORT, 0, S.encode_imu_short(self.imu_ts, S.IMU_ALL_OK, (0, 0, 9.81),
                                                                  (0.0005 + d, 0, 0), 25.0))
        return e + i


def run(app, feeder, t0_us: int, n: int, request_at: dict | None = None, step_us: int = 1000):
    out = []
    now = t0_us
    for _ in range(n):
        now += step_us
        app.rx(feeder.frames(now, (request_at or {}).get(now, 0)), now)
        app.rx_serial(feeder.imu(now), now)
        app.tick(now)
        sent = app.tx()
        for fid, data in sent:
            if fid == P.CTRL_STATUS2.frame_id:
                feeder.nonce = int(P.CTRL_STATUS2.decode_dict(data)["Nonce"])
            elif fid == P.VALVE_CMD.frame_id:
                feeder.echo = data[1] & 0x0F  # the valve follows this controller
        out.append((now, sent, app.kick))
    return now, out


def test_standby_then_armed_by_the_cab_frame_and_every_frame_well_formed():
    app = capp.CApp(defaults(), "vfpi")
    app.core.set_reference("hold")
    app.core.waive_test_stroke()  # no plant behind the feeder: the first ARM goes straight to ACTIVE
    f = Feeder()
    now, out = run(app, f, 0, 400)
    assert app.core.mode == Mode.STANDBY and app.core.telemetry.faults == 0, hex(app.core.telemetry.faults)
    assert out[-1][2] and app.stats.kicks > 300  # the watchdog serviced in STANDBY, on time
    ids = [fid for _, frames, _ in out for fid, _ in frames]
    assert ids.count(P.VALVE_CMD.frame_id) == 200 and ids.count(P.CTRL_STATUS.frame_id) == 4
    # the frames decode with the Python codecs, E2E checked with the Python checker
    from hal.e2e import E2EChecker, E2EStatus
    chk = E2EChecker(P.VALVE_CMD.data_id)
    for _, frames, _ in out:
        for fid, data in frames:
            if fid == P.VALVE_CMD.frame_id:
                assert chk.check(data) in (E2EStatus.OK,)
                v = P.VALVE_CMD.decode_dict(data)
                assert v["Enable"] == 0 and v["SpoolSetpoint"] == 0.0
    status = [d for _, frames, _ in out for fid, d in frames if fid == P.CTRL_STATUS.frame_id]
    assert P.CTRL_STATUS.decode_dict(status[-1])["Mode"] == Mode.STANDBY
    # an arm key press: NONE then ARM (an edge), acted on in the tick
    now, out = run(app, f, now, 300, request_at={now + 10_000: 0, now + 12_000: 1})
    assert app.core.mode == Mode.ACTIVE and app.enable
    cmd = [P.VALVE_CMD.decode_dict(d) for _, fr, _ in out for fid, d in fr if fid == P.VALVE_CMD.frame_id]
    assert cmd[-1]["Enable"] == 1 and cmd[-1]["ControlMode"] == P.CONTROL_MODE_ACTIVE


def test_late_tick_is_an_overrun_and_stops_the_watchdog():
    app = capp.CApp(defaults(), "vfpi")
    app.core.waive_test_stroke()  # no plant behind the feeder (the test stroke: tests/test_safety_sequences.py)
    f = Feeder()
    now, _ = run(app, f, 0, 400, request_at={300_000: 0, 302_000: 1})
    assert app.kick and app.core.mode == Mode.ACTIVE
    now += 4500  # the loop was held: this tick starts 3.5 periods after its deadline
    app.rx(f.frames(now), now)
    app.tick(now)
    assert not app.kick and app.stats.overruns == 1 and app.stats.missed_periods == 3
    assert app.core.telemetry.faults & Fault.OVERRUN and app.core.mode == Mode.SAFE
    nxt = app._lib.ob_app_next_deadline(app._ptr)
    assert nxt == now - 500 + 1000  # missed deadlines are not made up: the schedule skipped ahead


def test_receive_budget_error_frames_bus_off_and_foreign_frames():
    app = capp.CApp(defaults(), "nrcdc")
    flood = [(0x7F0, b"\0" * 8)] * 40
    assert app.rx(flood, 1000) == capp.RX_BUDGET  # the rest waits for the next tick
    app.tick(1000)
    link = app.core._cin.link
    assert link.error_frames == 1 and link.unknown_ids == 32  # a receive overrun, counted
    app.rx([(capp.CAN_ERR | 0x40, b"")], 2000)
    app.tick(2000)
    assert link.bus_off and link.error_frames == 2
    app.rx([(P.VALVE_CMD.frame_id, b"\0" * 8), (capp.CAN_EFF | P.CYL_POS.frame_id, b"\0" * 8)], 3000)
    app.tick(3000)
    assert link.unknown_ids == 33  # the 29-bit frame; our own VALVE_CMD from another node is a second commander
    assert link.foreign_frames == 1 and link.foreign_sender


def test_bad_input_counted_never_used():
    app = capp.CApp(defaults(), "nrcdc")
    f = Feeder()
    run(app, f, 0, 50)
    inp = app.core._cin
    n0 = inp.stroke_m.count
    bad_crc = bytearray(f.frame(P.CYL_POS, [0, 0, 0, 0.5, 0])[1])
    bad_crc[0] ^= 1
    app.rx([(P.CYL_POS.frame_id, bytes(bad_crc)), (P.CYL_POS.frame_id, b"\0" * 7)], 52_000)
    app.rx_serial(b"\xff\x5a" + bytes(range(40)) + b"garbage", 52_000)
    app.tick(52_000)
    assert inp.stroke_m.count == n0 and inp.stroke_m.value != 0.5
    assert inp.link.e2e_errors == 1 and inp.link.wrong_dlc == 1
    assert inp.link.serial_bytes_dropped > 0


def test_calibration_from_nv_and_a_refused_image():
    p = dict(defaults(), k3=44.0, tip_min_m=0.25)
    nv = capp.RamNv()
    assert nv.write(CI.to_image(p, machine="field")) == CI.ImageStatus.OK
    app = capp.CApp(None, "nrcdc")
    assert app.load_calibration(nv) == CI.ImageStatus.OK and app.cal_status == CI.ImageStatus.OK
    assert app.core._lib.ob_b_params(app.core._ptr)
    from firmware.ccore import CParams
    cp = CParams.from_address(app.core._lib.ob_b_params(app.core._ptr))
    assert cp.k3 == 44.0 and cp.tip_min_m == pytest.approx(0.25)
    # an image cut short in the one slot there is: refused, the defaults stay and ACTIVE is refused
    nv2 = capp.RamNv()
    img = bytearray(CI.to_image(p))
    img[-1] ^= 0xFF
    nv2.poke(0, 0, b"OBCS" + struct.pack("<I", 1))
    nv2.poke(0, 8, struct.pack("<I", capp.crc32(b"OBCS" + struct.pack("<I", 1))))
    nv2.poke(0, 12, bytes(img))
    app2 = capp.CApp(None, "nrcdc")
    assert app2.load_calibration(nv2) == CI.ImageStatus.CRC
    f = Feeder()
    _, out = run(app2, f, 0, 150)
    assert app2.core.telemetry.faults & Fault.PARAMS_INVALID
    assert not app2.core.arm()
    # the reason reaches the bus: DTC 0x200 + reason, FMI 13 (out of calibration), in the first tick
    dtc = [P.DTC.decode_dict(d) for _, fr, _ in out for fid, d in fr if fid == P.DTC.frame_id]
    assert dtc[0]["DtcCode"] == 0x200 + CI.ImageStatus.CRC and dtc[0]["Fmi"] == 13 and dtc[0]["Active"] == 1
    assert [d["DtcCode"] for d in dtc[1:]] == [0x100 + 16]  # then PARAMS_INVALID's own DTC, 100 ms later
    # a loaded image sends none
    _, out = run(app, Feeder(), 0, 150)
    assert not [d for _, fr, _ in out for fid, d in fr if fid == P.DTC.frame_id and d[1] >= 0x02]


def test_lift_request_sent_as_the_python_hal_sends_it():
    """ob_hal.c sends LIFT_REQ as hal/hal.py does (every 20 ms, E2E protected, byte for byte the Python
    LiftDriver's frame): NONE while the cab is there in STANDBY and ACTIVE, RAISE from the tick SAFE blocks the
    joint for LIFT_RAISE_US, then HOLD."""
    from firmware.core import LIFT_RAISE_US
    from firmware.records import LiftRequest
    from hal.lift import LIFT_REQ, LiftDriver
    app = capp.CApp(defaults(), "vfpi")  # tip_min_m kept (its hard limit 0.05; the feeder's tips are at 0.8 m)
    app.core.waive_test_stroke()  # no plant behind the feeder: the first ARM goes straight to ACTIVE
    f = Feeder()
    now, out = run(app, f, 0, 400, request_at={300_000: 0, 302_000: 1})
    assert app.core.mode == Mode.ACTIVE, app.core.arm_reason()
    now += 4500  # a held loop: OVERRUN, SAFE
    app.rx(f.frames(now), now)
    app.tick(now)
    t_safe = now
    out.append((now, app.tx(), app.kick))
    assert app.core.mode == Mode.SAFE
    now, more = run(app, f, now, LIFT_RAISE_US // 1000 + 400)
    py = LiftDriver()
    reqs = []
    for t, frames, _ in out + more:
        for fid, data in frames:
            if fid == LIFT_REQ.frame_id:
                r = int(LIFT_REQ.decode_dict(data)["Request"])
                assert bytes(py.encode(r)) == bytes(data), (t, r)
                reqs.append((t, r))
    assert len(reqs) >= (now // 1000) // 20 - 2  # 20 ms cadence (the held tick loses one)
    assert all(r == LiftRequest.NONE for t, r in reqs if t < t_safe)
    raise_ = [t for t, r in reqs if r == LiftRequest.RAISE]
    hold = [t for t, r in reqs if r == LiftRequest.HOLD]
    assert raise_ and raise_[0] - t_safe <= 20_000 and raise_[-1] - t_safe < LIFT_RAISE_US
    assert hold and hold[0] - t_safe >= LIFT_RAISE_US and all(t > raise_[-1] for t in hold)
