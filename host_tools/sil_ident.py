"""Identification runs against the SIL plant, and the "true" parameters a plant set implies.

``simulate_direct`` drives ``sim_target.plant.Plant`` (the truth set, still platform: bench identification)
with an excitation plan (``host_tools.excite``) through the hold loop on the *measured* joint angle, and
records what the rig's sensors would deliver: the models below follow shared/docs/model_notes.md §2
"Sensors" (stroke +-2.5 um uniform noise and 1 um quantisation; pressures with a fixed offset U(+-0.2 MPa)
per sensor and seed plus 0.02 MPa white noise and the 1 kPa CAN resolution; IMU roll at 200 Hz zero-order
hold with 0.025 deg noise, gyro 0.03 deg/s; the valve's spool feedback at the CAN resolution 1e-4). It is
the math-level path (no drivers) for the identifier's unit tests (tests/test_identify.py);
``boom-bench identify --sil`` runs the excitation through the lockstep runner and the real drivers
instead (tests/test_identify_sil.py). Its noise models repeat sim_target.sensors in simplified form; moving
them onto SensorSuite is open.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping

import numpy as np

from host_tools import excite
from host_tools.identify import Recording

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
    """Run ``plan`` on the truth plant; return (recording, true parameters)."""
    from sim_target.params import load_plant
    from sim_target.plant import Plant
    ps = load_plant(params_path or scenario)
    truth = ps.truth
    plan = plan or default_plan(scenario, seed)
    rng = np.random.default_rng(1000 + seed)
    plant = Plant(truth, None, seed=seed)
    n = int(round(plan.total_s * 1000))
    t = np.arange(n) * 1e-3
    rec = {k: np.empty(n) for k in ("stroke_m", "p_a_pa", "p_b_pa", "imu_roll_rad", "imu_rate_rad_s", "u_v", "spool")}
    off_a, off_b = rng.uniform(-0.2e6, 0.2e6, 2)
    ns = 1.0 if noise else 0.0
    if not noise:
        off_a = off_b = 0.0
    zeta0 = plant.zeta0
    lq, lr, l20, s0 = truth["l_pq_m"], truth["l_pr_m"], truth["l20_m"], truth["stroke_at_l20_m"]
    imu_roll = imu_rate = 0.0
    u = 0.0
    ref = excite.reference(plan, t)
    sig = excite.signal(plan, t)
    for k in range(n):
        stroke = plant.stroke_m + ns * rng.uniform(-2.5e-6, 2.5e-6)
        stroke = round(stroke * 1e6) * 1e-6
        pa = round((plant.p_a_pa + off_a + ns * rng.normal(0, 0.02e6)) / 1e3) * 1e3
        pb = round((plant.p_b_pa + off_b + ns * rng.normal(0, 0.02e6)) / 1e3) * 1e3
        if k % 5 == 0 or not noise:
            imu_roll = plant.vartheta_rad + ns * rng.normal(0, 0.025 * DEG)
            imu_rate = plant.vartheta_dot_rad_s + ns * rng.normal(0, 0.03 * DEG)
        # hold loop on the measured joint angle (the bench computes zeta from the stroke, eq. 1)
        l2 = l20 + (stroke - s0)
        zeta_m = math.acos(max(-1.0, min(1.0, (lq * lq + lr * lr - l2 * l2) / (2 * lq * lr)))) - zeta0
        u = excite.hold_command(plan, ref[k], sig[k], zeta_m)
        why = excite.check_limits(plan, zeta_m, plant.zeta_dot_rad_s)
        if why is not None:
            raise RuntimeError(f"SIL excitation aborted at t = {t[k]:.2f} s: {why}")
        rec["stroke_m"][k] = stroke
        rec["p_a_pa"][k] = pa
        rec["p_b_pa"][k] = pb
        rec["imu_roll_rad"][k] = imu_roll
        rec["imu_rate_rad_s"][k] = imu_rate
        rec["u_v"][k] = u
        rec["spool"][k] = round(plant.spool * 1e4) * 1e-4
        plant.step(u, True)
        if progress and k % 2000 == 0:
            frac = k / n
            sys.stderr.write(f"\rsil excite [{'#' * int(30 * frac)}{'.' * (30 - int(30 * frac))}] {frac * 100:5.1f}%")
            sys.stderr.flush()
    if progress:
        sys.stderr.write(f"\rsil excite [{'#' * 30}] 100.0%\n")
    r = Recording(t_s=t, source=f"sil:{scenario}:seed{seed}", **rec)
    return r, true_params(truth)


def nominal_params(scenario: str, params_path: str | None = None) -> dict[str, float]:
    """The data-sheet calibration (what the bench starts from) for a scenario."""
    from sim_target.params import load_plant, nominal_calibration
    return dict(nominal_calibration(load_plant(params_path or scenario).nominal))
