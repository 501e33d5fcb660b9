"""The HAL the application polls: CAN drivers + SBG serial driver behind ``poll`` and ``send``.

One tick (architecture.md): ``hal.poll(now_us)`` drains the received CAN frames (``bus.recv(0)``, at most
``RX_BUDGET`` per tick) and the serial bytes into ``inputs``; ``core.tick(now_us)``; ``hal.send(command, telemetry, now_us)`` sends
VALVE_CMD every 2 ms, CTRL_STATUS and CTRL_STATUS2 (the operator nonce, why the last request was refused,
the test stroke, a summary of the E2E receivers) every 100 ms and a DTC frame on fault-flag changes (at most one per
100 ms), all at the DBC's cycle times. Nothing raises on bad input: send failures, error frames,
unknown IDs and bus-off are counted in ``hal.stats`` and folded into ``inputs.link``.

One commander: the controller's bus handle receives every frame on the bus but its own (python-can's
``receive_own_messages`` and SocketCAN's ``CAN_RAW_RECV_OWN_MSGS`` are off by default, and python-can-remote
gives each client a bus of its own on the server), so any received frame with one of the controller's own
transmit identifiers (``OWN_TX_IDS``: VALVE_CMD, CTRL_STATUS, CTRL_STATUS2, DTC, LIFT_REQ) was sent by
another node: a second commander. It is counted (``link.foreign_frames``, ``foreign`` per id in
``counters()``) and ``link.foreign_sender`` is set (the supervisor's FOREIGN_SENDER, critical: SAFE, valve
disabled, the hardware watchdog then cuts a valve that still follows the other node) until
``FOREIGN_HOLD_US`` passed without one. A bus that does return our own frames would make every one of
them foreign: ``Hal`` refuses it (``ValueError`` naming the option).
"""

from __future__ import annotations

import socket
from typing import Any

import can

from firmware.records import Inputs, ValveCommand
from hal import protocol as P
from hal.bus import Frame, tick_io
from hal.candriver import DriverStats
from hal.e2e import E2ESender, E2ESmState
from hal.ionode import IoNodeDriver
from hal.lift import LIFT_REQ, LiftDriver
from hal.operator import OperatorDriver
from hal.sbg import SbgDriver
from hal.ultrasonic import UltrasonicDriver
from hal.valve import ValveDriver

# Receive budget per tick (frames): bounds the tick's work under a babbling-node flood. A saturated
# 500 kbit/s bus carries about 4 frames per ms (8-byte standard frames, 111-135 bit times), so 32 is over
# 8 ms of a full bus: never reached in steady state on a CAN bus, only when a backlog queued up (after the
# process was held, or on a transport with no bit rate). Frames beyond it wait in the socket buffer for
# the next tick (where the kernel drops the excess once that is full). A poll that stops at the budget is
# a receive overrun, as a CAN controller's RX FIFO overflow (SocketCAN reports that as an error frame,
# CAN_ERR_CRTL_RX_OVERFLOW): counted (``rx_budget_hits``) and folded into ``link.error_frames``, so the
# supervisor's bus-error rate monitor (error_frames_max in ~100 ms) ends a sustained overload, in which
# the frames behind the backlog arrive ever later while still looking fresh. The backlog after a stall
# drains in a poll or two. The HAL drops and counts (``unknown_ids``) every frame no driver handles.
RX_BUDGET = 32
_STATE_CHECK_US = 100_000
STATUS2_EVENT_US = 10_000  # CTRL_STATUS2 also goes out when the operator nonce changed, at most this often
FOREIGN_HOLD_US = 1_000_000  # link.foreign_sender stays set this long after the last foreign frame
OWN_TX_IDS = tuple(P.CODECS[n].frame_id for n in ("VALVE_CMD", "CTRL_STATUS", "CTRL_STATUS2", "DTC", "LIFT_REQ")
                   if n in P.CODECS)

# DTC failure mode identifiers (J1939 FMI) by firmware.records.Fault bit index
_FMI_BY_BIT = {0: 9, 1: 9, 2: 9, 3: 9, 4: 9, 5: 9, 6: 2, 7: 19, 8: 12, 12: 19, 13: 19, 17: 12, 18: 19, 19: 19,
               26: 9, 27: 19, 28: 12}
DTC_BASE = 0x100
_SM_VALID = E2ESmState.VALID
_CS = P.CTRL_STATUS
_S_MODE, _S_SAT, _S_BUSOFF = _CS.index("Mode"), _CS.index("Saturated"), _CS.index("BusOff")
_S_OPREF, _S_FAULTS, _S_TICK = _CS.index("OpRefused"), _CS.index("Faults"), _CS.index("TickCount")
_C2 = P.CTRL_STATUS2
_S2_NONCE, _S2_REFUSE, _S2_TS = _C2.index("Nonce"), _C2.index("RefuseReason"), _C2.index("TestStroke")
_S2_NOTVALID, _S2_JUMPS, _S2_TIMEOUTS = _C2.index("E2eNotValid"), _C2.index("E2eJumps"), _C2.index("E2eTimeouts")


def _refuse_own_loopback(bus) -> None:
    """The one-commander check needs a handle that does not receive its own frames (module doc)."""
    if bus is None:
        return
    own = bool(getattr(bus, "receive_own_messages", False))  # python-can's virtual bus keeps the option
    sock = getattr(bus, "socket", None)  # SocketCAN: ask the kernel (python-can-remote's is a TCP socket)
    af_can = getattr(socket, "AF_CAN", None)
    if not own and af_can is not None and getattr(sock, "family", None) == af_can:
        try:
            own = bool(sock.getsockopt(getattr(socket, "SOL_CAN_RAW", 101), 4))  # CAN_RAW_RECV_OWN_MSGS
        except (OSError, TypeError, ValueError):
            own = False
    if own:
        raise ValueError("the controller's CAN bus receives its own frames (receive_own_messages=True): every "
                         "VALVE_CMD it sends would look like a second commander; open it without that option")


class Hal:
    def __init__(self, bus: can.BusABC, serial_port, inputs: Inputs) -> None:
        self.bus = bus
        self.inputs = inputs
        self.link = inputs.link
        self.valve = ValveDriver(inputs)
        self.lift = LiftDriver()  # LIFT_REQ to the main lift (ValveCommand.lift)
        self.ionode = IoNodeDriver(inputs)
        self.ultrasonic = UltrasonicDriver(inputs)
        self.operator = OperatorDriver(inputs)  # the cab terminal's OPERATOR_CMD
        self.sbg = SbgDriver(serial_port, inputs) if serial_port is not None else None
        self.drivers = (self.valve, self.ionode, self.ultrasonic, self.operator)
        self.stats = DriverStats()  # bus-level: frames, unknown_ids, bus_errors, bus_off, send_failures
        self.foreign = 0  # frames with one of our own TX IDs sent by another node (masquerade)
        self.foreign_by_id: dict[int, int] = {i: 0 for i in OWN_TX_IDS}
        self.foreign_last_us = -1
        _refuse_own_loopback(bus)
        self.rx_budget_hits = 0  # polls that stopped at RX_BUDGET with frames possibly still waiting
        self.rx_max_per_poll = 0  # most frames handled in one poll (<= RX_BUDGET)
        self._dispatch: dict[int, Any] = {}
        for d in self.drivers:
            self._dispatch.update(d.handlers())
        for fid in OWN_TX_IDS:
            self._dispatch[fid] = self._foreign_handler(fid)
        self._next_cmd_us = -1
        self._next_status_us = -1
        self._next_dtc_us = -1
        self._next_state_us = 0
        self._cmd_period = P.VALVE_CMD.cycle_us
        self._next_lift_us = -1
        self._lift_period = LIFT_REQ.cycle_us
        self._status_period = P.CTRL_STATUS.cycle_us
        self._dtc_period = P.DTC.cycle_us
        self._status_sender = E2ESender(P.CTRL_STATUS.data_id)
        self._status_msg = Frame(arbitration_id=P.CTRL_STATUS.frame_id, is_extended_id=False,
                                       data=bytearray(P.CTRL_STATUS.length))
        self._status_vals = [0] * len(P.CTRL_STATUS.names)
        self._status2_sender = E2ESender(_C2.data_id)
        self._status2_msg = Frame(arbitration_id=_C2.frame_id, is_extended_id=False, data=bytearray(_C2.length))
        self._status2_vals = [0] * len(_C2.names)
        self._status2_us = -STATUS2_EVENT_US
        self._nonce_sent = -1
        # the E2E receivers summarised in CTRL_STATUS2 (bit order of its E2eNotValid)
        self._e2e_rx = (self.ionode.cyl, self.ionode.press, self.valve.status, self.operator.cmd)
        self._dtc_msg = Frame(arbitration_id=P.DTC.frame_id, is_extended_id=False,
                                    data=bytearray(P.DTC.length))
        self._dtc_vals: list[float] = [0, 0, 0, 0, 0.0]
        self._dtc_reported = 0
        self.dtc_occurrences = [0] * 32
        self.tap = None  # optional callable(msg, now_us, tx): a recorder's view of every frame in and out
        self._tx_us = 0
        self._io_bus: Any = None  # the bus _recv0/_send0 belong to (a test may swap hal.bus)
        self._recv0: Any = None
        self._send0: Any = None

    def _io(self, bus):
        """The tick's receive and send calls for ``bus`` (hal.bus.tick_io: one system call each on SocketCAN)."""
        if bus is not self._io_bus:
            self._io_bus = bus
            self._recv0, self._send0 = tick_io(bus)
        return self._recv0, self._send0

    # -- receive --
    def _foreign_handler(self, frame_id: int):
        def on_foreign(data, now_us: int) -> None:
            self.foreign += 1
            self.foreign_by_id[frame_id] += 1
            self.foreign_last_us = now_us
            lk = self.link
            lk.foreign_frames += 1
            lk.foreign_sender = True
        return on_foreign

    def dispatch(self, msg: can.Message, now_us: int) -> None:
        """Route one received frame (no python-can transport involved: the bench feeds this directly)."""
        # No is_rx filter: python-can delivers a bus's own frames only with receive_own_messages (never
        # set here), and its socketcan backend marks every frame from another local socket is_rx=False
        # (the kernel flags local traffic MSG_DONTROUTE), so on vcan such a filter drops everything.
        st = self.stats
        st.frames += 1
        if msg.is_error_frame:
            st.bus_errors += 1
            self.link.error_frames += 1
            if msg.arbitration_id & P.CAN_ERR_BUSOFF:
                st.bus_off += 1
                self.link.bus_off = True  # latched: no automatic recovery
            return
        h = None if (msg.is_extended_id or msg.is_remote_frame or msg.is_fd) else self._dispatch.get(
            msg.arbitration_id)
        if h is None:
            st.unknown_ids += 1
            self.link.unknown_ids += 1
            return
        h(msg.data, now_us)

    def poll(self, now_us: int) -> int:
        """Drain CAN frames and serial bytes into ``inputs``; returns the number of CAN frames handled."""
        bus = self.bus
        dispatch = self.dispatch
        n = 0
        if bus is not None:
            recv = self._io(bus)[0]
            while n < RX_BUDGET:
                try:
                    msg = recv()
                except (can.CanError, OSError, ValueError):
                    self.stats.bus_errors += 1
                    self.link.error_frames += 1
                    break
                if msg is None:
                    break
                if self.tap is not None:
                    self.tap(msg, now_us, False)
                dispatch(msg, now_us)
                n += 1
            else:
                self.rx_budget_hits += 1
                self.link.error_frames += 1
            if n > self.rx_max_per_poll:
                self.rx_max_per_poll = n
            if now_us >= self._next_state_us:
                self._next_state_us = now_us + _STATE_CHECK_US
                self._check_state()
        if self.link.foreign_sender and now_us - self.foreign_last_us > FOREIGN_HOLD_US:
            self.link.foreign_sender = False
        if self.sbg is not None:
            self.sbg.poll(now_us)
        for d in self.drivers:
            d.check_timeouts(now_us)
        return n

    def _check_state(self) -> None:
        try:
            state = self.bus.state
        except (NotImplementedError, can.CanError, OSError, AttributeError):
            return
        if state == can.BusState.ERROR and not self.link.bus_off:
            self.stats.bus_off += 1
            self.link.bus_off = True

    # -- transmit --
    def _send(self, msg: can.Message) -> bool:
        try:
            self._io(self.bus)[1](msg)
        except (can.CanError, OSError, ValueError):
            self.stats.send_failures += 1
            self.link.send_failures += 1
            return False
        if self.tap is not None:
            self.tap(msg, self._tx_us, True)
        return True

    @staticmethod
    def _due(now_us: int, nxt: int, period: int) -> int:
        """Next deadline if a frame is due now, else -1. Absolute cadence; resync after a long stall."""
        if nxt < 0 or now_us - nxt >= period:
            return now_us + period
        if now_us >= nxt:
            return nxt + period
        return -1

    def send(self, command: ValveCommand, telemetry, now_us: int) -> None:
        self._tx_us = now_us
        nxt = self._due(now_us, self._next_cmd_us, self._cmd_period)
        if nxt >= 0:
            self._next_cmd_us = nxt
            if self.valve.send_command(self.bus, command, now_us) and self.tap is not None:
                self.tap(self.valve._msg, now_us, True)
        nxt = self._due(now_us, self._next_lift_us, self._lift_period)
        if nxt >= 0:
            self._next_lift_us = nxt
            if self.lift.send_request(self.bus, command.lift):
                if self.tap is not None:
                    self.tap(self.lift.msg, now_us, True)
            else:
                self.stats.send_failures += 1
                self.link.send_failures += 1
        if telemetry is None:
            return
        nxt = self._due(now_us, self._next_status_us, self._status_period)
        if nxt >= 0:
            self._next_status_us = nxt
            v = self._status_vals
            v[_S_MODE] = int(telemetry.mode)
            v[_S_SAT] = 1 if telemetry.saturated else 0
            v[_S_BUSOFF] = 1 if self.link.bus_off else 0
            v[_S_OPREF] = 1 if telemetry.op_refused else 0
            v[_S_FAULTS] = int(telemetry.faults) & 0xFFFFFFFF
            v[_S_TICK] = telemetry.tick_count & 0xFF
            data = self._status_msg.data
            P.CTRL_STATUS.encode_into(data, v)
            self._status_sender.protect(data)
            self._send(self._status_msg)
            self._send_status2(telemetry, now_us)
        elif getattr(telemetry, "op_nonce", 0) != self._nonce_sent and now_us - self._status2_us >= STATUS2_EVENT_US:
            self._send_status2(telemetry, now_us)  # a fresh nonce goes out at once (after an ARM/RESET)
        changed = (int(telemetry.faults) ^ self._dtc_reported) & 0xFFFFFFFF
        if changed and now_us >= self._next_dtc_us:
            self._next_dtc_us = now_us + self._dtc_period
            bit = changed & -changed
            idx = bit.bit_length() - 1
            active = bool(int(telemetry.faults) & bit)
            if active:
                self.dtc_occurrences[idx] = min(255, self.dtc_occurrences[idx] + 1)
            dv = self._dtc_vals
            dv[0] = DTC_BASE + idx
            dv[1] = _FMI_BY_BIT.get(idx, 31)
            dv[2] = 1 if active else 0
            dv[3] = self.dtc_occurrences[idx]
            dv[4] = now_us * 1e-6
            P.DTC.encode_into(self._dtc_msg.data, dv)
            if self._send(self._dtc_msg):
                self._dtc_reported ^= bit

    def _send_status2(self, telemetry, now_us: int) -> None:
        """CTRL_STATUS2: the operator nonce, why the last ARM/RESET was refused, the test stroke, and the E2E
        receivers' summary."""
        self._status2_us = now_us
        v2 = self._status2_vals
        self._nonce_sent = getattr(telemetry, "op_nonce", 0)
        v2[_S2_NONCE] = self._nonce_sent
        v2[_S2_REFUSE] = int(getattr(telemetry, "refuse_reason", 0))
        v2[_S2_TS] = int(getattr(telemetry, "test_stroke", 0))
        nv = jumps = tos = 0
        for i, ch in enumerate(self._e2e_rx):
            chk = ch.checker
            if chk.state != _SM_VALID:
                nv |= 1 << i
            jumps += chk.jumps
            tos += ch.timeouts
        v2[_S2_NOTVALID] = nv
        v2[_S2_JUMPS] = jumps & 0xFF
        v2[_S2_TIMEOUTS] = tos & 0xFF
        data = self._status2_msg.data
        _C2.encode_into(data, v2)
        self._status2_sender.protect(data)
        self._send(self._status2_msg)

    # -- reporting --
    def counters(self) -> dict:
        out = {"bus": self.stats.as_dict(), "foreign": self.foreign,
               "foreign_by_id": {P.BY_ID[i].name: n for i, n in self.foreign_by_id.items()},
               "rx": {"budget": RX_BUDGET, "budget_hits": self.rx_budget_hits, "max_per_poll": self.rx_max_per_poll}}
        out["valve"] = self.valve.stats.as_dict()
        out["ionode"] = self.ionode.stats.as_dict()
        out["ultrasonic"] = self.ultrasonic.stats.as_dict()
        out["operator"] = self.operator.stats.as_dict()
        out["e2e"] = {ch.codec.name: ch.e2e_counters() for d in self.drivers for ch in d.rx.values()
                      if ch.checker is not None}
        if self.sbg is not None:
            p = self.sbg.parser
            out["sbg"] = {**self.sbg.stats.as_dict(), "crc_errors": p.crc_errors, "etx_errors": p.etx_errors,
                          "bad_headers": p.bad_headers, "bytes_dropped": p.bytes_dropped}
        return out
