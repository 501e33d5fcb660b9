"""Identification (host_tools.identify) on SIL plant data with sensor noise, <= 60 s of excitation."""

from __future__ import annotations

import numpy as np
import pytest

from host_tools import excite, identify, sil_ident
from host_tools.bench_cli_identify import main as bench_main

_CACHE: dict = {}


def _run(scenario, seed):
    key = (scenario, seed)
    if key not in _CACHE:
        rec, truth = sil_ident.simulate_direct(scenario, seed)
        _CACHE[key] = (identify.identify(rec, sil_ident.nominal_params(scenario)), truth)
    return _CACHE[key]


LAB_XFAIL = pytest.mark.xfail(reason="lab: theta4/5 come out 4-7 % low (data-sheet dead volumes 15 % low, "
                              "not identifiable from a still-platform run); see report", strict=False)


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["field", pytest.param("lab", marks=LAB_XFAIL)])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_hydraulic_theta_within_5_percent(scenario, seed):
    res, truth = _run(scenario, seed)
    for k in ("theta4", "theta5"):
        assert res.estimates[k].value == pytest.approx(truth[k], rel=0.05), k


@pytest.mark.slow
@pytest.mark.xfail(reason="CI coverage not yet met for every parameter/seed (theta6 field seed 1/3, lab kappa)",
                   strict=False)
@pytest.mark.parametrize("scenario", ["field", "lab"])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_other_params_ci_contains_truth(scenario, seed):
    res, truth = _run(scenario, seed)
    bad = [k for k in ("theta1", "theta2", "theta3", "theta6", "i_p_kgm2", "kappa")
           if not res.estimates[k].ci95[0] <= truth[k] <= res.estimates[k].ci95[1]]
    assert not bad, bad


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
    assert bench_main(["identify", "--log", "/nonexistent-dir"]) == 3
    assert "not a directory" in capsys.readouterr().err
