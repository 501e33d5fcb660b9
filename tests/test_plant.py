"""SIL plant physics checks against hand calculations (issue 3 "Done when")."""

from __future__ import annotations

import math

import pytest

from sim_target.excitation import LabPlatform, make_excitation
from sim_target.params import G_M_S2, areas_m2, load_plant, nominal_calibration
from sim_target.plant import DEFAULT_SUBSTEPS, Plant, measure_realtime_factor


def _g1_0(p):
    c = nominal_calibration(p)
    lq, lr, l20 = c["l_pq_m"], c["l_pr_m"], c["l20_m"]
    c0 = (lq * lq + lr * lr - l20 * l20) / (2 * lq * lr)
    return lq * lr * math.sqrt(1 - c0 * c0) / l20


@pytest.mark.parametrize("u, sign", [(10.0, +1), (-10.0, -1)])
def test_stall_torque_extend_retract(u, sign):
    """Mechanism held at zeta = 0, valve full open: torque -> g1 (A1 Ps - A2 Pr) or g1 (A2 Ps - A1 Pr)."""
    p = load_plant("lab").nominal
    a1, a2 = areas_m2(p)
    ps, pr = p.supply_pressure_pa, p.return_pressure_pa
    g1 = _g1_0(p)
    want = g1 * (a1 * ps - a2 * pr) if sign > 0 else -g1 * (a2 * ps - a1 * pr)
    plant = Plant(p)
    for _ in range(2000):
        plant.step(u, True)
        plant.th = plant.thd = plant.be = plant.bed = 0.0      # the pin that holds the mechanism
    got = plant.g1_m_rad * plant.cylinder_force_n
    assert got == pytest.approx(want, rel=0.01)
    assert abs(want) == pytest.approx(6791 if sign > 0 else 4708, rel=0.005)


def _omega_h_analytic(p):
    a1, a2 = areas_m2(p)
    c = nominal_calibration(p)
    kh = p.bulk_modulus_pa * (a1 * a1 / c["v01_m3"] + a2 * a2 / c["v02_m3"]) * _g1_0(p) ** 2
    ip = p.boom_inertia_cog_kgm2 + p.boom_mass_kg * p.cog_below_p_m ** 2
    return math.sqrt((kh + p.boom_mass_kg * G_M_S2 * p.cog_below_p_m) / ip)


@pytest.mark.parametrize("name", ["lab", "field"])
def test_oil_column_natural_frequency(name):
    """1-DOF (pendulum locked), valve blocked, no friction or leakage: omega_h^2 = (K_h + M g d) / I_P.

    (With leakage the sealed asymmetric cylinder creeps out faster than this tiny oscillation.)
    """
    p = load_plant(name).nominal.replace(lap_frac=0.0, joint_coulomb_nm=0.0, seal_coulomb_n=0.0,
                                         mount_coulomb_nm=0.0, leakage_m3_s_pa=0.0)
    plant = Plant(p, one_dof=True)
    plant.bed = 2e-3
    crossings, prev = [], plant.be
    for _ in range(6000):
        plant.step(0.0, False)
        if prev < 0.0 <= plant.be or prev > 0.0 >= plant.be:
            crossings.append(plant.t_s)
        prev = plant.be
    assert len(crossings) >= 5
    period = 2 * (crossings[-1] - crossings[0]) / (len(crossings) - 1)
    w = 2 * math.pi / period
    want = _omega_h_analytic(p)
    print(f"{name}: omega_h measured {w:.3f} rad/s, analytic {want:.3f} rad/s")
    assert w == pytest.approx(want, rel=0.10)
    if name == "lab":
        assert want == pytest.approx(10.3, rel=0.02)        # model_notes §1.1


def test_static_equilibrium_under_gravity():
    """Still chassis, sealed valve, balanced pressures: the plant stays put; a tilted start settles back."""
    p = load_plant("field").nominal.replace(lap_frac=0.0, leakage_m3_s_pa=0.0)
    plant = Plant(p)
    for _ in range(3000):
        plant.step(0.0, False)
    assert abs(plant.be) < 1e-9 and abs(plant.th) < 1e-9
    assert abs(plant.cylinder_force_n) < 1e-3
    # a pendulum push: gravity + mount bring it back to vartheta = 0, boom held by the oil column
    plant.thd = 0.05
    for _ in range(10000):
        plant.step(0.0, False)
    assert abs(plant.thd) < 1e-4 and abs(plant.bed) < 1e-4
    assert abs(plant.th) < 2e-3                             # within the mount's Coulomb band


def test_energy_never_grows_with_valve_blocked():
    p = load_plant("field").truth.replace(lap_frac=0.0)
    plant = Plant(p)
    plant.be, plant.bed, plant.thd = 0.03, 0.1, -0.05
    e_prev = plant.energy_j()
    e0 = e_prev
    for _ in range(8000):
        plant.step(0.0, False)
        e = plant.energy_j()
        assert e <= e_prev + 1e-7, f"energy grew by {e - e_prev} J at t={plant.t_s}"
        e_prev = e
    assert e_prev < e0


@pytest.mark.parametrize("name", ["lab", "field"])
def test_end_stops_and_pressure_bounds_under_saturated_command(name):
    p = load_plant(name).truth
    plant = Plant(p, make_excitation(name, half_span_m=p.half_span_m))
    lo_p, hi_p = p.cavitation_pa, p.relief_pa + 1e6
    smin, smax = 1.0, 0.0
    for k in range(9000):
        plant.step(10.0 if (k // 3000) % 2 == 0 else -10.0, True)
        s = plant.stroke_m
        smin, smax = min(smin, s), max(smax, s)
        assert lo_p <= plant.p_a_pa <= hi_p and lo_p <= plant.p_b_pa <= hi_p
        assert -1.0 <= plant.spool <= 1.0
    assert 0.0 <= smin < 0.01 and 0.17 < smax <= p.stroke_length_m      # it did reach both cushions


def test_null_force_drift_of_asymmetric_cylinder():
    """Symmetric underlapped valve at null: (A1 - A2) P0 pushes the cylinder out (model_notes #11)."""
    plant = Plant(load_plant("lab").truth)
    s0 = plant.stroke_m
    for _ in range(3000):
        plant.step(0.0, True)
    assert plant.stroke_m > s0 + 1e-3


def test_rigid_boom_follows_chassis():
    exc = LabPlatform()
    plant = Plant.rigid_boom(load_plant("lab").truth, exc)
    for _ in range(3250):
        plant.step(5.0, True)
    assert abs(plant.phi_rad) > 0.01
    assert plant.beta_rad == pytest.approx(plant.phi_rad, abs=1e-12)
    assert plant.tip_right_height_m - plant.tip_left_height_m == pytest.approx(
        2 * 14.0 * math.sin(plant.phi_rad), rel=1e-9)


def _field_run(substeps, duration_s):
    plant = Plant.from_scenario("field", substeps=substeps)
    out = []
    for _ in range(int(duration_s * 1000)):
        u = -60.0 * (plant.be - plant.target_beta_rad) - 15.0 * plant.bed      # a plain PD on truth
        plant.step(u, True)
        out.append(plant.be)
    return out


@pytest.mark.slow
def test_convergence_30s_field_run():
    """Chosen step vs 10x smaller: difference < 1 % of the RMS boom angle (measured: ~1e-7 %). 30 s (was
    60 s; the 10x run is the suite's cost): it spans the ruts' slowest component (40 m at 4 km/h, 36 s) to
    within its last fraction and dozens of chassis-mode cycles; an error that grows with time grows here."""
    a = _field_run(DEFAULT_SUBSTEPS, 30.0)
    b = _field_run(10 * DEFAULT_SUBSTEPS, 30.0)
    rms = math.sqrt(sum(x * x for x in b) / len(b))
    diff = math.sqrt(sum((x - y) ** 2 for x, y in zip(a, b)) / len(b))
    assert rms > math.radians(0.2)
    assert diff < 0.01 * rms


def test_field_excitation_roll_peak():
    exc = make_excitation("field", seed=1)
    assert 5.0 <= math.degrees(exc.roll_max_rad(60.0)) <= 6.0


def test_realtime_factor_is_measurable():
    assert measure_realtime_factor("field", 0.5) > 0.0
