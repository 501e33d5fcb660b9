"""IMU over a pty whose kernel buffers fill (soak finding: under CPU contention the pty's flush to the
reader fell seconds behind, writes came back short, and the emulator dropped the untaken tail of a frame:
the stream was cut mid-frame, the driver counted ETX/CRC errors). Whatever the pty does not take must
stay frame-aligned: a gap, then clean frames again."""

from __future__ import annotations

import math

import serial

from firmware.records import Inputs
from hal.sbg import SbgDriver
from sim_target.faults import FaultKnob
from sim_target.sbg import Pty, SbgEmulator, wait_delivered


class _Model:
    def __init__(self) -> None:
        self.knob = FaultKnob()

    def measure(self, now_us: int) -> float:
        return 0.01 * math.sin(now_us * 1e-6) + 1e-9 * (now_us % 997)


class _Sensors:
    def __init__(self) -> None:
        self.imu_roll = _Model()
        self.imu_rate = _Model()


def test_full_pty_keeps_the_stream_frame_aligned():
    with Pty() as pty:
        port = serial.Serial(pty.path, 115200, timeout=0)
        try:
            emu = SbgEmulator(pty.master, _Sensors())
            inp = Inputs()
            drv = SbgDriver(port, inp)
            k = 0
            # nobody reads for up to 30 s of device time: the pty fills, writes come back short, then fail
            while emu.overflow_bytes == 0 and k < 30_000:
                k += 1
                emu.step(k * 1000)
            assert emu.overflow_bytes > 0, "the pty never filled"
            assert emu.pending_bytes <= emu.fifo_bytes
            # the reader catches up: everything it gets parses, and fresh frames keep coming
            euler0 = 0
            for i in range(3000):
                k += 1
                emu.step(k * 1000)
                wait_delivered(emu, drv, 0.2)
                drv.poll(k * 1000)
                if i == 1000:
                    euler0 = drv.stats.euler
            p = drv.parser
            assert (p.crc_errors, p.etx_errors, p.bad_headers) == (0, 0, 0), (p.crc_errors, p.etx_errors,
                                                                               p.bad_headers, p.bytes_dropped)
            assert p.bytes_dropped == 0
            assert drv.stats.euler - euler0 >= 390  # 200 Hz over the last 2 s
            assert k * 1000 - inp.imu_roll_rad.t_us <= 5000 and emu.pending_bytes == 0
        finally:
            port.close()
