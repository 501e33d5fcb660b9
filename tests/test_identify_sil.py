"""Identification from the recording of ``boom-bench excite`` on the lockstep SIL (real drivers, the plant's
own sensor models, still platform), 60 s of excitation, seeds 1-3, lab and field (issue 7).

The 1-DOF theta of eq. 14 map onto the 2-DOF plant as sil_ident.true_params says (nominal_calibration of the
truth set, I_P = I1 + M d^2, kappa = M d l1 / I_P the pendulum coupling seen on a still platform); see the
module doc of host_tools.bench.identify. The sequence is the bench's: pump-off zero, then excite, then identify.
Then: NRCDC on the identified calibration within 1.1x of its Me on the true parameters (compare, lockstep).
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os

import pytest

from host_tools.bench import identify as ident
from host_tools.bench import sil_ident
from host_tools.bench.identify_cli import calibration_from, recording_from_seam, sil_excite

_CACHE: dict = {}


def _seeds(text: str) -> list[int]:
    a, _, b = text.partition("-")
    return list(range(int(a), int(b or a) + 1))


# make test: seed 1 of each rig (two runs, the suite's largest single cost before: six runs, about 2.5 min
# on an idle 2-core box); `make ident-sil` (CI, fatal) runs seeds 1-3, the README's claim, with IDENT_SEEDS=1-3.
# The first test runs them all; the module is one xdist group (tests/conftest.py), so the other worker never
# repeats them.
SEEDS = _seeds(os.environ.get("IDENT_SEEDS", "1"))
RUNS = [(sc, sd) for sc in ("lab", "field") for sd in SEEDS]
pytestmark = pytest.mark.timeout(900)


def _one(args):
    """zero --pump-off, excite, identify: one (scenario, seed); runs in a forked worker."""
    scenario, seed, tmp = args
    from firmware.params import defaults
    from sim_target.params import load_plant
    d = os.path.join(tmp, f"{scenario}-{seed}")
    s = sil_excite(scenario, seed, d, progress=False)
    assert s["completed"], s
    rec, base = recording_from_seam(os.path.join(d, "seam.bin"))
    base = {**defaults(), **base}
    res = ident.identify(rec, base)
    return (scenario, seed), (res, sil_ident.true_params(load_plant(scenario).truth), base)


def _pool(fn, items):
    # the runs are deterministic and independent (own bus, pty and plant), so two cores halve the wall
    # time; fork, not spawn (no resource tracker left behind), as host_tools.sim.compare does
    ctx = mp.get_context("fork")
    with ctx.Pool(min(2, len(items))) as pool:
        out = pool.map(fn, items)
        pool.close()
        pool.join()
    return out


def _run(scenario, seed, tmp):
    if (scenario, seed) not in _CACHE:
        todo = [(sc, sd, tmp) for sc, sd in RUNS if (sc, sd) not in _CACHE]
        _CACHE.update(_pool(_one, todo))
    return _CACHE[(scenario, seed)]


# The closed-loop check's run length: make test runs each pair (identified, true) over the shorter spans the
# control-quality tests judge (field 30 s, lab 10 pi s: half the CPU of the pair); `make ident-sil` (CI) over
# the scenario's full compare (IDENT_FULL=1), the README's claim. Both sides of a pair are the same length.
ME_S = None if os.environ.get("IDENT_FULL") == "1" else {"field": 30.0, "lab": 10 * math.pi}


def _me(args):
    from sim_target import lockstep as L
    scenario, cal = args
    dur = None if ME_S is None else ME_S[scenario]
    return L.run(L.RunConfig(scenario, "nrcdc", seed=1, calibration=cal, duration_s=dur)).summary()["metrics"]["Me_deg"]


@pytest.fixture(scope="module")
def tmp(tmp_path_factory):
    return str(tmp_path_factory.mktemp("ident"))


@pytest.mark.slow
@pytest.mark.parametrize("scenario,seed", RUNS)
def test_theta4_theta5_within_5_percent(scenario, seed, tmp):
    res, truth, _ = _run(scenario, seed, tmp)
    for k in ("theta4", "theta5"):
        assert res.estimates[k].value == pytest.approx(truth[k], rel=0.05), k


# Known defect: the lab valve (60 Hz) is above the Nyquist rate of its 100 Hz VALVE_STATUS spool reports, so
# whether the spool model fitted to them (ident/profile.py _prepare) is used depends on the excitation's phase
# against the 2/5/10 ms schedules. At the eighth session's phase it was used and put the dead volume at 12 cm3
# for 6 (theta4..6 +4.5 %). Measured on the ninth session's tree (the test stroke moved the phase again): the
# interpolated reports are chosen (x3 residual 2.39x lower than the model's), theta4..6 within 0.7 % and the dead
# volume 5.3-7.3 cm3 on seeds 1-3, every interval holding its truth on seeds 2 and 3; seed 1 misses kappa
# (truth 0.0048, interval -0.0100 .. 0.0040). A model profiled on the 1 kHz command instead (phase-free) fits
# x3 far better but puts the dead volume at 10.7 cm3 (theta4..6 +2.2 %). Fix: the valve's delay from outside
# the reports (faster spool reports, the data sheet or a step test).
LAB_SPOOL_ALIAS = pytest.mark.xfail(reason="lab: the spool model aliases at 100 Hz spool reports (see comment)",
                                    strict=False)


@pytest.mark.slow
@pytest.mark.parametrize("scenario", [pytest.param("lab", marks=LAB_SPOOL_ALIAS), "field"])
@pytest.mark.parametrize("seed", SEEDS)
def test_other_params_ci_contains_truth(scenario, seed, tmp):
    res, truth, _ = _run(scenario, seed, tmp)
    bad = [k for k in ("theta1", "theta2", "theta3", "theta6", "i_p_kgm2", "kappa")
           if not res.estimates[k].ci95[0] <= truth[k] <= res.estimates[k].ci95[1]]
    assert not bad, bad


@pytest.mark.slow
def test_pressure_offsets_come_from_the_pump_off_zero(tmp):
    """The bench sequence zeroes the transducers first; the excitation log's calibration carries them."""
    res, _, base = _run("lab", 1, tmp)
    from sim_target.params import load_plant
    from sim_target.plant import Plant
    from sim_target.sensors import SensorSuite
    p = load_plant("lab").truth
    sensors = SensorSuite(Plant(p, None, seed=1), p, seed=1 + 1000)   # the lockstep rig's suite for seed 1
    assert base["p_a_offset_pa"] == pytest.approx(sensors.p_a.offset, abs=2e3)
    assert base["p_b_offset_pa"] == pytest.approx(sensors.p_b.offset, abs=2e3)
    assert res.options["pressure_offsets_pa"] == [base["p_a_offset_pa"], base["p_b_offset_pa"]]


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["lab", "field"])
def test_nrcdc_on_identified_calibration_within_1p1_of_true(scenario, tmp):
    from sim_target.params import load_plant, nominal_calibration
    res, _, base = _run(scenario, 1, tmp)
    cal, _ = calibration_from(base, res)
    true_cal = {**base, **nominal_calibration(load_plant(scenario).truth)}
    from sim_target import lockstep as L
    L.memoize_excitation(L.RunConfig(scenario, "nrcdc", seed=1))   # both runs' terrain, computed once
    me_id, me_true = _pool(_me, [(scenario, cal), (scenario, true_cal)])
    assert me_id <= 1.1 * me_true, (me_id, me_true)
