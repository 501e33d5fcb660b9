"""Dev tuning loop (not the SIL): plant truth (+ simple sensor noise) straight into core.inputs.

python -m host_tools.dev.core_devloop --scenario lab --laws nrcdc,flc,rfc,vfpi [--duration S] [--set k3=60]
Metric: Me, mu, sigma of |beta_true - target| in deg (lab: last 3 of the periods; field: after 5 s).
"""

from __future__ import annotations

import argparse
import math
import random

from firmware.core import Core
from sim_target.params import load_plant, nominal_calibration
from sim_target.plant import Plant


def calibration_for(scenario: str, param_error: float = 0.0) -> dict[str, float]:
    ps = load_plant(scenario)
    nom = dict(ps.nominal)
    cal = nominal_calibration(nom)
    cal["i_p_kgm2"] = nom["boom_inertia_cog_kgm2"] + nom["boom_mass_kg"] * nom["cog_below_p_m"] ** 2
    cal["stroke_max_m"] = nom["stroke_length_m"]
    if param_error:
        for k in ("theta1", "theta2", "theta3", "theta4", "theta5", "theta6"):
            cal[k] *= 1.0 + param_error
    return cal


def run(scenario: str, law: str, duration_s: float, overrides: dict[str, float] | None = None,
        seed: int = 1, noise: bool = True, param_error: float = 0.0, float32: bool = False,
        rigid: bool = False) -> dict[str, float]:
    cal = calibration_for(scenario, param_error)
    if scenario == "field":
        cal["half_span_m"] = load_plant(scenario).nominal["half_span_m"]
    cal.update(overrides or {})
    plant = Plant.from_scenario(scenario, seed=seed, rigid=rigid)
    core = Core(cal, law, float32=float32)
    if core.param_error:
        raise SystemExit(core.param_error)
    if scenario == "lab":
        core.set_reference("sine", amplitude_rad=0.05, freq_rad_s=1.0)
    else:
        core.set_reference("terrain")
    rng = random.Random(seed)
    po_a = rng.uniform(-0.2e6, 0.2e6)
    po_b = rng.uniform(-0.2e6, 0.2e6)
    inp = core.inputs
    u, en = 0.0, False
    errs = []
    sat = 0
    n = int(duration_s * 1000)
    t_from = duration_s - 3 * 2 * math.pi if scenario == "lab" else 5.0
    imu_roll = imu_rate = 0.0
    tl = tr = 1.0
    armed = False
    for k in range(1, n + 1):
        now = k * 1000
        plant.step(u, en)
        g = rng.gauss if noise else (lambda m, s: m)
        s = plant.stroke_m + (rng.uniform(-2.5e-6, 2.5e-6) if noise else 0.0)
        if noise:
            s = round(s * 1e6) * 1e-6
        inp.stroke_m.update(s, now)
        inp.p_a_pa.update(plant.p_a_pa + (po_a + g(0, 0.02e6) if noise else 0.0), now)
        inp.p_b_pa.update(plant.p_b_pa + (po_b + g(0, 0.02e6) if noise else 0.0), now)
        if k % 5 == 0 or k == 1:  # IMU 200 Hz
            imu_roll = plant.vartheta_rad + g(0, math.radians(0.025))
            imu_rate = plant.vartheta_dot_rad_s + g(0, math.radians(0.03))
            imu_rate += 1e-9 * (k % 3)
        inp.imu_roll_rad.update(imu_roll, now)
        inp.imu_rate_rad_s.update(imu_rate, now)
        if k % 20 == 0 or k == 1:  # tips 50 Hz
            tl = plant.tip_left_height_m + g(0, 0.001)
            tr = plant.tip_right_height_m + g(0, 0.001)
            inp.tip_left_m.update(tl, now)
            inp.tip_right_m.update(tr, now)
        inp.valve_spool.update(plant.spool, now)
        cmd = core.tick(now)
        u, en = cmd.u_v, cmd.enable
        if k == 20 and not rigid:
            armed = core.arm()
            if not armed:
                raise SystemExit(core.arm_reason())
        t = plant.t_s
        if t >= t_from:
            target = 0.05 * math.sin(t) if scenario == "lab" else plant.target_beta_rad
            errs.append(abs(plant.beta_rad - target))
            sat += abs(u) >= cal.get("u_max_v", 10.0) * 0.999
    me = max(errs)
    mu = sum(errs) / len(errs)
    sd = math.sqrt(sum((e - mu) ** 2 for e in errs) / len(errs))
    d = 180.0 / math.pi
    return {"Me_deg": me * d, "mu_deg": mu * d, "sigma_deg": sd * d, "sat_pct": 100.0 * sat / len(errs),
            "mode": int(core.mode), "faults": core.telemetry.faults}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenario", default="lab")
    ap.add_argument("--laws", default="nrcdc,flc,rfc,vfpi")
    ap.add_argument("--duration", type=float, default=0.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--param-error", type=float, default=0.0)
    ap.add_argument("--no-noise", action="store_true")
    ap.add_argument("--float32", action="store_true")
    ap.add_argument("--set", action="append", default=[])
    a = ap.parse_args()
    dur = a.duration or (8 * 2 * math.pi if a.scenario == "lab" else 60.0)
    ov = {kv.split("=")[0]: float(kv.split("=")[1]) for kv in a.set}
    for law in a.laws.split(","):
        if law == "rigid":
            r = run(a.scenario, "vfpi", dur, ov, a.seed, not a.no_noise, rigid=True)
        else:
            r = run(a.scenario, law, dur, ov, a.seed, not a.no_noise, a.param_error, a.float32)
        print(f"{law:6s} Me {r['Me_deg']:.4f}  mu {r['mu_deg']:.4f}  sigma {r['sigma_deg']:.4f}  "
              f"sat {r['sat_pct']:.1f} %  mode {r['mode']} faults {r['faults']:#x}", flush=True)


if __name__ == "__main__":
    main()
