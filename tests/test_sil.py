"""SIL through the real drivers: determinism, the compare contract, and the paper's Tables 2-4 claims."""

from __future__ import annotations

import json
import os

import pytest

from host_tools.sim import compare as cmp
from host_tools.sim.cli import main as boom_sim
from sim_target import lockstep as L

# The paper's table claims over the full-length compare (4 lab runs of 16 pi s, 4 field runs of 60 s) and the
# +-30 % parameter-error run: about 160 CPU s, a quarter of make test. `make equiv` (CI, fatal) runs them,
# unchanged, with OPENBOOM_EQUIV_PROOFS=1; make test keeps the short-run rankings of test_control_quality.
EQUIV_PROOF = pytest.mark.skipif(os.environ.get("OPENBOOM_EQUIV_PROOFS") != "1",
                                 reason="make equiv runs this (CI, fatal): the full-length compare's claims")

pytestmark = pytest.mark.sil


def test_lockstep_same_seed_same_bytes():
    a = L.run(L.RunConfig("lab", "nrcdc", seed=3, duration_s=2.0)).summary()
    b = L.run(L.RunConfig("lab", "nrcdc", seed=3, duration_s=2.0)).summary()
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)
    c = L.run(L.RunConfig("lab", "nrcdc", seed=4, duration_s=2.0)).summary()
    assert json.dumps(a, sort_keys=True) != json.dumps(c, sort_keys=True)  # the seed does matter


def test_a_run_seen_ended_early_is_the_shorter_run():
    """``run(also_s=(d,))``: the run as if it had ended at d is, bit for bit, a d-second run (compare_runs
    shares runs that way); its window, modes, monitor and spray table are its own, not the longer run's."""
    for sc in ("field", "lab"):
        long = L.run(L.RunConfig(sc, "nrcdc", seed=2, duration_s=2.0), also_s=(1.2,))
        short = L.run(L.RunConfig(sc, "nrcdc", seed=2, duration_s=1.2)).summary()
        assert json.dumps(long.also[1.2].summary(), sort_keys=True) == json.dumps(short, sort_keys=True), sc
        assert json.dumps(long.summary(), sort_keys=True) != json.dumps(short, sort_keys=True), sc
    with pytest.raises(ValueError, match="also_s"):
        L.run(L.RunConfig("lab", "nrcdc", duration_s=1.0), also_s=(2.0,))


def test_lockstep_arms_and_tracks_through_the_drivers():
    res = L.run(L.RunConfig("lab", "nrcdc", duration_s=4.0))
    s = res.summary()
    assert s["metrics"]["modes"].get("ACTIVE", 0) > 3000, s["metrics"]["modes"]
    assert "SAFE" not in s["metrics"]["modes"]
    # the measured error is what the drivers decoded: close to the truth, not identical (sensor noise)
    assert s["metrics"]["measured"]["Me_deg"] != s["metrics"]["Me_deg"]
    assert abs(s["metrics"]["measured"]["mu_deg"] - s["metrics"]["mu_deg"]) < 0.2


def test_compare_cli_writes_the_design_json(tmp_path, capsys):
    path = tmp_path / "lab.json"
    assert boom_sim(["compare", "--scenario", "field", "--controllers", "nrcdc,rigid", "--duration", "12",
                     "--jobs", "1", "--json", str(path), "--report", str(tmp_path / "rep")]) == 0
    doc = json.loads(path.read_text())
    assert set(doc) >= {"scenario", "seed", "duration_s", "param_error", "excitation", "controllers", "spray"}
    assert doc["scenario"] == "field" and doc["duration_s"] == 12.0
    for name in ("nrcdc", "rigid"):
        m = doc["controllers"][name]
        assert set(m) >= {"Me_deg", "mu_deg", "sigma_deg", "rms_deg", "sat_pct", "measured"}
        assert set(m["measured"]) == {"Me_deg", "mu_deg", "sigma_deg"}
        assert set(doc["spray"][name]["cv_pct"]) == {"L2", "L3", "L4", "R2", "R3", "R4"}
    out = capsys.readouterr().out
    assert "nrcdc" in out and "Me/deg" in out
    rep = (tmp_path / "rep" / "report.md").read_text()
    assert "fig8_boom_vs_chassis.png" in rep and (tmp_path / "rep" / "table4_spray_cv.png").stat().st_size > 1000


@pytest.mark.parametrize("argv, words", [
    (["--param-error", "1.5"], ["1.5", "fraction"]),
    (["--controllers", "nrcdc,pid"], ["pid", "nrcdc,flc", "flc-paper"]),
    (["--duration", "-3"], ["-3", "positive"]),
])
def test_compare_cli_rejects_bad_input(argv, words, capsys):
    with pytest.raises(SystemExit) as e:
        boom_sim(["compare", "--scenario", "lab", *argv])
    assert e.value.code == 2
    err = capsys.readouterr().err
    for w in words:
        assert w in err


@pytest.mark.slow
@pytest.mark.xdist_group("compare_shared")  # its lab NRCDC run is test_control_quality's too (compare_runs)
@EQUIV_PROOF
def test_lab_table2_claims(compare_runs):
    # against the fair baselines NRCDC is not first on the lab bench (issue 13 notes; tests/test_control_quality
    # holds the strict xfail); what stands: it beats the loose baselines by 2x and the paper's own figure
    doc = compare_runs("lab", ("nrcdc", "rfc", "vfpi-paper", "flc-paper"), seed=1)
    c = doc["controllers"]
    n = c["nrcdc"]
    assert n["Me_deg"] <= 0.134  # the paper's own lab figure
    # measured (seed 1): 0.068 deg against flc-paper 0.117 (0.58x); the 2x margin holds for rfc and vfpi-paper
    for other, ratio in (("rfc", 0.5), ("vfpi-paper", 0.5), ("flc-paper", 0.65)):
        assert n["Me_deg"] <= ratio * c[other]["Me_deg"], (other, n["Me_deg"], c[other]["Me_deg"])


@pytest.mark.slow
@pytest.mark.xdist_group("compare_shared")  # its runs' first 30 s are test_control_quality's field runs
@EQUIV_PROOF
def test_field_table3_table4_claims(compare_runs):
    doc = compare_runs("field", ("nrcdc", "flc", "vfpi", "rigid"), seed=1)
    c = doc["controllers"]
    assert doc["excitation"]["roll_max_deg"] >= 5.0
    n = c["nrcdc"]["Me_deg"]
    assert n <= 1.246  # the paper's field figure
    # first against the fair baselines (issue 13's 0.7x FLC target is missed: 0.89x in `make sim`)
    assert n <= c["flc"]["Me_deg"] and n <= 0.7 * c["vfpi"]["Me_deg"]
    assert n <= 0.25 * c["rigid"]["Me_deg"]
    for k, v in doc["spray"]["nrcdc"]["cv_pct"].items():
        assert v < doc["spray"]["rigid"]["cv_pct"][k], k


def test_compare_pool_matches_serial_and_leaves_nothing_behind():
    # the leak fixture fails this test if the LocalCluster leaves a process or a thread behind
    a = cmp.compare("lab", ("nrcdc", "passive"), duration_s=1.5, seed=2, jobs=1, progress=False)
    b = cmp.compare("lab", ("nrcdc", "passive"), duration_s=1.5, seed=2, jobs=2, progress=False)
    assert json.dumps(a) == json.dumps(b)
    assert list(b["controllers"]) == ["nrcdc", "passive"]


@pytest.mark.slow
@EQUIV_PROOF
def test_field_with_30_percent_parameter_error_nobody_hammers_the_valve():
    # about the data sheet; one seed here, `make robust` sweeps ten. Before issue 13 NRCDC won such seeds by
    # saturating the valve 37-41 % of the time; now no run saturates and NRCDC is within 10 % of the best
    # (it is not first on every seed: the 0.7x target is missed under parameter error)
    from host_tools.sim.robust import judge
    doc = cmp.compare("field", ("nrcdc", "flc", "rfc", "vfpi"), duration_s=31.4, seed=1, param_error=0.3,
                      progress=False)
    r = judge(doc, "field")
    assert r["first_ok"] and not r["any_limit_cycle"], r
    assert max(r["sat_pct"].values()) <= 5.0, r
    assert r["Me_deg"]["nrcdc"] <= 1.1 * r["best_Me_deg"], r
