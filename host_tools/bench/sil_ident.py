"""Identification runs against the SIL plant, and the "true" parameters a plant set implies.

``simulate_direct`` drives ``sim_target.plant.Plant`` (the truth set, still platform: bench identification)
with an excitation plan (``host_tools.bench.excite``) through the hold loop on the *measured* joint angle, and
records what the rig's sensors deliver, through the SIL's own sensor models (``sim_target.sensors``). It is
the math-level path (no drivers, no bus) for the identifier's unit tests (tests/test_identify.py);
``boom-bench identify --sil`` runs the excitation through the lockstep runner and the real drivers
instead (tests/test_identify_sil.py).
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping

import numpy as np

from host_tools.bench import excite
from host_tools.bench.identify import Recording

DEG = math.pi / 180.0


def true_params(plant_set: Mapping[str, float]) -> dict[str, float]:
    """nominal_calibration(set) plus I_P and the pendulum coupling kappa = M d l1 / I_P."""
    from sim_target.params import nominal_calibration
    out = dict(nominal_calibration(plant_set))
    ip = plant_set["boom_inertia_cog_kgm2"] + plant_set["boom_mass_kg"] * plant_set["cog_below_p_m"] ** 2
    out["i_p_kgm2"] = ip
    out["kappa"] = plant_set["boom_mass_kg"] * plant_set["cog_below_p_m"] * plant_set["pendulum_length_m"] / ip
    return out


def default_plan(scenario: str, seed: int = 1, duration_s: float = 60.0) -> excite.Plan:
    """A PRBS plan that excites both the slow (gravity, friction) and the oil-column dynamics."""
    if scenario == "field":
        return excite.Plan(kind="prbs", duration_s=duration_s, amplitude_v=1.5, u_limit_v=6.0, kp_v_rad=30.0,
                           bit_s=0.08, seed=seed, steps_rad=(0.0, 0.04, -0.04, 0.0), angle_limit_rad=0.12)
    return excite.Plan(kind="prbs", duration_s=duration_s, amplitude_v=1.0, u_limit_v=4.0, kp_v_rad=40.0,
                       bit_s=0.3, seed=seed, steps_rad=(0.0, 0.04, -0.04, 0.0), angle_limit_rad=0.12)


def simulate_direct(scenario: str = "lab", seed: int = 1, plan: excite.Plan | None = None,
                    params_path: str | None = None, progress: bool = False,
                    noise: bool = True) -> tuple[Recording, dict[str, float]]:
    """Run ``plan`` on the truth plant; return (recording, true parameters).

    The sensors are the SIL's own models (``sim_target.sensors.SensorSuite``, the seed the lockstep rig
    gives them); the recording is built as ``recording_from_seam`` builds it from a log: every channel's
    samples at their own times, linearly interpolated onto the 1 ms grid. The spool is reported at 100 Hz
    with the CAN resolution, as the valve does. ``noise=False`` switches every sensor's noise, offset and
    quantisation off (the identifier's exactness check). The true pressure-sensor offsets are returned in
    the truth as ``p_a_offset_pa``/``p_b_offset_pa`` (what a pump-off ``boom-bench zero`` measures).
    """
    from sim_target.params import load_plant
    from sim_target.plant import Plant
    from sim_target.sensors import SensorSuite
    ps = load_plant(params_path or scenario)
    truth = ps.truth
    plan = plan or default_plan(scenario, seed)
    plant = Plant(truth, None, seed=seed)
    # noise=False: an ideal gyro too (no bias, no drift)
    sensors = SensorSuite(plant, truth, seed=seed + 1000, **({} if noise else
                                                           {"gyro_bias_rad_s": 0.0, "gyro_drift_rad_s_sqrt_s": 0.0}))
    names = {"stroke_m": sensors.stroke, "p_a_pa": sensors.p_a, "p_b_pa": sensors.p_b,
             "imu_roll_rad": sensors.imu_roll, "imu_rate_rad_s": sensors.imu_rate}
    if not noise:
        for m in names.values():
            m.noise = m.offset = m.quantum = 0.0
            m.rate_hz, m._period_s = 1000.0, 1e-3
    n = int(round(plan.total_s * 1000))
    t = np.arange(n) * 1e-3
    smp: dict[str, tuple[list[float], list[float]]] = {k: ([], []) for k in (*names, "spool")}
    lk = plant.lk
    u_rec = np.empty(n)
    ref = excite.reference(plan, t)
    sig = excite.signal(plan, t)
    for k in range(n):
        now_us = k * 1000
        for key, m in names.items():
            before = m._t_next
            v = m.measure(now_us)
            if m._t_next != before:        # the model took a new sample
                smp[key][0].append(t[k])
                smp[key][1].append(v)
        if k % 10 == 0 or not noise:
            smp["spool"][0].append(t[k])
            smp["spool"][1].append(round(plant.spool * 1e4) * 1e-4 if noise else plant.spool)
        stroke = smp["stroke_m"][1][-1]
        # hold loop on the measured joint angle (the bench computes zeta from the stroke, eq. 1)
        zeta_m = lk.zeta_rad(stroke)
        u = excite.hold_command(plan, ref[k], sig[k], zeta_m)
        why = excite.check_limits(plan, zeta_m, plant.zeta_dot_rad_s)
        if why is not None:
            raise RuntimeError(f"SIL excitation aborted at t = {t[k]:.2f} s: {why}")
        u_rec[k] = u
        plant.step(u, True)
        if progress and k % 2000 == 0:
            frac = k / n
            sys.stderr.write(f"\rsil excite [{'#' * int(30 * frac)}{'.' * (30 - int(30 * frac))}] {frac * 100:5.1f}%")
            sys.stderr.flush()
    if progress:
        sys.stderr.write(f"\rsil excite [{'#' * 30}] 100.0%\n")
    arr = {k: (np.asarray(ts), np.asarray(vs)) for k, (ts, vs) in smp.items()}
    ch = {k: np.interp(t, *arr[k]) for k in (*names, "spool")}
    periods = {k: float(np.median(np.diff(arr[k][0]))) for k in arr}
    r = Recording(t_s=t, u_v=u_rec, source=f"sil:{scenario}:seed{seed}", spool_samples=arr["spool"],
                  imu_rate_samples=arr["imu_rate_rad_s"], interp_period_s=periods, **ch)
    out = true_params(truth)
    out["p_a_offset_pa"], out["p_b_offset_pa"] = sensors.p_a.offset, sensors.p_b.offset
    return r, out


def nominal_params(scenario: str, params_path: str | None = None) -> dict[str, float]:
    """The data-sheet calibration (what the bench starts from) for a scenario."""
    from sim_target.params import load_plant, nominal_calibration
    return dict(nominal_calibration(load_plant(params_path or scenario).nominal))
