"""The whole C controller (``firmware.capp.CApp``) on a python-can bus and a serial port, behind the
interface of ``hal.hal.Hal`` (``poll``, ``send``, ``tap``, ``stats``, the drivers' ``stats``, ``counters``),
so ``firmware.app.App``, the lockstep SIL and the recorder drive it unchanged.

``poll(now_us)`` reads at most ``RX_BUDGET`` frames from the bus (``recv(0)``) and what the serial port has
and hands them to the C application as octets (a receive error goes in as an error frame, as the Python HAL
counts it); the C tick (``core.tick``, through ``App.step``) decodes, checks, runs the core and queues its
frames; ``send(...)`` puts the queued frames on the bus and reports a failed send back to the application.
No decoding happens here: the C drivers, E2E receivers and sbgECom parser see every frame and byte.
"""

from __future__ import annotations

import ctypes

import can

from firmware.capp import CAN_EFF, CAN_ERR, CAN_RTR, RX_BUDGET, CApp
from hal.bus import Frame
from hal.candriver import DriverStats
from hal.sbg import READ_MIN, SbgStats


class CDriverStats(ctypes.Structure):
    """ob_drv_stats_t: the counters of hal.candriver.DriverStats, same names and order."""

    _fields_ = [(n, ctypes.c_uint32) for n in DriverStats.__slots__]

    def as_dict(self) -> dict[str, int]:
        return {n: int(getattr(self, n)) for n, _ in self._fields_}


class CSbgStats(ctypes.Structure):
    _fields_ = [(n, ctypes.c_uint32) for n in SbgStats.__slots__]

    def as_dict(self) -> dict[str, int]:
        return {n: int(getattr(self, n)) for n, _ in self._fields_}


class CSbgStream(ctypes.Structure):
    """ob_sbg_parser_t (ob_sbg.h): the parser's buffer and counters."""

    _fields_ = [("buf", ctypes.c_void_p), ("cap", ctypes.c_uint16), ("len", ctypes.c_uint16),  # type: ignore[assignment]
                ("pos", ctypes.c_uint16), ("max_payload", ctypes.c_uint16)] + [
        (n, ctypes.c_uint32) for n in ("frames", "crc_errors", "etx_errors", "bad_headers", "bytes_in", "bytes_dropped")]


class _Driver:
    __slots__ = ("stats",)

    def __init__(self, stats) -> None:
        self.stats = stats


class _Sbg:
    """What the recorder and the tools read of the SBG side: ``tap`` (a copy of every byte read), the
    driver's ``stats`` and the ``parser`` counters (the C structs)."""

    __slots__ = ("tap", "stats", "parser")

    def __init__(self, stats, parser) -> None:
        self.tap = None
        self.stats = stats
        self.parser = parser


class CAppHal:
    def __init__(self, bus: can.BusABC, serial_port, app: CApp) -> None:
        L = app._lib
        if (L.ob_b_sizeof_app(6) != ctypes.sizeof(CDriverStats) or L.ob_b_sizeof_app(8) != ctypes.sizeof(CSbgStats)
                or L.ob_b_sizeof_app(9) != ctypes.sizeof(CSbgStream)):
            raise RuntimeError("ctypes layout of ob_drv_stats_t / ob_sbg_stats_t / ob_sbg_stream_t differs from the "
                               "C structs")
        self.bus = bus
        self.port = serial_port
        self.app = app
        self.stats = CDriverStats.from_address(app.part(0))
        self.valve = _Driver(CDriverStats.from_address(app.part(1)))
        self.ionode = _Driver(CDriverStats.from_address(app.part(2)))
        self.ultrasonic = _Driver(CDriverStats.from_address(app.part(3)))
        self.operator = _Driver(CDriverStats.from_address(app.part(4)))
        self.sbg = _Sbg(CSbgStats.from_address(app.part(6)), CSbgStream.from_address(app.part(7))) \
            if serial_port is not None else None
        self.tap = None  # optional callable(msg, now_us, tx), as hal.hal.Hal.tap
        self._frames: list = []
        self._next_state_us = 0

    # -- receive --
    def poll(self, now_us: int) -> int:
        bus = self.bus
        frames = self._frames
        frames.clear()
        if bus is not None:
            while len(frames) < RX_BUDGET:
                try:
                    msg = bus.recv(0)
                except (can.CanError, OSError, ValueError):
                    frames.append((CAN_ERR, b""))  # counted as the Python HAL counts it: a bus error
                    break
                if msg is None:
                    break
                if self.tap is not None:
                    self.tap(msg, now_us, False)
                fid = msg.arbitration_id
                if msg.is_error_frame:
                    fid |= CAN_ERR
                elif msg.is_extended_id:
                    fid |= CAN_EFF
                if msg.is_remote_frame or msg.is_fd:
                    fid |= CAN_RTR  # not a frame of the DBC: counted unknown
                frames.append((fid, msg.data))
            self.app.rx(frames, now_us)
            if now_us >= self._next_state_us:  # the controller's error state, as hal.Hal._check_state reads it
                self._next_state_us = now_us + 100_000
                try:
                    state = bus.state
                except (NotImplementedError, can.CanError, OSError, AttributeError):
                    state = None
                if state == can.BusState.ERROR:
                    self.app.note_bus_state(True)
        port = self.port
        sbg = self.sbg
        if port is not None and sbg is not None:
            try:
                n = port.in_waiting
                data = port.read(n if n >= READ_MIN else READ_MIN) if n else b""
            except (OSError, ValueError, TypeError):
                sbg.stats.read_errors += 1
                data = b""
            if data:
                if sbg.tap is not None:
                    sbg.tap(data, now_us)
                self.app.rx_serial(data, now_us)
        return len(frames)

    # -- transmit --
    def send(self, command, telemetry, now_us: int) -> None:
        """Put the frames the C tick queued on the bus (``command`` and ``telemetry`` are the C core's own:
        the application formed the frames from them already)."""
        failed = False
        for fid, data in self.app.tx():
            msg = Frame(arbitration_id=fid & 0x1FFFFFFF, is_extended_id=bool(fid & CAN_EFF), data=data)
            try:
                self.bus.send(msg, timeout=0)
            except (can.CanError, OSError, ValueError):
                self.app.tx_failed(fid)
                failed = True
                continue
            if self.tap is not None:
                self.tap(msg, now_us, True)
        if failed:  # the Python mirror of the link (the seam log reads it after the send, as in hal.Hal)
            core = self.app.core
            core.inputs.link.send_failures = core._cin.link.send_failures

    # -- reporting --
    def counters(self) -> dict:
        count = self.app._lib.ob_b_app_hal_count
        ptr = self.app._ptr
        out = {"bus": self.stats.as_dict(), "foreign": int(count(ptr, 0)),
               "rx": {"budget": int(count(ptr, 4)), "budget_hits": int(count(ptr, 1)),
                      "max_per_poll": int(count(ptr, 2))}, "tx_dropped": int(count(ptr, 3)),
               "valve": self.valve.stats.as_dict(),
               "ionode": self.ionode.stats.as_dict(), "ultrasonic": self.ultrasonic.stats.as_dict(),
               "operator": self.operator.stats.as_dict(), "loop": {n: int(getattr(self.app.stats, n))
                                                                   for n, _ in self.app.stats._fields_}}
        if self.sbg is not None:
            p = self.sbg.parser
            out["sbg"] = {**self.sbg.stats.as_dict(), "crc_errors": p.crc_errors, "etx_errors": p.etx_errors,
                          "bad_headers": p.bad_headers, "bytes_dropped": p.bytes_dropped}
        return out
