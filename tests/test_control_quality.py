"""Issue 13: fair baselines, parameter error about the data sheet, saturation and limit-cycle judgement,
the user's own machine (plant file, excitation), sensor realism. Short runs; the full sweeps are `make robust`."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from firmware.laws import LAW_VARIANTS
from firmware.params import defaults
from host_tools.sim import compare as cmp
from host_tools.sim.cli import main as boom_sim
from host_tools.sim.robust import judge
from sim_target import lockstep as L
from sim_target.excitation import MeasuredRoll, load_roll_record, make_excitation
from sim_target.metrics import saturation_indices
from sim_target.params import load_plant, nominal_calibration

# ---- fair baselines and the paper's variants --------------------------------------------------------------

def test_baselines_are_fair_by_default_and_paper_forms_are_named_variants():
    p = defaults()
    assert p["baseline_f32_mode"] == 1.0 and p["f32_mode"] == 1.0  # FLC/RFC use NRCDC's f32 fix
    assert p["vfpi_pendulum_ff"] == 1.0                             # VFPI has the pendulum feed-forward
    assert LAW_VARIANTS["flc-paper"] == ("flc", {"baseline_f32_mode": 0.0})
    assert LAW_VARIANTS["vfpi-paper"] == ("vfpi", {"vfpi_pendulum_ff": 0.0})
    assert set(cmp.CONTROLLERS) >= {"nrcdc", "flc", "rfc", "vfpi"} and not set(cmp.CONTROLLERS) & set(LAW_VARIANTS)
    ps = load_plant("lab")
    cal = L.controller_params(ps, L.RunConfig("lab", "flc-paper"))
    assert cal["baseline_f32_mode"] == 0.0
    assert "baseline_f32_mode" not in L.controller_params(ps, L.RunConfig("lab", "flc"))


def test_param_error_draws_about_the_data_sheet_truth_error_about_the_truth():
    ps = load_plant("field")
    nom, tru = nominal_calibration(ps.nominal), nominal_calibration(ps.truth)
    a = L.controller_params(ps, L.RunConfig("field", "nrcdc", seed=3, param_error=0.3))
    b = L.controller_params(ps, L.RunConfig("field", "nrcdc", seed=3, truth_error=0.3))
    for k in L.PERTURBED:
        assert abs(a[k] / nom[k] - 1) <= 0.3 + 1e-12 and abs(b[k] / tru[k] - 1) <= 0.3 + 1e-12, k
    assert a["theta5"] / nom["theta5"] == pytest.approx(b["theta5"] / tru["theta5"])  # same seeded draw
    assert a["theta5"] != b["theta5"]                    # ... about different centres (bulk modulus -20 %)
    assert a["k3"] == ps.controller["k3"]                # commissioned gains are not perturbed
    with pytest.raises(ValueError, match="exclude"):
        L.controller_params(ps, L.RunConfig("field", "nrcdc", param_error=0.1, truth_error=0.1))


# ---- saturation and limit cycles ---------------------------------------------------------------------------

def test_saturation_indices_flag_a_fast_bang_bang_not_a_slow_saturated_swing():
    t = np.arange(20000) * 1e-3
    bang = 10.0 * np.sign(np.sin(2 * math.pi * 4.0 * t))          # 4 Hz bang-bang between the rails
    s = saturation_indices(bang, 10.0)
    assert s["limit_cycle"] and s["sat_pct"] > 95 and 3.5 < s["u_dom_hz"] < 4.5
    assert s["sat_episodes"] >= 150                                 # 125 ms half periods, all > 50 ms
    slow = np.clip(12.0 * np.sin(2 * math.pi * 0.2 * t), -10, 10)  # a large, slow disturbance
    s = saturation_indices(slow, 10.0)
    assert s["sat_pct"] > 5 and not s["limit_cycle"] and s["u_dom_hz"] < 0.5
    swing = np.clip(30.0 * np.sin(2 * math.pi * 1.8 * t), -10, 10)  # rail to rail at 1.8 Hz: below 2 Hz,
    s = saturation_indices(swing, 10.0)                             # still a saturated oscillation
    assert s["limit_cycle"] and s["rail_cycle_hz"] == pytest.approx(1.8, abs=0.05)
    quiet = 2.0 * np.sin(2 * math.pi * 6.0 * t)                     # fast but never saturated
    s = saturation_indices(quiet, 10.0)
    assert s["sat_pct"] == 0 and s["sat_episodes"] == 0 and not s["limit_cycle"]
    short = np.zeros(1000)
    short[100:140] = 10.0                                           # 40 ms: not an episode
    short[500:600] = -10.0                                          # 100 ms: one
    assert saturation_indices(short, 10.0)["sat_episodes"] == 1


def test_robust_judge_names_best_ratio_and_first_ranked_saturation():
    doc = {"seed": 4, "controllers": {
        "nrcdc": {"Me_deg": 0.10, "sat_pct": 40.0, "limit_cycle": True},
        "flc": {"Me_deg": 0.20, "sat_pct": 0.0, "limit_cycle": False},
        "rigid": {"Me_deg": 0.01, "sat_pct": 0.0}}}
    r = judge(doc, "field")
    assert r["best"] == "nrcdc" and r["nrcdc_ratio"] == pytest.approx(0.5) and r["ratio_ok"]
    assert not r["first_ok"] and r["any_limit_cycle"]   # first place bought by hammering the valve


# ---- the user's machine and excitation ---------------------------------------------------------------------

def test_terrain_classes_are_seeded_and_shaped():
    a, b = make_excitation("headland", seed=2, half_span_m=12.0), make_excitation("headland", seed=2,
                                                                                half_span_m=12.0)
    assert a.roll_max_rad(40.0) == b.roll_max_rad(40.0)
    assert make_excitation("smooth", seed=2).roll_max_rad(60.0) < make_excitation("rough", seed=2).roll_max_rad(60.0)
    e, base = make_excitation("slope", seed=1, half_span_m=12.0), make_excitation("smooth", seed=1, half_span_m=12.0)
    assert e.roll_rad(15.0) == pytest.approx(base.roll_rad(15.0), abs=1e-12)            # same ruts before ...
    assert math.degrees(e.roll_rad(45.0) - base.roll_rad(45.0)) == pytest.approx(5.0, abs=1e-6)  # ... the step
    d = make_excitation("headland", seed=1, half_span_m=12.0)
    assert min(d.ground_left_m(t * 0.1) for t in range(0, 400)) < -0.1  # the left tip passes the ditch


def test_roll_record_csv_is_resampled_and_bad_files_are_named(tmp_path):
    t = np.arange(0, 5.0, 0.01)
    path = tmp_path / "roll.csv"
    path.write_text("t_s,roll_deg\n" + "\n".join(f"{x:.3f},{2.0 * math.sin(2 * math.pi * 0.5 * x):.5f}"
                                                 for x in t) + "\n")
    ts, r = load_roll_record(str(path))
    exc = MeasuredRoll(ts, r)
    phi, phid, phidd, _ = exc.at_index(1500)                        # t = 1.5 s, 1 ms grid
    w = 2 * math.pi * 0.5
    assert math.degrees(phi) == pytest.approx(2.0 * math.sin(w * 1.5), abs=0.05)
    assert phid == pytest.approx(math.radians(2.0) * w * math.cos(w * 1.5), abs=2e-3)
    bad = tmp_path / "bad.csv"
    bad.write_text("time,roll\n0,1\n1,2\n")
    with pytest.raises(ValueError, match="roll_deg or roll_rad"):
        load_roll_record(str(bad))
    bad.write_text("t_s,roll_deg\n0,1\n1,x\n")
    with pytest.raises(ValueError, match="line 3"):
        load_roll_record(str(bad))


def test_roll_record_from_an_sbg_log(tmp_path):
    from hal import sbg as S
    path = tmp_path / "imu.sbg"
    frames = b"".join(S.build_frame(S.LOG_EKF_EULER, S.CLASS_LOG_ECOM_0,
                                    S.encode_ekf_euler(2**32 - 20_000 + 5000 * k, 0.01 * math.sin(0.05 * k),
                                                       0.0, 0.0, 1e-3, 1e-3, 1e-3, 0))
                      for k in range(400))                          # 200 Hz, time stamp wraps at 2^32
    path.write_bytes(frames)
    ts, r = load_roll_record(str(tmp_path))                         # the --log directory form
    assert ts[-1] == pytest.approx(399 * 0.005) and np.all(np.diff(ts) > 0)
    assert r[100] == pytest.approx(0.01 * math.sin(5.0), abs=1e-6)


def test_compare_on_a_user_plant_and_a_custom_excitation_end_to_end(tmp_path, capsys):
    rec = tmp_path / "roll.csv"
    t = np.arange(0, 6.0, 0.005)
    # still for the first second: ARM (0.3 s) and its test stroke (to 0.81 s on field24) on a standing machine, as
    # an operator arms before driving off (on a rolling chassis the 24 m boom's locked joint takes a tip below
    # tip_min_m during the stroke: SAFE, the open defect P_TSDIP in host_tools/sim/fault_cases.py)
    roll = 0.03 * np.sin(2.0 * np.clip(t - 1.0, 0.0, None))
    rec.write_text("t_s,roll_rad\n" + "\n".join(f"{x:.3f},{r:.6f}" for x, r in zip(t, roll)) + "\n")
    plant = tmp_path / "mine.toml"
    plant.write_text((L.load_plant.__globals__["DATA_DIR"] / "field24.toml").read_text())
    out = tmp_path / "mine.json"
    assert boom_sim(["compare", "--scenario", "field", "--plant", str(plant), "--excitation", str(rec),
                     "--controllers", "nrcdc,vfpi-paper", "--duration", "6", "--jobs", "1", "--json", str(out),
                     "--report", str(tmp_path / "rep")]) == 0
    doc = json.loads(out.read_text())
    assert doc["plant"] == str(plant) and doc["excitation"]["name"] == "roll.csv"
    assert doc["excitation"]["roll_max_deg"] == pytest.approx(math.degrees(0.03), rel=0.05)
    for name in ("nrcdc", "vfpi-paper"):
        m = doc["controllers"][name]
        assert {"sat_pct", "sat_episodes", "limit_cycle", "u_dom_hz", "kind"} <= set(m)
    n = doc["controllers"]["nrcdc"]
    assert n["modes"].get("ACTIVE", 0) > 4000 and "SAFE" not in n["modes"]
    # the paper's VFPI (no pendulum feed-forward) lets the 24 m boom reach its angle limit: the supervisor's
    # BOOM_LIMIT takes it SAFE, so it is not ranked on this machine
    assert doc["controllers"]["vfpi-paper"]["Me_deg"] > n["Me_deg"]
    assert doc["controllers"]["vfpi-paper"]["kind"].startswith("paper")
    rep = (tmp_path / "rep" / "report.md").read_text()
    assert "command_spectrum.png" in rep and "limit cycle" in rep and "fair baselines" in rep
    assert "LC" in capsys.readouterr().out


@pytest.mark.parametrize("argv, words", [
    (["--plant", "nosuch.toml"], ["nosuch.toml", "not found"]),
    (["--excitation", "gravel"], ["gravel", "headland"]),
    (["--controllers", "flc-papr"], ["flc-papr", "flc-paper"]),
    (["--param-error", "0.1", "--truth-error", "0.1"], ["exclude"]),
])
def test_compare_rejects_a_bad_machine_or_excitation(argv, words, capsys):
    try:
        code = boom_sim(["compare", "--scenario", "field", "--duration", "1", *argv])
    except SystemExit as e:
        code = e.code
    assert code == 2
    err = capsys.readouterr().err
    for w in words:
        assert w in err


def test_plant_file_errors_name_the_section_key_and_value(tmp_path):
    from firmware.paramspec import ParamError
    text = (L.load_plant.__globals__["DATA_DIR"] / "field24.toml").read_text()
    p = tmp_path / "x.toml"
    p.write_text(text.replace("k3 = 36.0", "k3 = -1.0"))
    with pytest.raises(ParamError, match=r"\[controller\].*k3"):
        load_plant(p)
    p.write_text(text + "\n[valve]\nx = 1\n")
    with pytest.raises(ParamError, match="valve"):
        load_plant(p)


# ---- sensor realism ----------------------------------------------------------------------------------------

def test_gyro_bias_is_tracked_online_in_closed_loop():
    b = math.radians(0.5)
    cfg = L.RunConfig("lab", "nrcdc", duration_s=4.0, plant_options={"gyro_bias_rad_s": b,
                                                                     "gyro_drift_rad_s_sqrt_s": 0.0})
    cfg.calibration = {**L.controller_params(load_plant("lab"), cfg), "gyro_bias_tau_s": 0.5}
    with L.Rig(cfg) as rig:
        d = []
        for k in range(4000):
            rig.step()
            if k >= 3000:  # the law's beta_dot has the tracked bias removed, not only vartheta_dot
                d.append(rig.core.est.beta_dot - rig.side.plant.beta_dot_rad_s)
        assert rig.core.est.gyro_bias == pytest.approx(b, rel=0.15)
        assert abs(sum(d) / len(d)) < 0.15 * b, sum(d) / len(d)
        assert rig.core.mode.name == "ACTIVE"


def test_imu_mounting_offset_hurts_until_calibrated():
    off = math.radians(0.5)
    bias = {}
    for known in (False, True):
        cfg = L.RunConfig("lab", "nrcdc", duration_s=4.0, plant_options={"imu_mount_offset_rad": off})
        cal = L.controller_params(load_plant("lab"), cfg)
        if known:
            cal["imu_offset_rad"] = off                              # what `boom-bench zero` measures
        cfg.calibration = cal
        with L.Rig(cfg) as rig:
            e = []
            for k in range(4000):
                rig.step()
                if k >= 2000:
                    e.append(rig.side.plant.beta_rad - rig.target_rad())
        bias[known] = math.degrees(sum(e) / len(e))
    assert bias[False] == pytest.approx(-0.5, abs=0.1) and abs(bias[True]) < 0.05, bias


def test_canopy_echoes_shorten_a_share_of_the_tip_readings():
    from sim_target.sensors import SensorSuite
    plant = L.Plant(load_plant("field").truth, make_excitation("none"))
    s = SensorSuite(plant, seed=1, canopy_m=0.3, canopy_share=0.5)
    clean = SensorSuite(plant, seed=1)
    d = [clean.tip_left.read() - s.tip_left.read() for _ in range(2000)]
    share = sum(1 for x in d if x > 0.1) / len(d)
    assert 0.4 < share < 0.6 and max(d) < 0.5


# ---- ranking and saturation targets on the shipped sets (short runs; rankings and ratios) -----------------

@pytest.mark.slow
@pytest.mark.xdist_group("compare_shared")  # the field NRCDC and FLC runs serve the 0.7x test below too
def test_field_nrcdc_earns_first_place_without_hammering_the_valve(compare_runs):
    doc = compare_runs("field", ("nrcdc", "flc", "rfc", "vfpi"), duration_s=30.0, seed=1)
    r = judge(doc, "field")
    assert r["best"] == "nrcdc", r["Me_deg"]
    assert r["nrcdc_ratio"] <= 0.7, r                      # issue 13's target (0.37 measured)
    assert r["first_ok"] and not r["any_limit_cycle"], r
    assert doc["excitation"]["roll_max_deg"] >= 4.0


@pytest.mark.slow
@pytest.mark.xdist_group("compare_shared")
def test_field_nrcdc_within_0_7_of_the_best_fair_baseline(compare_runs):
    """Issue 13's field target on the data sheet (the D2 observer sized for the field, L2 = 200, and the
    theta4 adaptation: sim_target/data/field.toml): 0.37x FLC measured on this 30 s run."""
    doc = compare_runs("field", ("nrcdc", "flc"), duration_s=30.0, seed=1)
    assert judge(doc, "field")["nrcdc_ratio"] <= 0.7


@pytest.mark.slow
@pytest.mark.xdist_group("compare_shared")  # its NRCDC and RFC runs are test_sil's lab runs' first 10 pi s
def test_lab_first_ranked_run_is_clean_and_nrcdc_beats_the_loose_baselines(compare_runs):
    doc = compare_runs("lab", ("nrcdc", "rfc", "vfpi"), duration_s=10 * math.pi, seed=1)
    r = judge(doc, "lab")
    c = doc["controllers"]
    assert r["first_ok"], r
    assert c["nrcdc"]["Me_deg"] <= 0.5 * c["vfpi"]["Me_deg"] and c["nrcdc"]["Me_deg"] <= 0.5 * c["rfc"]["Me_deg"]


@pytest.mark.slow
@pytest.mark.xdist_group("compare_shared")  # its NRCDC run is test_sil's lab table 2 run (compare_runs)
def test_lab_nrcdc_no_worse_than_the_best_fair_baseline(compare_runs):
    doc = compare_runs("lab", ("nrcdc", "flc"), duration_s=16 * math.pi, seed=1)
    assert judge(doc, "lab")["nrcdc_ratio"] <= 1.0


# ---- NRCDC's online theta4/theta5 adaptation ---------------------------------------------------------------

def test_valve_adaptation_converges_to_the_true_gains_and_stays_bounded():
    from firmware.adapt import ValveAdapt
    p = {**defaults(), "adapt_gain": 2.0, "adapt_nu": 5.0, "adapt_max": 0.5, "f32_comp": 1.0, "adapt_mode": 2.0}
    ad = ValveAdapt(p)
    th4t, th5t = 1.3 * p["theta4"], 0.8 * p["theta5"]
    for k in range(60000):                        # 60 s of a persistently exciting u and joint rate
        u = 3.0 * math.sin(2.1 * k * 1e-3)
        phi1, phi2 = 3.0e4 * u, 2.0e-3 * math.sin(1.3 * k * 1e-3 + 0.5)
        d2 = (th4t - ad.th4) * phi1 - (th5t - ad.th5) * phi2   # what the D2 observer sees
        ad.step(d2, ad.th4n * phi1, -ad.th5n * phi2)
    assert ad.a4 == pytest.approx(0.3, abs=0.02) and ad.a5 == pytest.approx(-0.2, abs=0.02)
    ad.reset()
    for _ in range(20000):                        # a constant bias D2 cannot push it past the bound
        ad.step(50.0, ad.th4n * 3.0e4, 0.0)
    assert ad.a4 == 0.5 and ad.th4 == pytest.approx(1.5 * ad.th4n)
    off = ValveAdapt({**p, "adapt_gain": 0.0})
    off.step(50.0, 1.0, 1.0)
    assert off.a4 == 0.0 and off.th4 == off.th4n
