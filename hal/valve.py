"""Proportional valve driver: sends VALVE_CMD (E2E protected), decodes VALVE_STATUS into the Inputs.

Status: ``SpoolActual`` -> ``inputs.valve_spool`` (fraction -1..1); the device state and fault bits ->
``inputs.link.valve_enabled`` / ``valve_fault``. The command never carries NaN: a non-finite ``u_v`` is
sent as 0 V with the enable dropped.

By hand: ``bus = hal.bus.open_bus("interface=virtual,channel=sil")``; ``d = ValveDriver(inputs)``;
``d.send_command(bus, command, now_us)``; feed received frames to ``d.handlers()[0x130](msg.data, now_us)``.
"""

from __future__ import annotations

import math

import can

from firmware.records import Inputs, SampleStatus, ValveCommand
from hal import protocol as P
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


class ValveDriver(CanDriver):
    def __init__(self, inputs: Inputs) -> None:
        super().__init__(inputs)
        self._spool = inputs.valve_spool
        self.state = P.VALVE_STATE_NOT_READY
        self.fault_bits = 0
        self.status = self._add_rx(_ST, self._on_status, (inputs.valve_spool,))
        self._sender = E2ESender(P.VALVE_CMD.data_id)
        self._msg = can.Message(arbitration_id=P.VALVE_CMD.frame_id, is_extended_id=False,
                                data=bytearray(P.VALVE_CMD.length))
        self._values = [0, 0, 0, 0.0, 0, 0]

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
        link.valve_enabled = bool(v[_I_ENABLED])
        link.valve_fault = faults != 0 or state == P.VALVE_STATE_FAULT
        if accept(self._spool, v[_I_SPOOL], _SPOOL_LO, _SPOOL_HI, now_us):
            return True
        self.stats.range_errors += 1
        return False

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
        self.encode_command(command)
        try:
            bus.send(self._msg, timeout=0)
        except (can.CanError, OSError):
            self.stats.send_failures += 1
            self.link.send_failures += 1
            return False
        return True
