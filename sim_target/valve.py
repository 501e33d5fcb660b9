"""Proportional valve emulator: receives VALVE_CMD (E2E checked), drives the plant, sends VALVE_STATUS.

Exposes ``u_v`` (V) and ``enable`` for ``plant.step(u_v, enable)``. Its own command timeout (10 ms, the
valve-side layer of the safety concept) centres the spool and drops the enable when valid commands
stop. Commands go through the same receiver as the controller's (``hal.e2e.E2EChecker``: P11 check and
the E2E_SMCheck state machine with VALVE_CMD's DBC parameters): a command is followed only when the state
machine is VALID after it and its status OK/OKSOMELOST. ``REPEATED`` frames, counter jumps and good frames
while the state machine is not VALID do not refresh the timeout, so a frozen sender or two interleaved
commanders (two counter sequences: jumps and repeats) time out too. VALVE_STATUS echoes the E2E counter
of the last command followed (``CmdCounterEcho``, CiA 408 style) for the controller's echo check.

By hand: ``emu = ValveEmulator(open_bus("interface=virtual,channel=sil"), plant)``; each ms
``emu.step(now_us)``; ``plant.step(emu.u_v, emu.enable)``. This emulator must be the only reader of its
bus object (it drains it); other nodes sharing the handle (the cab terminal reading CTRL_STATUS2) register
``listeners[frame_id] = callable(data)`` for the frames they want.
"""

from __future__ import annotations

import can

from hal import protocol as P
from hal.e2e import E2EChecker, E2ESender, E2EStatus
from sim_target.can_device import CanEmulator, Schedule

_C = P.VALVE_CMD
_I_U = _C.index("SpoolSetpoint")
_I_EN = _C.index("Enable")
_I_MODE = _C.index("ControlMode")
_U_LO, _U_HI = _C.lo[_I_U], _C.hi[_I_U]


class ValveEmulator(CanEmulator):
    def __init__(self, bus: can.BusABC, plant=None, *, knob=None, timeout_us: int = 10_000, seed: int = 0) -> None:
        super().__init__(bus, seed)
        self.plant = plant  # spool actual from plant.spool when given, else the commanded fraction
        self.knob = knob  # wire faults on VALVE_STATUS
        self.timeout_us = timeout_us
        self.u_v = 0.0
        self.enable = False
        self.fault_bits = 0
        self.cmd_frames = 0
        self.cmd_errors = 0
        self.cmd_repeated = 0
        self.cmd_discarded = 0  # good frames while the state machine was not VALID
        self.cmd_jumps = 0
        self._nodata_fed = 0
        self._last_rx_us = -1  # last VALVE_CMD frame of any worth (NONEWDATA counts from it)
        self.timeouts = 0
        self.echo = P.CMD_COUNTER_ECHO_NONE  # E2E counter of the last command accepted (VALVE_STATUS)
        self.last_ok_us = -1
        self._timed_out = False
        self._checker = E2EChecker(_C.data_id, _C.e2e)
        self._sender = E2ESender(P.VALVE_STATUS.data_id)
        self._sched = Schedule(P.VALVE_STATUS.cycle_us, 500)
        # drive faults (power stage / spool, behind a healthy bus interface): None, "hard_over" (driven to
        # drive_fault_v whatever the command and the enable), "frozen" (spool held at drive_fault_v V),
        # "inverted" (A/B reversed: the spool follows the command, the flow has the opposite sign)
        # "stuck_enabled" (the stage stays energised at drive_fault_v V whatever the command, and says so in
        # VALVE_STATUS.Enabled: a valve that reports itself enabled while commanded disabled)
        self.drive_fault: str | None = None
        self.drive_fault_v = 0.0
        # status-word faults: "echo_frozen" (CmdCounterEcho stuck at its value when set: the valve's interface
        # reports a command it no longer follows, or follows another node's)
        self.echo_fault: str | None = None
        self._echo_frozen = -1
        self.listeners: dict = {}  # frame id -> callable(data): other emulators on this bus handle
        self.power_ok = True  # the stage supply / pilot oil; cut by the hardware watchdog (SilWatchdog)

    def drive(self) -> tuple[float, bool]:
        """(u_v, enable) as it reaches the hydraulics for ``plant.step``, after drive faults and the
        watchdog's power cut (stage supply or pilot oil off: the spool spring-centres and blocks)."""
        if not self.power_ok:
            return 0.0, False
        f = self.drive_fault
        if f is None:
            return self.u_v, self.enable
        if f == "inverted":
            return -self.u_v, self.enable
        return self.drive_fault_v, True  # hard_over, frozen, stuck_enabled

    @property
    def state(self) -> int:
        if self.fault_bits & P.VALVE_FAULT_CMD_TIMEOUT:
            return P.VALVE_STATE_FAULT
        return P.VALVE_STATE_ACTIVE if self.enable else P.VALVE_STATE_DISABLED

    def _on_cmd(self, data, now_us: int) -> None:
        self.cmd_frames += 1
        if len(data) != _C.length:
            self.cmd_errors += 1
            self.fault_bits |= P.VALVE_FAULT_CMD_E2E
            return
        chk = self._checker
        status = chk.check(data)
        self._nodata_fed = 0
        self._last_rx_us = now_us
        if not chk.use:
            if status is E2EStatus.REPEATED:
                self.cmd_repeated += 1
            elif status is E2EStatus.OK or status is E2EStatus.OKSOMELOST:
                self.cmd_discarded += 1
            else:
                if status is E2EStatus.WRONGSEQUENCE:
                    self.cmd_jumps += 1
                self.cmd_errors += 1
                self.fault_bits |= P.VALVE_FAULT_CMD_E2E
            return
        v = _C.decode(data)
        self.echo = data[1] & 0x0F
        u = v[_I_U]
        self.u_v = _U_LO if u < _U_LO else _U_HI if u > _U_HI else float(u)
        self.enable = bool(v[_I_EN]) and v[_I_MODE] == P.CONTROL_MODE_ACTIVE
        if not self.enable:
            self.u_v = 0.0
        self.fault_bits &= ~(P.VALVE_FAULT_CMD_E2E | P.VALVE_FAULT_CMD_TIMEOUT)
        self.last_ok_us = now_us
        self._timed_out = False

    def step(self, now_us: int) -> None:
        recv = self._io()[0]
        while True:
            try:
                msg = recv()
            except (can.CanError, OSError):
                break
            if msg is None:
                break
            if msg.is_error_frame or msg.is_extended_id:
                continue
            if msg.arbitration_id == _C.frame_id:
                self._on_cmd(msg.data, now_us)
            elif self.listeners:
                h = self.listeners.get(msg.arbitration_id)
                if h is not None:
                    h(msg.data)
        if self.last_ok_us >= 0 and now_us - self.last_ok_us > self.timeout_us:
            if not self._timed_out:
                self._timed_out = True
                self.timeouts += 1
            self.u_v = 0.0
            self.enable = False
            self.fault_bits |= P.VALVE_FAULT_CMD_TIMEOUT
        if self._last_rx_us >= 0 and now_us - self._last_rx_us > self.timeout_us:
            # a periodic E2E_SMCheck sees NONEWDATA each silent cycle (hal.candriver.RxChannel alike)
            due = min((now_us - self._last_rx_us) // _C.cycle_us, self._checker.cfg.window_size)
            while self._nodata_fed < due:
                self._nodata_fed += 1
                self._checker.no_data()
        self._flush_errors()
        if self._sched.due(now_us):
            if self.plant is not None:
                spool = float(self.plant.spool)
                if self.drive_fault == "inverted":
                    spool = -spool  # the valve's own spool follows the command; the hoses are swapped
            else:
                spool = self.u_v / _U_HI if self.enable else 0.0
            echo = self.echo
            if self.echo_fault == "echo_frozen":
                if self._echo_frozen < 0:
                    self._echo_frozen = echo
                echo = self._echo_frozen
            else:
                self._echo_frozen = -1
            enabled = self.enable or self.drive_fault == "stuck_enabled"
            vals = (0, 0, 0, spool, self.state, 1 if enabled else 0, self.fault_bits, self.cmd_errors & 0xFF, echo)
            self.send_frame(P.VALVE_STATUS, vals, self._sender, self.knob, now_us)
