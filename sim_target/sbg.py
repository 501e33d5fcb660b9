"""SBG Ellipse emulator: sbgECom EKF_EULER + IMU_SHORT at 200 Hz and STATUS at 1 Hz on a pty or file.

Frames are built with ``hal.sbg`` (the driver's own definitions). Roll from ``sensors.imu_roll``, roll rate
(gyro X) from ``sensors.imu_rate``; each knob's wire faults act on its log (``off``: not written;
``intermittent``: dropped with probability ``magnitude``; ``garbage``: random bytes of the frame's length).
Commands written by the driver are answered: OUTPUT_CONF set changes that log's rate and is ACKed;
OUTPUT_CONF get is answered with the 5-byte configuration [port, msg, class, mode]; a log the emulator
does not produce, or any other command, gets a NACK (INVALID_PARAMETER).

``legacy=True`` is an ELLIPSE on firmware <= 2.x (sbgECom <= 3.2): EKF_EULER without the magnetic fields
(32 bytes) and STATUS with UP_TIME but no CPU_USAGE (26 bytes; UP_TIME exists since sbgECom 1.7). Otherwise
fw v3: 40 and 27 bytes. COM_STATUS says port A valid with RX and TX OK (a clear TX_OK is a port A output
error, ``shared/docs/sbgecom_protocol.md`` section 3.1).

Injection hooks for the fault matrix: ``crc_error_frames = N`` (the next N frames carry a bad CRC),
``byte_loss = p`` (each frame loses one random byte with probability p), ``inject_garbage(n)`` (n random
bytes before the next frame). ``ts_offset_us`` starts the device clock elsewhere (e.g. near its 2^32 wrap).

By hand: ``pty = Pty(); emu = SbgEmulator(pty.master, sensors)``; the firmware opens ``pty.path`` with
pyserial like ``/dev/ttyUSB0``; call ``emu.step(now_us)`` every ms.
"""

from __future__ import annotations

import math
import os
import random
import tty

from hal import sbg as S
from sim_target.can_device import DROP, GARBAGE, Schedule, wire_action

SOLUTION_AHRS_OK = 2 | S.SOL_ATTITUDE_VALID | (1 << 27)  # AHRS, attitude valid, alignment valid
GENERAL_OK = 0x7F
COM_OK = S.COM_PORTA_VALID | S.COM_PORTA_RX_OK | S.COM_PORTA_TX_OK  # 0x61: port A in use, no saturation


class Pty:
    """A raw pseudo-terminal pair: the emulator writes ``master``, the driver opens ``path``."""

    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)  # no echo, no CR/LF translation: binary bytes pass unchanged
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)

    def close(self) -> None:
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class SbgEmulator:
    def __init__(self, out, sensors, *, seed: int = 0, legacy: bool = False, ts_offset_us: int = 0,
                 roll_acc_rad: float = math.radians(0.1)) -> None:
        self.out = out  # an int fd (pty master) or a file-like with write()
        self.sensors = sensors
        self.rng = random.Random(seed)
        self.legacy = legacy  # fw <= 2.x: 32-byte EKF_EULER, 26-byte STATUS (see the module docstring)
        self.ts_offset_us = ts_offset_us
        self.roll_acc_rad = roll_acc_rad
        self.solution_status = SOLUTION_AHRS_OK
        self.imu_status = S.IMU_ALL_OK
        self.crc_error_frames = 0
        self.byte_loss = 0.0
        self._garbage = 0
        self.frames = 0
        self.bytes_written = 0
        self.overflow_bytes = 0  # TX FIFO full (nobody reading): whole frames dropped
        self.fifo_bytes = 4096  # the emulated UART TX FIFO (bytes the pty has not taken yet)
        self._pending = bytearray()
        self.commands = 0
        self._start_us: int | None = None
        self._sched = {
            S.LOG_EKF_EULER: Schedule(S.MODE_PERIOD_MS[S.MODE_200HZ]),
            S.LOG_IMU_SHORT: Schedule(S.MODE_PERIOD_MS[S.MODE_200HZ]),
            S.LOG_STATUS: Schedule(S.MODE_PERIOD_MS[S.MODE_1HZ]),
        }
        self._mode = {S.LOG_EKF_EULER: S.MODE_200HZ, S.LOG_IMU_SHORT: S.MODE_200HZ, S.LOG_STATUS: S.MODE_1HZ}
        self._enabled = {k: True for k in self._sched}
        self.com_status = COM_OK
        self._rx = S.SbgParser(self._on_command)
        self._batch: list[bytes] = []  # the frames of one step, written with one syscall at its end

    def inject_garbage(self, n: int) -> None:
        self._garbage += n

    # -- commands from the driver --
    def _on_command(self, msg: int, cls: int, buf, off: int, length: int) -> None:
        if cls != S.CLASS_CMD_0:
            return
        self.commands += 1
        if msg == S.CMD_OUTPUT_CONF and length >= S.OUTPUT_CONF_SET.size:
            _port, log, log_cls, mode = S.OUTPUT_CONF_SET.unpack_from(buf, off)
            if log_cls == S.CLASS_LOG_ECOM_0 and log in self._sched and (mode == 0 or mode in S.MODE_PERIOD_MS):
                self._enabled[log] = mode != 0
                self._mode[log] = mode
                if mode:
                    self._sched[log].period_us = S.MODE_PERIOD_MS[mode]
                self._write(S.build_ack(msg, cls, 0))
            else:
                self._write(S.build_ack(msg, cls, 9))  # INVALID_PARAMETER
        elif msg == S.CMD_OUTPUT_CONF and length >= S.OUTPUT_CONF_GET.size:
            port, log, log_cls = S.OUTPUT_CONF_GET.unpack_from(buf, off)
            if log_cls == S.CLASS_LOG_ECOM_0 and log in self._mode:
                self._write(S.build_output_conf(port, log, log_cls, self._mode[log]))  # same id, 5-byte form
            else:
                self._write(S.build_ack(msg, cls, 9))
        else:
            self._write(S.build_ack(msg, cls, 9))

    def _read_commands(self) -> None:
        out = self.out
        try:
            if isinstance(out, int):
                data = os.read(out, 4096)
            elif hasattr(out, "in_waiting"):
                n = out.in_waiting
                data = out.read(n) if n else b""
            else:
                return
        except (BlockingIOError, InterruptedError):
            return
        except OSError:  # EIO once the slave side is closed
            return
        if data:
            self._rx.feed(data)

    # -- output --
    def _write(self, data: bytes) -> None:
        """Send bytes like the device's UART: what the pty does not take now stays in a bounded FIFO and
        goes first next time; when the FIFO is full, new frames are dropped whole (``overflow_bytes``).

        A pty takes less than offered when its kernel buffers are full (the reader, or the kernel's
        flush to the reader's side, is behind). Dropping the untaken tail of a frame, as this did before,
        cut frames in half: the driver then saw ETX/CRC errors (a serial-error fault) on top of the gap.
        """
        out = self.out
        if not isinstance(out, int):
            try:
                out.write(data)
                self.bytes_written += len(data)
            except OSError:
                self.overflow_bytes += len(data)
            return
        pend = self._pending
        if pend:
            if len(pend) + len(data) > self.fifo_bytes:
                self.overflow_bytes += len(data)  # FIFO full: these frames are lost whole
            else:
                pend += data
            data = bytes(pend)
            pend.clear()
        try:
            n = os.write(out, data)
        except (BlockingIOError, InterruptedError):
            n = 0
        except OSError:  # EIO: no reader side open; keep the FIFO bounded, as above
            n = 0
        self.bytes_written += n
        if n < len(data):
            pend += data[n:]

    def retarget(self, out) -> None:
        """Write to ``out`` from now on; the FIFO's bytes belonged to the old link and are dropped."""
        self.out = out
        self.overflow_bytes += len(self._pending)
        self._pending.clear()

    @property
    def pending_bytes(self) -> int:
        """Bytes in the emulated TX FIFO that the pty has not taken yet."""
        return len(self._pending)

    def _emit(self, frame: bytes, knob, now_us: int) -> None:
        action = wire_action(knob, now_us * 1e-6, self.rng)
        if action == DROP:
            return
        if action == GARBAGE:
            frame = bytes(self.rng.getrandbits(8) for _ in range(len(frame)))
        elif self.crc_error_frames > 0:
            self.crc_error_frames -= 1
            b = bytearray(frame)
            b[-3] ^= 0xA5
            frame = bytes(b)
        if self.byte_loss > 0 and self.rng.random() < self.byte_loss:
            k = self.rng.randrange(len(frame))
            frame = frame[:k] + frame[k + 1:]
        if self._garbage:
            frame = bytes(self.rng.getrandbits(8) for _ in range(self._garbage)) + frame
            self._garbage = 0
        self.frames += 1
        self._batch.append(frame)

    def step(self, now_us: int) -> None:
        self._read_commands()
        if self._start_us is None:
            self._start_us = now_us
        ts = (now_us + self.ts_offset_us) & 0xFFFFFFFF
        s = self.sensors
        sch = self._sched
        if self._enabled[S.LOG_EKF_EULER] and sch[S.LOG_EKF_EULER].due(now_us):
            roll = s.imu_roll.measure(now_us)
            mag = None if self.legacy else 0.0
            p = S.encode_ekf_euler(ts, roll, 0.0, 0.0, self.roll_acc_rad, self.roll_acc_rad, math.radians(5.0),
                                   self.solution_status, mag, None if self.legacy else 1.0)
            self._emit(S.build_frame(S.LOG_EKF_EULER, S.CLASS_LOG_ECOM_0, p), s.imu_roll.knob, now_us)
        if self._enabled[S.LOG_IMU_SHORT] and sch[S.LOG_IMU_SHORT].due(now_us):
            rate = s.imu_rate.measure(now_us)
            p = S.encode_imu_short(ts, self.imu_status, (0.0, 0.0, -9.80665), (rate, 0.0, 0.0), 30.0)
            self._emit(S.build_frame(S.LOG_IMU_SHORT, S.CLASS_LOG_ECOM_0, p), s.imu_rate.knob, now_us)
        if self._enabled[S.LOG_STATUS] and sch[S.LOG_STATUS].due(now_us):
            up = (now_us - self._start_us) // 1_000_000
            p = S.encode_status(ts, GENERAL_OK, 0, self.com_status, 0, up, None if self.legacy else 5)
            self._emit(S.build_frame(S.LOG_STATUS, S.CLASS_LOG_ECOM_0, p), None, now_us)
        batch = self._batch
        if batch:  # one write per step: same bytes in the same millisecond, half the pty wake-ups
            self._write(batch[0] if len(batch) == 1 else b"".join(batch))
            batch.clear()


def wait_delivered(emu: SbgEmulator, driver, timeout_s: float = 0.05) -> bool:
    """Lockstep helper: wait until every byte the emulator wrote is readable on the driver's port.

    A pty hands bytes to the slave side from a kernel worker, so right after ``os.write`` they may not be
    readable yet; running faster than real time, that lag would become simulated latency and make runs
    non-deterministic. Call this between ``emu.step`` and ``hal.poll``. Returns False on timeout.
    """
    import time

    port = driver.port
    target = emu.bytes_written
    deadline = time.monotonic() + timeout_s
    while driver.parser.bytes_in + port.in_waiting < target:
        if time.monotonic() > deadline:
            return False
        time.sleep(0)
    return True
