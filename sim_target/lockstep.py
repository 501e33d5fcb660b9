"""One-process lockstep SIL: plant, device emulators, the real drivers and the firmware core on simulated time.

The buses are python-can ``virtual`` (two Bus objects on one private channel) and the IMU link is a real
pseudo-terminal opened by pyserial, so every frame and byte goes through the same code as on the machine.
One millisecond (docs/architecture.md):

    plant.step(valve_emu.u_v, valve_emu.enable)    # t -> t + 1 ms, command held (ZOH)
    emulators.step(now_us)                         # frames and IMU bytes due now
    hal.poll(now_us); core.tick(now_us); hal.send(...)

Nothing in the loop reads a wall clock, so the same seed gives the same result, byte for byte (with
``log_dir``, seam.bin and imu.sbg too; the CAN log's stamps are the start's wall time plus simulated
time, ``hal.logdir``).

By hand::

    python -c "from sim_target import lockstep as L; print(L.run(L.RunConfig('lab', 'nrcdc')).summary()['metrics'])"
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import os
import random
import select
from array import array
from collections.abc import Callable
from dataclasses import dataclass, field

import can
import serial

from firmware.app import App
from firmware.ccore import make_core
from firmware.laws import INTEGRAL_LAWS, LAW_NAMES, LAW_VARIANTS
from firmware.records import Mode
from hal import protocol as P
from hal.bus import open_bus
from hal.hal import Hal
from sim_target.excitation import make_excitation
from sim_target.faults import FaultKnob
from sim_target.ionode import IoNodeEmulator
from sim_target.lift import LIFT_REQ_ID, LiftEmulator
from sim_target.metrics import (
    field_yardsticks,
    oscillation,
    quality_verdict,
    roll_metrics_deg,
    saturation_indices,
)
from sim_target.operator import OperatorEmulator, OperatorOps
from sim_target.params import load_plant, nominal_calibration
from sim_target.plant import Plant
from sim_target.sbg import Pty, SbgEmulator
from sim_target.scenarios import SCENARIOS, Scenario
from sim_target.sensors import SensorSuite
from sim_target.ultrasonic import UltrasonicEmulator
from sim_target.valve import ValveEmulator

LAWS = LAW_NAMES  # firmware.laws: nrcdc, flc, rfc, vfpi, flci, rfci
VARIANTS = tuple(LAW_VARIANTS)  # the paper's forms of the baselines (firmware.laws.LAW_VARIANTS)
REFERENCES = ("rigid", "passive")  # no controller: unsuspended boom, and the suspension with the valve blocked
BENCH = ("excite",)  # bench law (firmware/excitelaw.py); the caller arms and configures it
# Model parameters that --param-error perturbs: the paper's "unknown parameters" theta1..theta6 (its
# nominal vector), the inertia they are scaled by, the chamber volumes and the supply/return pressures.
# Geometry (linkage, bore and rod areas, span, stroke zero) is read off drawings and catalogues or measured
# by `boom-bench zero`, not identified, so it stays exact.
PERTURBED = ("theta1", "theta2", "theta3", "theta4", "theta5", "theta6", "i_p_kgm2", "v01_m3", "v02_m3",
             "ps_pa", "pr_pa")
_channel_ids = itertools.count()


@dataclass
class RunConfig:
    scenario: str
    controller: str
    seed: int = 1
    duration_s: float | None = None
    param_error: float = 0.0  # +/-F around the nominal (data-sheet) calibration: what a user has before identify
    truth_error: float = 0.0  # +/-F around the plant's truth instead (an identified calibration's residual)
    keep_series: bool = False
    series_every_ms: int = 10
    faults: dict[str, FaultKnob] = field(default_factory=dict)  # sensor channel or device name -> knob
    calibration: dict[str, float] | None = None  # controller parameters (default: from the nominal set)
    plant_file: str | None = None  # plant parameter set (default: the scenario's): a shipped name or a TOML
    excitation: str | None = None  # chassis roll/terrain (default: the scenario's): sim_target.excitation names
    plant_options: dict = field(default_factory=dict)  # sensor options (sim_target.sensors.SensorSuite kwargs)
    arm_at_s: float = 0.3
    still: bool = False  # no platform/terrain excitation (bench identification on a still platform)
    log_dir: str | None = None  # record the run (hal.logdir.LogDir: can.log, imu.sbg, seam.bin, meta.json)
    log_can_name: str = "can.log"  # the CAN log's name; its extension picks the writer (.log, .asc, .blf)
    pump_off: bool = False  # pump off, chambers vented (Plant.depressurise): zeroing the pressure transducers
    core: str = "py"  # "py": firmware.core.Core and the Python HAL; "c": the whole C controller (firmware.capp)
    gains: dict[str, float] = field(default_factory=dict)  # commissioned gains on top (boom-sim commission)
    # bind the calibration to the plant's [machine] identity (Core.set_machine): ARM then needs the I/O
    # node's NODE_INFO (inputs.link.machine_id, from the node emulator: the plant's id) to match
    bind_machine: bool = False
    # False: the first ARM goes straight to ACTIVE (Core.waive_test_stroke), for comparisons of the laws'
    # closed loops that must start from the same state as before the test stroke existed
    test_stroke: bool = True


def controller_params(ps, cfg: RunConfig) -> dict[str, float]:
    """The controller's parameters: the nominal (data-sheet) set, perturbed by +/-param_error (seeded), or the
    truth perturbed by +/-truth_error; a named variant's overrides (firmware.laws.LAW_VARIANTS) on top."""
    if cfg.calibration is not None:
        cal = dict(cfg.calibration)
    else:
        if cfg.param_error > 0.0 and cfg.truth_error > 0.0:
            raise ValueError("param_error (around the data sheet) and truth_error (around the truth) exclude "
                             "each other; give one")
        base, f = (ps.truth, cfg.truth_error) if cfg.truth_error > 0.0 else (ps.nominal, cfg.param_error)
        cal = nominal_calibration(base)
        cal.update(ps.controller)  # the machine's commissioned controller parameters (gains), not perturbed
        # and the law's own, for the fair form only: a "-paper" variant keeps the paper's shared gains
        # (an integral law, flci/rfci, starts from its plain law's commissioned gains, then takes its own)
        for law in (INTEGRAL_LAWS.get(cfg.controller), cfg.controller):
            cal.update(ps.controller_law.get(law, {}) if law else {})
        cal.update(cfg.gains)  # commissioned gains (host_tools.sim.commission), not perturbed
        if f > 0.0:
            rng = random.Random(7919 * cfg.seed + 17)
            for k in PERTURBED:
                cal[k] *= 1.0 + rng.uniform(-f, f)
    if cfg.controller in LAW_VARIANTS:
        cal.update(LAW_VARIANTS[cfg.controller][1])
    if cfg.plant_options.get("canopy_m", 0.0) > 0.0 and cfg.calibration is None:
        cal["canopy_mode"] = 1.0  # spraying a crop the operator selects crop mode (NORAC's CROP: the first echo)
    return cal


class SilWatchdog:
    """The hardware window watchdog of docs/safety.md section 3, as the SIL models it: the valve's stage
    supply is off until the first kick; ``timeout_us`` without a kick cuts the valve's stage supply (``valve.power_ok = False``: the
    spool spring-centres and blocks, whatever the controller or a faulty valve driver does). Kicks again
    restore it (a retriggerable relay; real hardware may need a manual restart). Plant time."""

    def __init__(self, valve, clock_us: Callable[[], int], timeout_us: int = 10_000) -> None:
        self.valve = valve
        self.clock_us = clock_us
        self.timeout_us = timeout_us
        self.last_kick_us = -1
        self.kicks = 0
        self.cuts = 0
        valve.power_ok = False  # the relay closes on the first service: no valve power before the loop runs

    def kick(self) -> None:
        self.last_kick_us = self.clock_us()
        self.kicks += 1
        self.valve.power_ok = True

    def step(self, now_us: int) -> None:
        if self.last_kick_us >= 0 and now_us - self.last_kick_us > self.timeout_us and self.valve.power_ok:
            self.valve.power_ok = False
            self.cuts += 1


def side_excitation(scenario: Scenario, seed: int, half_span_m: float, still: bool = False,
                    excitation: str | None = None):
    """The chassis roll a plant side runs on: none when still, else the named one or the scenario's."""
    return make_excitation("none" if still else (excitation or scenario.plant), seed=seed, half_span_m=half_span_m)


class PlantSide:
    """Plant, sensor models and device emulators on one CAN bus and one serial fd (the `serve` half)."""

    def __init__(self, bus, imu_fd: int, scenario: Scenario, seed: int, controller: str = "nrcdc",
                 plant_file: str | None = None, faults: dict[str, FaultKnob] | None = None,
                 still: bool = False, pump_off: bool = False, excitation: str | None = None,
                 sensor_options: dict | None = None, cab: bool = True, lift_bus=None, lift_listen: bool = False) -> None:
        self.ps = load_plant(plant_file or scenario.plant)
        p = self.ps.truth
        lift = (sensor_options or {}).get("canopy_m", 0.0)
        if lift > 0.0:
            # over a crop the operator sets the boom's working height above the canopy (the main lift, not the
            # roll loop): the pivot raised by the crop height, so the tips keep their distance to the target
            p = {**p, "floor_below_axis_m": p["floor_below_axis_m"] + lift}
        self.excitation = side_excitation(scenario, seed, p["half_span_m"], still, excitation)
        self.plant = Plant(p, self.excitation, seed=seed, rigid=(controller == "rigid"))
        if pump_off:
            self.plant.depressurise()
        self.sensors = SensorSuite(self.plant, p, seed=seed + 1000, **(sensor_options or {}))
        self.valve = ValveEmulator(bus, self.plant)
        self.ionode = IoNodeEmulator(bus, self.sensors, machine_id=self.ps.machine_id)
        self.ultrasonic = UltrasonicEmulator(bus, self.sensors)
        self.sbg = SbgEmulator(imu_fd, self.sensors)
        # the cab terminal (OPERATOR_CMD); off when the controller process brings its own (boomctl --arm)
        self.operator = OperatorEmulator(bus) if cab else None
        if cab:  # the terminal reads the controller's nonce from the frames the valve's reader drains
            self.valve.listeners[P.CTRL_STATUS2.frame_id] = self.operator.on_status2
        self.emulators = (self.valve, self.ionode, self.ultrasonic, self.sbg) + ((self.operator,) if cab else ())
        # the sprayer's main lift (LIFT_REQ): on its own handle of the bus (lift_bus), or (lift_listen) fed by the
        # valve emulator's drain of this one, in the same millisecond (a handle fewer: each frame one copy fewer)
        self.now_us = 0
        self.lift = None
        if lift_bus is not None:
            self.lift = LiftEmulator(lift_bus, self.plant)
        elif lift_listen:
            self.lift = LiftEmulator(None, self.plant, clock_us=lambda: self.now_us)
            self.valve.listeners[LIFT_REQ_ID] = self.lift.on_frame
        if self.lift is not None:
            self.emulators += (self.lift,)
        self.nodes: list = []  # further nodes on the bus (a babbling node), stepped after the emulators
        self.watchdog = SilWatchdog(self.valve, lambda: self.now_us)
        self.blocked = controller in REFERENCES
        for name, knob in (faults or {}).items():
            self.set_fault(name, knob)

    def set_fault(self, name: str, knob: FaultKnob) -> None:
        models = self.sensors.models()
        if name in models:
            models[name].knob = knob
        elif hasattr(self, name) and hasattr(getattr(self, name), "knob"):
            getattr(self, name).knob = knob
        else:
            raise ValueError(f"no sensor or device named {name!r}; known: "
                             f"{', '.join(list(models) + ['valve', 'ionode', 'ultrasonic', 'sbg', 'operator'])}")

    def step(self, now_us: int) -> None:
        v = self.valve
        self.now_us = now_us
        self.watchdog.step(now_us)
        if self.blocked:
            self.plant.step(0.0, False)
        else:
            self.plant.step(*v.drive())
        for emu in self.emulators:
            emu.step(now_us)
        for node in self.nodes:
            node.step(now_us)


class SimClock:
    """A monotonic clock (ns) for ``App.run_realtime`` under simulation: time moves only by ``sleep`` and
    by scheduled stalls, so a real-time run is as deterministic as lockstep.

    ``stall_at(t_us, stall_us)``: the first time the clock is read at or after ``t_us`` (run time), the
    process "was held" for ``stall_us`` (descheduled, a GC pause, a kernel stall): the clock jumps.
    """

    def __init__(self) -> None:
        self.t_ns = 0
        self.t0_ns = 0
        self._stalls: list[list[int]] = []

    def __call__(self) -> int:
        st = self._stalls
        while st and self.t_ns >= st[0][0]:
            self.t_ns += st.pop(0)[1]
        return self.t_ns

    def sleep(self, s: float) -> None:
        self.t_ns += int(round(s * 1e9))

    def stall_at(self, t_us: int, stall_us: int) -> None:
        self._stalls.append([self.t0_ns + t_us * 1000, stall_us * 1000])
        self._stalls.sort()


class _PlantFollowingHal:
    """The real HAL behind ``App.run_realtime`` in simulation: before each poll the plant side is stepped
    (1 ms at a time, the valve holding its last command) up to the tick's time, so a stalled loop lets
    the plant run on exactly as a real machine would."""

    def __init__(self, rig: Rig) -> None:
        self._rig = rig
        self._hal = rig.hal

    def poll(self, now_us: int) -> int:
        rig = self._rig
        while rig.k * 1000 < now_us:
            rig.k += 1
            rig.side.step(rig.k * 1000)
        rig._serial_barrier()
        return self._hal.poll(now_us)

    def __getattr__(self, name: str):
        return getattr(self._hal, name)


class Rig:
    """The whole one-process SIL: use as a context manager; ``step()`` advances 1 ms."""

    def __init__(self, cfg: RunConfig) -> None:
        if cfg.scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {cfg.scenario!r}; choose one of {', '.join(SCENARIOS)}")
        if cfg.controller not in LAWS + VARIANTS + REFERENCES + BENCH:
            raise ValueError(f"unknown controller {cfg.controller!r}; choose one of "
                             f"{', '.join(LAWS + VARIANTS + REFERENCES + BENCH)}")
        self.cfg = cfg
        self.scenario = SCENARIOS[cfg.scenario]
        channel = f"sil-{os.getpid()}-{next(_channel_ids)}"
        self.channel = channel  # another node can join: open_bus(f"interface=virtual,channel={rig.channel}")
        self._closers: list[Callable[[], None]] = []
        try:
            self.bus_plant = open_bus(f"interface=virtual,channel={channel}")
            self._closers.append(self.bus_plant.shutdown)
            self.bus_ctrl = open_bus(f"interface=virtual,channel={channel}")
            self._closers.append(self.bus_ctrl.shutdown)
            self.pty = Pty()
            self._closers.append(self.pty.close)
            self.serial = serial.Serial(self.pty.path, baudrate=115200, timeout=0)
            self._closers.insert(0, self.serial.close)
            self.side = PlantSide(self.bus_plant, self.pty.master, self.scenario, cfg.seed, cfg.controller,
                                  cfg.plant_file, cfg.faults, cfg.still, cfg.pump_off, cfg.excitation,
                                  cfg.plant_options, lift_listen=True)
            if cfg.controller in LAW_VARIANTS:
                law = LAW_VARIANTS[cfg.controller][0]
            else:
                law = cfg.controller if cfg.controller in LAWS + BENCH else "nrcdc"
            params = controller_params(self.side.ps, cfg)
            self.capp = None
            if cfg.core == "c":
                # the whole C controller (firmware/c/ob_app.c): its drivers, E2E and parser see every frame
                # and byte; the HAL only moves them (hal.capphal)
                from firmware.capp import CApp
                from hal.capphal import CAppHal
                self.capp = CApp(params, law=law)
                self.core = self.capp.core
            else:
                self.core = make_core(params, law=law, core=cfg.core)
            if cfg.bind_machine:
                self.core.set_machine(self.side.ps.machine_id)  # the C app's core too (CAppCore is a CCore)
            sc = self.scenario
            self.core.set_reference(sc.reference, **sc.reference_args)
            if self.capp is not None:
                self.hal = CAppHal(self.bus_ctrl, self.serial, self.capp)
            else:
                self.hal = Hal(self.bus_ctrl, self.serial, self.core.inputs)
            # the operator nonce's seed: fixed by the run's seed (deterministic runs, replayable seam logs)
            self.app = App(self.hal, self.core, watchdog=self.side.watchdog, nonce_seed=cfg.seed)
            self.ops = self.core  # in-process operator calls; the seam writer when recording
            self.logdir = None
            if cfg.log_dir is not None:
                from hal.logdir import LogDir
                self.logdir = LogDir(cfg.log_dir, can_name=cfg.log_can_name,
                                     meta={"scenario": cfg.scenario, "seed": cfg.seed,
                                           "controller": cfg.controller, "source": "lockstep"})
                self._closers.insert(0, self.logdir.close)
                self.ops = self.logdir.attach(self.app, self.hal, self.core, law=law, params=params,
                                              reference={"kind": sc.reference, "args": dict(sc.reference_args)})
                self.app.ops = self.ops  # overrun notes are recorded too (as boomctl): a replay sees them
            if cfg.controller not in BENCH:
                # the control laws are armed, reset and disarmed the machine's way: cab terminal key presses
                # (OPERATOR_CMD on the bus, the real driver, the core's tick); the bench law's session arms
                # in-process (its tool is the operator at the bench)
                self.ops = OperatorOps(self.side.operator, self.ops)
            if not cfg.test_stroke:
                self.ops.waive_test_stroke()  # through the seam writer when recording: a replay does the same
        except BaseException:
            self.close()
            raise
        self.k = 0
        self.clock = SimClock()  # for run_realtime
        self.stop = False
        self._serial_seen = 0
        self.serial_stalls = 0
        self.armed = False
        self.arm_refusals = 0
        self._arm_pressed = False
        self.wants_arm = cfg.controller in LAWS + VARIANTS

    @property
    def now_us(self) -> int:
        return self.k * 1000

    def open_node_bus(self) -> can.BusABC:
        """A further node's own handle on the rig's bus (closed with the rig)."""
        bus = open_bus(f"interface=virtual,channel={self.channel}")
        self._closers.insert(0, bus.shutdown)
        return bus

    def _serial_barrier(self) -> None:
        """Wait until the kernel has moved every byte the IMU emulator wrote to the pty's slave side.

        A pty hands bytes over in a kernel worker, tens of ms later on a busy machine; lockstep must see
        them in the millisecond they were sent, or the result would depend on the machine's load.
        """
        need = self.side.sbg.bytes_written - self._serial_seen
        if need <= 0:
            return
        ser = self.serial
        for _ in range(100_000):
            if ser.in_waiting >= need:
                break
            select.select([ser.fileno()], [], [], 0.001)
        else:
            self.serial_stalls += 1
        self._serial_seen = self.side.sbg.bytes_written

    def step(self) -> None:
        self.k += 1
        now = self.k * 1000
        self.side.step(now)
        self._serial_barrier()
        self.app.step(now)
        if self.wants_arm and not self.armed:
            self._arm(now)

    def _arm(self, now_us: int) -> None:
        """Arm from ``arm_at_s`` on: an arm key press every 50 ms until the core runs (a press that left it
        not ACTIVE 50 ms later counts as a refusal)."""
        if self.core.mode == Mode.ACTIVE or self.core.mode == Mode.DEGRADED:
            self.armed = True
        elif self.core.mode == Mode.TEST:  # the test stroke runs on the accepted press: no further presses
            self._arm_pressed = False
        elif now_us >= self.cfg.arm_at_s * 1e6 and (now_us // 1000) % 50 == 0:
            self.arm_refusals += self._arm_pressed
            self._arm_pressed = True
            self.ops.arm()

    def run_realtime(self, duration_s: float, after_tick: Callable[[int], None] | None = None,
                     clock: SimClock | None = None):
        """Run ``App.run_realtime`` (the loop ``boomctl run`` uses) on a ``SimClock`` for ``duration_s``,
        the plant following the loop's clock; ``after_tick(now_us)`` runs after every tick (set
        ``self.stop = True`` there to end early). Arms like ``step``. Returns the loop's ``LoopStats``."""
        clock = clock or self.clock
        app = self.app
        hal, hook = app.hal, app.on_tick
        self.stop = False

        def on_tick(now_us: int) -> None:
            if hook is not None:
                hook(now_us)
            if self.wants_arm and not self.armed:
                self._arm(now_us)
            if after_tick is not None:
                after_tick(now_us)

        app.hal = _PlantFollowingHal(self)
        app.on_tick = on_tick
        try:
            return app.run_realtime(duration_s, clock_ns=clock, sleep=clock.sleep,
                                    should_stop=lambda: self.stop, spin_us=0)
        finally:
            app.hal, app.on_tick = hal, hook

    def target_rad(self) -> float:
        """The true target: the bench trajectory, or the ground line under the boom (terrain following)."""
        sc = self.scenario
        if sc.reference == "sine":
            a = sc.reference_args
            return a["amplitude_rad"] * math.sin(a["freq_rad_s"] * self.k * 1e-3)
        return self.side.plant.target_beta_rad

    def close(self) -> None:
        for c in self._closers:
            try:
                c()
            except Exception:
                pass
        self._closers.clear()

    def __enter__(self) -> Rig:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class RunResult:
    def __init__(self, cfg: RunConfig, scenario: Scenario, duration_s: float) -> None:
        self.cfg = cfg
        self.scenario = scenario
        self.duration_s = duration_s
        self.t0, self.t1 = scenario.window(duration_s)
        self.err_true = array("d")  # within the metric window, 1 ms
        self.err_meas = array("d")
        self.u_win = array("d")  # the command handed to the valve, within the window, 1 ms
        self.phi_win = array("d")  # the chassis roll, within the window, 1 ms (the oscillation verdict's forcing)
        self.tilt_ref = array("d")  # the target boom angle to the ground line, with the tips (10 ms)
        self.half_span_m = 0.0
        self.u_max = 10.0
        self.sat = 0
        self.n = 0
        self.series: dict[str, array] = {k: array("d") for k in (
            "t_s", "err_true_rad", "err_meas_rad", "beta_rad", "target_rad", "phi_rad", "u_v",
            "tip_left_m", "tip_right_m")}
        self.modes: dict[str, int] = {}
        self.roll_max_rad = 0.0
        self.arm_refusals = 0
        self.spray: dict | None = None
        self.excitation_name = ""
        self.tips: tuple[array, array] = (array("d"), array("d"))
        self.monitor: dict = {}
        self.also: dict[float, RunResult] = {}  # run(also_s=...): the same run ended earlier

    def summary(self) -> dict:
        if len(self.err_true) == 0:
            raise RuntimeError(f"{self.cfg.controller}: no samples in the metric window {self.t0:.1f}-{self.t1:.1f} s")
        m = roll_metrics_deg(self.err_true)
        mm = roll_metrics_deg(self.err_meas)
        sat = saturation_indices(self.u_win, self.u_max)
        osc = oscillation(self.u_win, self.err_true, self.phi_win)
        tips = (field_yardsticks(*self.tips, tilt_ref_rad=self.tilt_ref, half_span_m=self.half_span_m)
                if len(self.tips[0]) else None)
        out = {"excitation": {"roll_max_deg": math.degrees(self.roll_max_rad), "name": self.excitation_name},
               "metrics": {**{k: m[k] for k in ("Me_deg", "mu_deg", "sigma_deg", "rms_deg")}, **sat, **osc,
                           "tips": tips, "verdict": quality_verdict(sat, osc, self.modes),
                           "measured": {k: mm[k] for k in ("Me_deg", "mu_deg", "sigma_deg")},
                           "modes": self.modes, "arm_refusals": self.arm_refusals, "monitor": self.monitor},
               "spray": self.spray,
               "window": {"start_s": self.t0, "end_s": self.t1,
                          "note": self.scenario.window_note(self.duration_s)}}
        if self.cfg.keep_series:
            out["series"] = {k: list(v) for k, v in self.series.items()}
        return out


def run_steps(cfg: RunConfig) -> int:
    """The number of 1 ms steps ``run(cfg)`` takes."""
    sc = SCENARIOS[cfg.scenario]
    return int(round((sc.duration_s if cfg.duration_s is None else cfg.duration_s) * 1000))


def memoize_excitation(cfg: RunConfig) -> None:
    """Compute the excitation profile ``run(cfg)`` reads into this process's memo (``Excitation.memoize``):
    runs in workers forked after this, and later runs in this process, read it instead of computing it."""
    if cfg.scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {cfg.scenario!r}; choose one of {', '.join(SCENARIOS)}")
    sc = SCENARIOS[cfg.scenario]
    ps = load_plant(cfg.plant_file or sc.plant)
    side_excitation(sc, cfg.seed, ps.truth["half_span_m"], cfg.still, cfg.excitation).memoize(run_steps(cfg) + 1)


def run(cfg: RunConfig, progress: Callable[[float], None] | None = None, also_s: tuple[float, ...] = ()
        ) -> RunResult:
    """Run one controller on one scenario; metrics over the scenario's window.

    ``also_s``: shorter durations whose results come along in ``result.also[d]``: the same run seen as if it
    had ended at d (its own metric window, mode counts, monitor peaks and spray table up to d), equal to
    ``run`` with ``duration_s=d`` (nothing before step d depends on the duration), at no extra stepping."""
    sc = SCENARIOS[cfg.scenario] if cfg.scenario in SCENARIOS else None
    if sc is None:
        raise ValueError(f"unknown scenario {cfg.scenario!r}; choose one of {', '.join(SCENARIOS)}")
    duration = sc.duration_s if cfg.duration_s is None else cfg.duration_s
    n_steps = run_steps(cfg)
    res = RunResult(cfg, sc, duration)
    views = [(res, n_steps)]
    for d in also_s:
        sub = dataclasses.replace(cfg, duration_s=d)
        if not 0 < run_steps(sub) <= n_steps or cfg.keep_series:
            raise ValueError(f"also_s: {d} s must be in (0, {duration}] s, without keep_series")
        views.append((RunResult(sub, sc, d), run_steps(sub)))
    res.also = {r.duration_s: r for r, _ in views[1:]}
    every = max(1, cfg.series_every_ms)
    report_every = max(1, n_steps // 50)
    with Rig(cfg) as rig:
        rig.side.excitation.memoize(n_steps + 1)   # the next run of this profile in this process reads it
        plant, tel, core = rig.side.plant, rig.core.telemetry, rig.core
        u_lim = 0.999 * core.u_max
        # per view: result, last step, window, mode counts, tips
        obs = [(r, n, int(r.t0 * 1000), int(r.t1 * 1000), {}, r.tips) for r, n in views]
        for r, _, _, _, _, _ in obs:
            r.u_max = core.u_max
            r.half_span_m = plant.p["half_span_m"]
        for k in range(1, n_steps + 1):
            rig.step()
            target = rig.target_rad()
            beta = plant.beta_rad
            e_true = beta - target
            e_meas = tel.beta_rad - tel.x1d_rad
            phi = plant.phi_rad
            for r, n, t0_k, t1_k, modes, (tl, tr) in obs:
                if k > n:
                    continue
                modes[core.sup.mode] = modes.get(core.sup.mode, 0) + 1
                if abs(phi) > r.roll_max_rad:
                    r.roll_max_rad = abs(phi)
                if t0_k <= k <= t1_k:
                    r.err_true.append(e_true)
                    r.err_meas.append(e_meas)
                    r.n += 1
                    r.sat += abs(core.command.u_v) >= u_lim
                    r.u_win.append(core.command.u_v)
                    r.phi_win.append(phi)
                    if k % 10 == 0:  # the tips every 10 ms: the spray table and the field's yardsticks
                        tl.append(plant.tip_left_height_m)
                        tr.append(plant.tip_right_height_m)
                        r.tilt_ref.append(target - plant.ground_angle_rad)
                if k == n:
                    _finish(r, rig, modes)
            if cfg.keep_series and k % every == 0:
                s = res.series
                s["t_s"].append(k * 1e-3)
                s["err_true_rad"].append(e_true)
                s["err_meas_rad"].append(e_meas)
                s["beta_rad"].append(beta)
                s["target_rad"].append(target)
                s["phi_rad"].append(phi)
                s["u_v"].append(core.command.u_v)
                s["tip_left_m"].append(plant.tip_left_height_m)
                s["tip_right_m"].append(plant.tip_right_height_m)
            if progress is not None and k % report_every == 0:
                progress(k / n_steps)
    return res


def _finish(res: RunResult, rig: Rig, modes: dict[int, int]) -> None:
    """What a run reports at its last step (modes, monitor peaks, spray table)."""
    res.modes = {Mode(m).name: n for m, n in sorted(modes.items())}
    res.excitation_name = rig.side.excitation.name
    res.arm_refusals = rig.arm_refusals
    sup = rig.core.sup
    res.monitor = {"peak_spool_residual": sup.peak_spool_err, "peak_direction_ms": sup.peak_dir_us / 1000.0,
                   "peak_stuck_swing": sup.peak_stuck_swing, "peak_track_err_rad": sup.peak_track_err,
                   "latched": int(sup.latched)}
    if res.scenario.spray:
        from sim_target import spray
        tl, tr = res.tips
        speed = getattr(rig.side.excitation, "speed_m_s", 4.0 / 3.6)
        res.spray = {"cv_pct": spray.cv_table(tl, tr, 0.01, speed, rig.side.ps.truth["half_span_m"])}
