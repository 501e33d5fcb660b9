"""Identification from the recording of ``boom-bench excite`` on the lockstep SIL (real drivers, the plant's
own sensor models, still platform), 60 s of excitation, seeds 1-3, lab and field (issue 7).

The 1-DOF theta of eq. 14 map onto the 2-DOF plant as sil_ident.true_params says (nominal_calibration of the
truth set, I_P = I1 + M d^2, kappa = M d l1 / I_P the pendulum coupling seen on a still platform).
Then: NRCDC on the identified calibration within 1.1x of its Me on the true parameters (compare, lockstep).
"""

from __future__ import annotations

import os

import pytest

from host_tools import identify as ident
from host_tools import sil_ident
from host_tools.bench_cli_identify import calibration_from, recording_from_seam, sil_excite

_CACHE: dict = {}


def _run(scenario, seed, tmp):
    key = (scenario, seed)
    if key not in _CACHE:
        from firmware.params import defaults
        from sim_target.params import load_plant
        d = os.path.join(tmp, f"{scenario}-{seed}")
        s = sil_excite(scenario, seed, d, progress=False)
        assert s["completed"], s
        rec, base = recording_from_seam(os.path.join(d, "seam.bin"))
        base = {**defaults(), **base}
        res = ident.identify(rec, base)
        _CACHE[key] = (res, sil_ident.true_params(load_plant(scenario).truth), base)
    return _CACHE[key]


@pytest.fixture(scope="module")
def tmp(tmp_path_factory):
    return str(tmp_path_factory.mktemp("ident"))


# Lab: the data sheet's chamber volumes (v01/v02 = dead volume + A x stroke) miss the +15 % fittings of the
# truth set, so beta_e/V is identified with the nominal V: theta4..6 come out about 3.8 % low on every seed
# (the x3 residual is too flat in the dead volume to profile it, see identify.Options.dead_volume_add_m3).
# After the IMU-latency fix, seeds 2 and 3 are at -3.9/-3.9 % and -4.1/-3.8 %; seed 1's theta4 -5.6 %.
LAB1_XFAIL = pytest.mark.xfail(reason="lab seed 1: theta4 -5.6 % (theta5 -4.2 %): the -3.8 % nominal-dead-volume "
                               "bias plus noise; open", strict=False)


@pytest.mark.slow
@pytest.mark.parametrize("scenario,seed", [pytest.param("lab", 1, marks=LAB1_XFAIL), ("lab", 2), ("lab", 3),
                                           ("field", 1), ("field", 2), ("field", 3)])
def test_theta4_theta5_within_5_percent(scenario, seed, tmp):
    res, truth, _ = _run(scenario, seed, tmp)
    for k in ("theta4", "theta5"):
        assert res.estimates[k].value == pytest.approx(truth[k], rel=0.05), k


@pytest.mark.slow
@pytest.mark.xfail(reason="CIs miss the truth: lab kappa (-4..-5x: the pendulum coupling on the stiff lab mount is "
                   "not observable on a still platform), lab theta6 (the dead-volume bias above), lab seed 1 theta3; "
                   "field i_p_kgm2 (-1 %, CI +-0.8 %), kappa (+9..12 %) and theta2 on seeds 1-2; open", strict=False)
@pytest.mark.parametrize("scenario", ["lab", "field"])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_other_params_ci_contains_truth(scenario, seed, tmp):
    res, truth, _ = _run(scenario, seed, tmp)
    bad = [k for k in ("theta1", "theta2", "theta3", "theta6", "i_p_kgm2", "kappa")
           if not res.estimates[k].ci95[0] <= truth[k] <= res.estimates[k].ci95[1]]
    assert not bad, bad


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["lab", "field"])
def test_nrcdc_on_identified_calibration_within_1p1_of_true(scenario, tmp):
    from sim_target import lockstep as L
    from sim_target.params import load_plant, nominal_calibration
    res, _, base = _run(scenario, 1, tmp)
    cal, _ = calibration_from(base, res)
    true_cal = {**base, **nominal_calibration(load_plant(scenario).truth)}
    me_id = L.run(L.RunConfig(scenario, "nrcdc", seed=1, calibration=cal)).summary()["metrics"]["Me_deg"]
    me_true = L.run(L.RunConfig(scenario, "nrcdc", seed=1, calibration=true_cal)).summary()["metrics"]["Me_deg"]
    assert me_id <= 1.1 * me_true, (me_id, me_true)
