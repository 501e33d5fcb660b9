"""Records at the seam between the HAL and the controller core.

Small, typed, timestamped and preallocated: the HAL writes into them, the core reads them, and neither
allocates per tick. Units are in the field names (SI: m, Pa, rad, rad/s, V, us). Times are microseconds on
the controller's own monotonic clock (the one handed to ``tick(now_us)``).

Nothing here imports python-can, pyserial or numpy.
"""

from __future__ import annotations

from enum import IntEnum, IntFlag

TICK_US = 1000  # the core's fixed period: the app calls tick(now_us) every TICK_US
H_S = 1e-3  # the same period in seconds: the step of every integrator and filter in the core


class SampleStatus(IntEnum):
    """Validity of one sample as judged at the HAL edge (the supervisor adds freshness on top)."""

    NO_DATA = 0  # never received since start
    OK = 1
    OUT_OF_RANGE = 2  # decoded, but outside the signal's physical range: value holds the last good one
    E2E_ERROR = 3  # CRC / DataID / sequence failure: value holds the last good one
    DEVICE_ERROR = 4  # the device itself flags the reading invalid (no echo, sensor error bit, IMU invalid)


class Sample:
    """One input signal: ``value`` (SI unit named by the owning field), ``t_us`` (sample time), status.

    ``count`` increments on every accepted update so the supervisor can tell new data from old and detect a
    frozen (stuck) sender. ``value`` is always finite: the HAL never writes NaN or an out-of-range value.
    """

    __slots__ = ("value", "t_us", "status", "count", "rejects")

    def __init__(self, value: float = 0.0) -> None:
        self.value = value
        self.t_us = 0
        self.status = SampleStatus.NO_DATA
        self.count = 0
        self.rejects = 0  # updates refused (range, E2E, device error)

    def update(self, value: float, t_us: int) -> None:
        """Accept a good reading (the caller has range-checked it)."""
        self.value = value
        self.t_us = t_us
        self.status = SampleStatus.OK
        self.count += 1

    def reject(self, status: SampleStatus) -> None:
        """Mark the latest reading bad, keep the last good value."""
        self.status = status
        self.rejects += 1


class LinkHealth:
    """Bus and port health the drivers report to the supervisor (counters only grow)."""

    __slots__ = (
        "bus_off",
        "error_frames",
        "send_failures",
        "e2e_errors",
        "wrong_dlc",
        "unknown_ids",
        "serial_crc_errors",
        "serial_bytes_dropped",
        "valve_fault",
        "valve_enabled",
        "machine_id",
        "foreign_frames",
        "foreign_sender",
        "valve_echo_errors",
        "valve_echo_fault",
    )

    def __init__(self) -> None:
        self.bus_off = False
        self.error_frames = 0
        self.send_failures = 0
        self.e2e_errors = 0
        self.wrong_dlc = 0
        self.unknown_ids = 0
        self.serial_crc_errors = 0
        self.serial_bytes_dropped = 0
        self.valve_fault = False  # valve status word reports a fault state
        self.valve_enabled = False  # valve status word reports its stage enabled
        self.machine_id = 0  # NODE_INFO MachineId (zlib.crc32 of the plant's [machine] name); 0: not yet seen
        self.foreign_frames = 0  # frames with one of the controller's own TX ids that it did not send
        self.foreign_sender = False  # such a frame within the last hal.hal.FOREIGN_HOLD_US: another commander
        self.valve_echo_errors = 0  # VALVE_STATUS frames whose command echo or enable disagreed with what was sent
        self.valve_echo_fault = False  # that disagreement lasted beyond its bound (hal.valve.ECHO_BAD_OF_LAST)


class Inputs:
    """Everything the core reads each tick. Written by the HAL (or a test), never by the core."""

    __slots__ = (
        "stroke_m",  # cylinder position from fully retracted, m (magnetostrictive sensor)
        "p_a_pa",  # piston-side (chamber 1) pressure, Pa absolute-to-tank
        "p_b_pa",  # rod-side (chamber 2) pressure, Pa
        "tip_left_m",  # ultrasonic distance, left tip to ground, m
        "tip_right_m",  # ultrasonic distance, right tip to ground, m
        "imu_roll_rad",  # pendulum absolute roll vartheta from the IMU (EKF_EULER), rad
        "imu_rate_rad_s",  # pendulum roll rate from the IMU gyro (IMU_SHORT), rad/s
        "valve_spool",  # valve spool actual, fraction of full opening, -1..1
        "op_request",  # cab terminal OPERATOR_CMD request code (OP_NONE/ARM/DISARM/RESET); count = frames
        "op_height_mode",  # the same frame's height mode (OP_HEIGHT_KEEP/TERRAIN/FIXED)
        "op_nonce",  # the same frame's operator nonce (OPERATOR_CMD.Nonce, 0..65535; firmware/nonce.py)
        "link",
    )

    def __init__(self) -> None:
        self.stroke_m = Sample(0.09)
        self.p_a_pa = Sample(0.0)
        self.p_b_pa = Sample(0.0)
        self.tip_left_m = Sample(0.5)
        self.tip_right_m = Sample(0.5)
        self.imu_roll_rad = Sample(0.0)
        self.imu_rate_rad_s = Sample(0.0)
        self.valve_spool = Sample(0.0)
        self.op_request = Sample(0.0)
        self.op_height_mode = Sample(0.0)
        self.op_nonce = Sample(0.0)
        self.link = LinkHealth()


# OPERATOR_CMD codes (the DBC's VAL_ tables; the HAL range-checks them, so the core sees only these)
OP_NONE, OP_ARM, OP_DISARM, OP_RESET = 0, 1, 2, 3
OP_HEIGHT_KEEP, OP_HEIGHT_TERRAIN, OP_HEIGHT_FIXED = 0, 1, 2


class Mode(IntEnum):
    INIT = 0
    STANDBY = 1
    ACTIVE = 2
    DEGRADED = 3
    SAFE = 4
    TEST = 5  # the supervised test stroke (firmware/supervisor.py): after a RESET, at the first ARM


class Fault(IntFlag):
    """Supervisor fault flags (bit positions are stable: they go on the wire and into logs)."""

    NONE = 0
    STROKE_STALE = 1 << 0
    PRESSURE_STALE = 1 << 1
    IMU_STALE = 1 << 2
    TIP_LEFT_STALE = 1 << 3
    TIP_RIGHT_STALE = 1 << 4
    VALVE_STATUS_STALE = 1 << 5
    RANGE = 1 << 6  # a sample reported OUT_OF_RANGE
    E2E = 1 << 7
    DEVICE = 1 << 8  # a device flagged its own reading invalid
    PLAUSIBILITY_RATE = 1 << 9  # stroke-derived rate vs IMU rate
    PLAUSIBILITY_TIPS = 1 << 10  # left/right tip heights vs roll
    STUCK = 1 << 11
    BUS_OFF = 1 << 12
    SEND_FAIL = 1 << 13
    OVERRUN = 1 << 14
    GAIN_CHECK = 1 << 15  # eq. 29 Lambda not positive definite
    PARAMS_INVALID = 1 << 16
    VALVE_FAULT = 1 << 17
    BUS_ERRORS = 1 << 18  # error frames at a rate above threshold
    SERIAL_ERRORS = 1 << 19  # IMU CRC-error rate above threshold
    NON_FINITE = 1 << 20  # a computed quantity in the core went non-finite
    BOOM_LIMIT = 1 << 21  # tip too close to the ground or angle beyond limits
    TICK_EXCEPTION = 1 << 22  # an exception escaped the HAL poll, the core tick or the HAL send
    MOTION = 1 << 23  # the joint moves against a sustained command, or faster than the opening allows
    SPOOL = 1 << 24  # the valve's reported spool does not follow the command (stuck, hard over, frozen)
    TRACKING = 1 << 25  # boom angle error beyond the tracking bound for its window
    OPERATOR = 1 << 26  # the cab terminal was seen and is now silent (timeout) or its last frame was refused
    FOREIGN_SENDER = 1 << 27  # a frame with one of the controller's own TX ids that it did not send
    VALVE_ECHO = 1 << 28  # the valve's CmdCounterEcho does not follow our VALVE_CMD, or it is enabled when told not
    TEST_STROKE = 1 << 29  # the supervised test stroke failed (Telemetry.test_stroke names how)
    INSTABILITY = 1 << 30  # growing oscillation, rail-to-rail limit cycle, or sustained lateness
    CROSSCHECK = 1 << 31  # a tip reading or an IMU channel disagrees with the others


class RefuseReason(IntEnum):
    """Why an operator ARM/RESET was refused (CTRL_STATUS2.RefuseReason; the DBC's VAL_ table)."""

    NONE = 0
    FAULT_PRESENT = 1
    MONITORS_NOT_GREEN = 2
    NONCE = 3  # missing, stale or reused operator nonce
    MACHINE_MISMATCH = 4
    CALIBRATION = 5
    TEST_STROKE_FAILED = 6
    HEALING = 7  # the cause is absent for less than the healing time
    RESET_LIMIT = 8
    NOT_IN_THIS_MODE = 9


class TestStrokeResult(IntEnum):
    """State or result of the supervised valve test stroke (CTRL_STATUS2.TestStroke)."""

    __test__ = False  # not a pytest test class
    NOT_RUN = 0
    RUNNING = 1
    PASSED = 2
    INVERTED_GAIN = 3
    INVERTED_STROKE = 4
    NO_RESPONSE = 5
    HARD_OVER = 6
    SLOW = 7
    ABORTED = 8


def fault_names(bits: int) -> list[str]:
    """The names of the Fault flags set in ``bits`` (a telemetry or CTRL_STATUS fault word), low bit first."""
    return [f.name for f in Fault if f.value and bits & f.value and f.name]


class LiftRequest(IntEnum):
    """LIFT_REQ ``Request`` (hal/boom.dbc): what the controller asks of the sprayer's main lift."""

    NONE = 0  # the lift is the operator's
    RAISE = 1  # raise the boom (the safe action while the roll joint is blocked: docs/safety.md section 8)
    HOLD = 2  # hold the lift where it is


class ValveCommand:
    """What the core hands the valve. ``u_v``: spool command, V in [-10, 10], *after* the valve null and
    deadband compensation (``Telemetry.u_law_v`` is the same command before it); ``enable``: stage enable;
    ``lift``: the request to the main lift (``LiftRequest``, sent as LIFT_REQ)."""

    __slots__ = ("u_v", "enable", "t_us", "lift")

    def __init__(self) -> None:
        self.u_v = 0.0
        self.enable = False
        self.t_us = 0
        self.lift = LiftRequest.NONE


class Telemetry:
    """Per-tick figures for logging and the status frame (written by the core, read off the tick)."""

    __slots__ = (
        "t_us",
        "mode",
        "faults",
        "beta_rad",  # boom absolute roll estimate
        "vartheta_rad",  # pendulum roll
        "zeta_rad",  # relative joint angle from the stroke
        "zeta_dot_rad_s",
        "x1d_rad",  # reference
        "x3_n_kgm2",  # x3 = (A1 P1 - A2 P2)/I_P (eq. 12), N/(kg m^2) = 1/(m s^2)
        "d1_hat_rad_s2",  # D1 estimate (observer), rad/s^2
        "d2_hat_n_kgm2_s",  # D2 estimate (observer), the rate of x3's unit
        "u_law_v",  # the law's command after saturation, rate limit and mode override, *before* the valve
        # null/deadband compensation (ValveCommand.u_v is after it), V
        "saturated",
        "ground_angle_rad",  # boom-to-ground angle from the tips
        "tick_count",
        "op_refused",  # the last operator arm/reset request was refused (CTRL_STATUS OpRefused)
        "refuse_reason",  # why (RefuseReason; CTRL_STATUS2)
        "test_stroke",  # the last test stroke's verdict (TestStrokeResult; CTRL_STATUS2)
        "op_nonce",  # the current operator nonce (CTRL_STATUS2 Nonce; firmware/nonce.py)
        "nonce_refusals",  # ARM/RESET frames refused for their nonce since start
    )

    def __init__(self) -> None:
        self.t_us = 0
        self.mode = Mode.INIT
        self.faults = 0
        self.beta_rad = 0.0
        self.vartheta_rad = 0.0
        self.zeta_rad = 0.0
        self.zeta_dot_rad_s = 0.0
        self.x1d_rad = 0.0
        self.x3_n_kgm2 = 0.0
        self.d1_hat_rad_s2 = 0.0
        self.d2_hat_n_kgm2_s = 0.0
        self.u_law_v = 0.0
        self.saturated = False
        self.ground_angle_rad = 0.0
        self.tick_count = 0
        self.op_refused = False
        self.refuse_reason = RefuseReason.NONE
        self.test_stroke = TestStrokeResult.NOT_RUN
        self.op_nonce = 0
        self.nonce_refusals = 0
