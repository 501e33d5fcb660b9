"""Identification (host_tools.bench.identify) on SIL plant data with sensor noise, <= 60 s of excitation."""

from __future__ import annotations

import numpy as np
import pytest

from host_tools.bench import excite, identify, sil_ident
from host_tools.bench.identify_cli import main as bench_main

_CACHE: dict = {}
_REC: dict = {}  # (scenario, seed, noise) -> (recording, truth): simulate_direct is deterministic


RUNS = [(sc, sd) for sc in ("field", "lab") for sd in (1, 2, 3)]
pytestmark = pytest.mark.timeout(900)  # the first test runs all six; one xdist group (tests/conftest.py)


def _frozen(rec):
    """The recording with its arrays read-only: tests share it, so none may change it for another."""
    for v in vars(rec).values():
        for a in (v if isinstance(v, tuple) else (v,)):
            if isinstance(a, np.ndarray):
                a.setflags(write=False)
    return rec


def _recording(scenario, seed, noise=True):
    """``simulate_direct(scenario, seed, noise=noise)`` once per module (the default plan): every test that
    reads the same run gets the same one, read-only."""
    key = (scenario, seed, noise)
    if key not in _REC:
        rec, truth = sil_ident.simulate_direct(scenario, seed, noise=noise)
        _REC[key] = (_frozen(rec), truth)
    return _REC[key]


def _one(key):
    scenario, seed = key
    rec, truth = sil_ident.simulate_direct(scenario, seed)
    # the pressure offsets as a pump-off zero measures them (tests/test_zero.py: within 1 kPa)
    cal = {**sil_ident.nominal_params(scenario), "p_a_offset_pa": truth["p_a_offset_pa"],
           "p_b_offset_pa": truth["p_b_offset_pa"]}
    return key, (identify.identify(rec, cal), truth), rec


def _run(scenario, seed):
    if (scenario, seed) not in _CACHE:
        # deterministic and independent: two forked workers halve the wall time (as host_tools.sim.compare)
        import multiprocessing as mp
        todo = [k for k in RUNS if k not in _CACHE]
        with mp.get_context("fork").Pool(2) as pool:
            for k, res, rec in pool.map(_one, todo):
                _CACHE[k] = res
                _REC.setdefault((*k, True), (_frozen(rec), res[1]))
            pool.close()
            pool.join()
    return _CACHE[(scenario, seed)]


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["field", "lab"])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_hydraulic_theta_within_5_percent(scenario, seed):
    res, truth = _run(scenario, seed)
    for k in ("theta4", "theta5"):
        assert res.estimates[k].value == pytest.approx(truth[k], rel=0.05), k


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["field", "lab"])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_other_params_ci_contains_truth(scenario, seed):
    res, truth = _run(scenario, seed)
    bad = [k for k in ("theta1", "theta2", "theta3", "theta6", "i_p_kgm2", "kappa")
           if not res.estimates[k].ci95[0] <= truth[k] <= res.estimates[k].ci95[1]]
    assert not bad, bad


def test_noise_free_recovers_the_plant_exactly():
    """With every sensor ideal the identifier is exact up to its model structure (the 1-DOF theta of the
    2-DOF plant, the smoothed Coulomb shapes, the lab valve's underlap): I_P within 0.2 %, theta4/5 within
    2 % and the lab's dead volume found within the profile's floor (2 % of the chamber volume)."""
    rec, truth = _recording("lab", 1, noise=False)
    res = identify.identify(rec, sil_ident.nominal_params("lab"))
    assert res.estimates["i_p_kgm2"].value == pytest.approx(truth["i_p_kgm2"], rel=0.002)
    for k in ("theta4", "theta5"):
        assert res.estimates[k].value == pytest.approx(truth[k], rel=0.02), k
    # truth: data-sheet dead volumes 4.0e-5 m^3, the rig's 4.6e-5 (v02 = 1.19e-4 m^3: the floor is 2.4e-6)
    assert res.options["dead_volume_add_m3"] == pytest.approx(6e-6, abs=2.4e-6)


def test_dead_volume_given_is_used_and_named():
    rec, truth = _recording("lab", 1, noise=False)
    res = identify.identify(rec, sil_ident.nominal_params("lab"), identify.Options(dead_volume_add_m3=0.0))
    assert res.options["dead_volume_add_m3"] == 0.0 and res.options["dead_volume_note"] == "given"
    # the data-sheet volume is 4 % small for this rig: theta5 comes out low by about that
    assert res.estimates["theta5"].value == pytest.approx(0.96 * truth["theta5"], rel=0.01)


def test_spool_model_recovers_the_field_valve():
    rec, _ = _recording("field", 1)
    m = identify.fit_spool_model(rec.t_s, rec.u_v / 10.0, rec.spool_samples)
    assert m.freq_hz == pytest.approx(12.0, rel=0.03) and m.damping == pytest.approx(0.8, abs=0.05)


def test_white_noise_std_reads_the_gyro_noise():
    rec, _ = _recording("field", 2)
    sigma = identify.white_noise_std(rec.imu_rate_samples[1])
    assert sigma == pytest.approx(np.radians(0.03), rel=0.1)


def test_low_excitation_refused():
    plan = excite.Plan(kind="chirp", duration_s=15.0, amplitude_v=0.001, steps_rad=(0.0,))
    rec, _ = sil_ident.simulate_direct("field", 1, plan=plan)
    with pytest.raises(identify.NotExcitingError, match="not exciting enough"):
        identify.identify(rec, sil_ident.nominal_params("field"))


def test_recording_validation_names_problem():
    t = np.arange(200) * 1e-3
    z = np.zeros(200)
    with pytest.raises(identify.IdentificationError, match="stroke_m has 10 samples"):
        identify.Recording(t, z[:10], z, z, z, z, z)
    bad = z.copy()
    bad[3] = np.nan
    with pytest.raises(identify.IdentificationError, match="p_a_pa has 1 non-finite"):
        identify.Recording(t, z, bad, z, z, z, z)


def test_excite_limits():
    p = excite.Plan(amplitude_v=2.0, u_limit_v=3.0)
    t = np.arange(0, p.total_s, 0.01)
    assert np.max(np.abs(excite.signal(p, t))) <= 2.0 + 1e-12
    assert excite.command(p, 10.0, 1.0) == -3.0
    assert excite.check_limits(p, p.hold_rad + p.angle_limit_rad * 1.01, 0.0) is not None
    assert excite.check_limits(p, p.hold_rad, 0.0) is None
    for bad in (dict(amplitude_v=5.0, u_limit_v=3.0), dict(kind="sine"), dict(angle_limit_rad=0.5),
                dict(steps_rad=(0.1,), angle_limit_rad=0.08)):
        with pytest.raises(excite.ExciteError):
            excite.Plan(**bad)
    assert abs(excite.mls(9).sum()) == 1.0


def test_cli_argument_errors(capsys):
    with pytest.raises(SystemExit):
        bench_main(["identify"])
    with pytest.raises(SystemExit):
        bench_main(["identify", "--sil", "--log", "x"])
    assert bench_main(["identify", "--log", "/nonexistent-dir"]) == 2  # bad input: one line, exit 2
    assert "not a directory" in capsys.readouterr().err


@pytest.mark.slow
def test_report_writes_plots_and_table(tmp_path):
    from host_tools.report import write_identify_report
    res, truth = _run("field", 1)
    path = write_identify_report(res, str(tmp_path), sil_ident.nominal_params("field"), truth)
    text = open(path, encoding="utf-8").read()
    for k in ("theta4", "i_p_kgm2", "kappa"):
        assert f"| {k} |" in text
    for png in ("fits.png", "residual_spectrum.png", "estimates.png", "dead_volume.png"):
        assert (tmp_path / png).stat().st_size > 5000, png
    assert res.mech.y is not None and res.mech.y.size == res.mech.residual.size



@pytest.mark.slow
def test_calibration_carries_the_identified_chamber_volumes():
    """theta5 = beta_e / I_P is identified against V + dv; the law uses theta5 with the calibration's V, so
    the calibration must carry V + dv (else the dead-volume error returns in beta_e / V)."""
    from firmware.params import defaults
    from host_tools.bench.identify_cli import calibration_from
    res, truth = _run("lab", 1)
    base = {**defaults(), **sil_ident.nominal_params("lab")}
    cal, rep = calibration_from(base, res)
    dv = res.options["dead_volume_add_m3"]
    assert dv > 2e-6 and "dead_volume" in rep["notes"]
    for k in ("v01_m3", "v02_m3"):
        assert cal[k] == pytest.approx(base[k] + dv)
    from sim_target.params import load_plant, nominal_calibration
    true_v = nominal_calibration(load_plant("lab").truth)
    assert cal["v01_m3"] == pytest.approx(true_v["v01_m3"], rel=0.02)


@pytest.mark.slow
def test_valve_without_spool_feedback_is_profiled():
    """No spool reports: the 12 Hz field valve's lag is profiled on the x3 residual (taking the command as
    the flow put theta4 77 % low)."""
    import dataclasses
    rec, truth = _recording("field", 1)
    rec = dataclasses.replace(rec, spool=None, spool_samples=None,
                              interp_period_s={k: v for k, v in rec.interp_period_s.items() if k != "spool"})
    cal = {**sil_ident.nominal_params("field"), "p_a_offset_pa": truth["p_a_offset_pa"],
           "p_b_offset_pa": truth["p_b_offset_pa"]}
    res = identify.identify(rec, cal)
    sm = res.options["spool_model"]
    assert sm["used"] and sm["freq_hz"] == pytest.approx(12.0, rel=0.1) and sm["damping"] == pytest.approx(0.8, abs=0.1)
    for k in ("theta4", "theta5"):
        assert res.estimates[k].value == pytest.approx(truth[k], rel=0.05), k
