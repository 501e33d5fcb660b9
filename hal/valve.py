"""Proportional valve driver: sends VALVE_CMD (E2E protected), decodes VALVE_STATUS into the Inputs.

Status: ``SpoolActual`` -> ``inputs.valve_spool`` (fraction -1..1); the device state and fault bits ->
``inputs.link.valve_enabled`` / ``valve_fault``. The command never carries NaN: a non-finite ``u_v`` is
sent as 0 V with the enable dropped.

Command echo (CiA 408 style, one commander): the valve reports in ``CmdCounterEcho`` the E2E counter of
the last VALVE_CMD it accepted. A status frame disagrees with what this driver sent when its echo is not
one of the last ``ECHO_RECENT`` counters sent (12 ms of commands: the status is at most one status period
plus the bus latency behind), when its echo did not move although at least ``ECHO_MOVE_MIN`` commands went
out since the previous status (a frozen echo would otherwise match one status in two or three: the counter
wraps every 30 ms), or when it reports the stage enabled while each of the recent commands said disabled
(a valve following someone else, or one that ignores the disable). Each such frame is counted
(``link.valve_echo_errors``); ``link.valve_echo_fault`` (the supervisor's VALVE_ECHO, critical) is set
while ``ECHO_BAD_OF_LAST`` of the last ``ECHO_WINDOW`` status frames disagreed: a disagreement lasting
beyond 3 status frames (30 ms at the DBC's 10 ms) in a window of 5 (50 ms); one late status never trips
it, and a valve that follows another commander is seen within about 50 ms. Echo 15 (no command accepted
yet) disagrees once ``ECHO_GRACE_US`` of commands have gone out. ``set_echo_tolerance(late_us)`` widens the
window for a link whose status frames may arrive that late (boomctl: half the calibration's valve-status
timeout; at most 14 counters, the most a 0..14 counter tells apart; the move rule at half of it).

By hand: ``bus = hal.bus.open_bus("interface=virtual,channel=sil")``; ``d = ValveDriver(inputs)``;
``d.send_command(bus, command, now_us)``; feed received frames to ``d.handlers()[0x130](msg.data, now_us)``.
"""

from __future__ import annotations

import math

import can

from firmware.records import Inputs, SampleStatus, ValveCommand
from hal import protocol as P
from hal.bus import Frame
from hal.candriver import CanDriver, accept
from hal.e2e import E2ESender

_ST = P.VALVE_STATUS
_I_SPOOL = _ST.index("SpoolActual")
_I_STATE = _ST.index("State")
_I_ENABLED = _ST.index("Enabled")
_I_FAULTS = _ST.index("FaultBits")
_SPOOL_LO, _SPOOL_HI = _ST.lo[_I_SPOOL], _ST.hi[_I_SPOOL]
_STATE_HI = _ST.hi[_I_STATE]
_U_LO = P.VALVE_CMD.lo[P.VALVE_CMD.index("SpoolSetpoint")]
_U_HI = P.VALVE_CMD.hi[P.VALVE_CMD.index("SpoolSetpoint")]
_I_ECHO = _ST.index("CmdCounterEcho")
ECHO_RECENT = 6  # the echo must be one of the last 6 counters sent (12 ms of VALVE_CMD at 2 ms)
ECHO_RECENT_MAX = 14  # a 0..14 alive counter tells at most 14 consecutive frames apart
ECHO_WINDOW = 5  # status frames judged together
ECHO_BAD_OF_LAST = 3  # VALVE_ECHO while this many of the last ECHO_WINDOW status frames disagreed
ECHO_GRACE_US = 50_000  # after the first command: the valve's E2E state machine and first status
ECHO_MOVE_MIN = 2  # commands sent between two status frames after which the echo must have moved


class ValveDriver(CanDriver):
    def __init__(self, inputs: Inputs) -> None:
        super().__init__(inputs)
        self._spool = inputs.valve_spool
        self.state = P.VALVE_STATE_NOT_READY
        self.fault_bits = 0
        self.status = self._add_rx(_ST, self._on_status, (inputs.valve_spool,))
        self._sender = E2ESender(P.VALVE_CMD.data_id)
        self._msg = Frame(arbitration_id=P.VALVE_CMD.frame_id, is_extended_id=False,
                                data=bytearray(P.VALVE_CMD.length))
        self._values = [0, 0, 0, 0.0, 0, 0]
        # the last ECHO_RECENT counters and enables sent (a ring), and the verdicts of the last status frames
        self.echo_recent = ECHO_RECENT
        self.echo_move_min = ECHO_MOVE_MIN
        self._sent_ctr = [-1] * ECHO_RECENT
        self._sent_en = [False] * ECHO_RECENT
        self._sent_pos = 0
        self._first_sent_us = -1
        self._verdicts = [False] * ECHO_WINDOW  # True: that status frame disagreed
        self._v_pos = 0
        self._v_bad = 0
        self.echo_mismatches = 0  # status frames whose echo was not a recent counter of ours, or did not move
        self._sent_n = 0  # commands sent (successfully)
        self._echo_prev = -1
        self._sent_n_prev = 0
        self.enabled_when_disabled = 0  # status frames enabled while every recent command said disabled

    def _on_status(self, v, now_us: int) -> bool:
        state = v[_I_STATE]
        faults = v[_I_FAULTS]
        link = self.link
        if state > _STATE_HI:
            # undefined state word: the device is not trustworthy
            link.valve_fault = True
            link.valve_enabled = False
            self.stats.device_errors += 1
            self._spool.reject(SampleStatus.DEVICE_ERROR)
            return False
        self.state = state
        self.fault_bits = faults
        enabled = bool(v[_I_ENABLED])
        link.valve_enabled = enabled
        link.valve_fault = faults != 0 or state == P.VALVE_STATE_FAULT
        self._judge_echo(int(v[_I_ECHO]), enabled, now_us)
        if accept(self._spool, v[_I_SPOOL], _SPOOL_LO, _SPOOL_HI, now_us):
            return True
        self.stats.range_errors += 1
        return False

    def set_echo_tolerance(self, late_us: int) -> None:
        """Accept status frames whose echo is up to ``late_us`` of commands old (before the first command)."""
        n = int(late_us) // max(1, P.VALVE_CMD.cycle_us)
        self.echo_recent = max(ECHO_RECENT, min(ECHO_RECENT_MAX, n))
        self.echo_move_min = max(ECHO_MOVE_MIN, self.echo_recent // 2)
        self._sent_ctr = [-1] * self.echo_recent
        self._sent_en = [False] * self.echo_recent
        self._sent_pos = 0

    def _judge_echo(self, echo: int, enabled: bool, now_us: int) -> None:
        if self._first_sent_us < 0:
            return  # nothing sent yet: nothing to echo
        ctrs = self._sent_ctr
        bad = False
        if echo == P.CMD_COUNTER_ECHO_NONE:
            bad = now_us - self._first_sent_us > ECHO_GRACE_US
        elif echo not in ctrs:
            bad = True
        elif echo == self._echo_prev and self._sent_n - self._sent_n_prev >= self.echo_move_min:
            bad = True  # the echo stands still while our counter ran on
        self._echo_prev = echo
        self._sent_n_prev = self._sent_n
        if bad:
            self.echo_mismatches += 1
        if enabled and not any(self._sent_en) and ctrs[-1] >= 0:
            self.enabled_when_disabled += 1
            bad = True
        vs = self._verdicts
        i = self._v_pos
        self._v_bad += (1 if bad else 0) - (1 if vs[i] else 0)
        vs[i] = bad
        self._v_pos = (i + 1) % ECHO_WINDOW
        lk = self.link
        if bad:
            lk.valve_echo_errors += 1
        lk.valve_echo_fault = self._v_bad >= ECHO_BAD_OF_LAST

    def encode_command(self, command: ValveCommand) -> bytearray:
        """Fill the preallocated VALVE_CMD frame (E2E header included) and return its data buffer."""
        u = command.u_v
        enable = bool(command.enable)
        if not math.isfinite(u):
            u, enable = 0.0, False
        u = _U_LO if u < _U_LO else _U_HI if u > _U_HI else u
        vals = self._values
        vals[3] = u
        vals[4] = 1 if enable else 0
        vals[5] = P.CONTROL_MODE_ACTIVE if enable else P.CONTROL_MODE_DISABLED
        data = self._msg.data
        P.VALVE_CMD.encode_into(data, vals)
        self._sender.protect(data)
        return data

    def send_command(self, bus: can.BusABC, command: ValveCommand, now_us: int) -> bool:
        """Send one VALVE_CMD; a send failure is counted, never raised."""
        data = self.encode_command(command)
        try:
            bus.send(self._msg, timeout=0)
        except (can.CanError, OSError):
            self.stats.send_failures += 1
            self.link.send_failures += 1
            return False
        i = self._sent_pos
        self._sent_ctr[i] = data[1] & 0x0F
        self._sent_en[i] = self._values[4] == 1
        self._sent_pos = (i + 1) % self.echo_recent
        self._sent_n += 1
        if self._first_sent_us < 0:
            self._first_sent_us = now_us
        return True
