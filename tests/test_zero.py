"""``boom-bench zero``: on lockstep logs of the boom pinned level (still platform, every sensor model with its
noise), injected sensor offsets (FaultKnob ``wrong``) are recovered within stated tolerances and written to
the calibration file atomically; a log of a moving boom is refused.

Tolerances: stroke zero 5 um (sensor +-2.5 um uniform noise, 1 um steps, ~1250 samples), IMU roll offset
0.005 deg (0.025 deg noise, 500 samples), gyro bias 0.01 deg/s, tip offsets 2 mm (1 mm noise and steps, 125
samples per side at 50 Hz). The tip offset the tool reports is reading minus known height at the zeroing
height, so it also holds the speed-of-sound scale error (scale - 1) * height: the test expects exactly that.
"""

from __future__ import annotations

import math
import os

import pytest

from firmware import calibration
from host_tools import bench_zero as Z
from host_tools.cli import main

INJECT = {"stroke": 0.0005, "imu_roll": 0.01, "imu_rate": 0.002, "tip_left": 0.05, "tip_right": -0.03}


@pytest.fixture(scope="module")
def pinned(tmp_path_factory):
    d = str(tmp_path_factory.mktemp("zero") / "hold")
    truth = Z.record_hold_sil(d, "lab", seed=2, duration_s=3.0, inject=INJECT)
    return d, truth


def test_zero_recovers_injected_offsets_and_writes_calibration(pinned, tmp_path):
    d, truth = pinned
    assert abs(truth["beta_rad"]) < 1e-12 and abs(truth["vartheta_rad"]) < 1e-12  # pinned level
    start = tmp_path / "start.toml"
    from firmware.params import defaults
    base = {**defaults(), "k1": 42.0, "tip_left_offset_m": 0.3}
    calibration.save(start, base)
    out = tmp_path / "zeroed.toml"
    hl, hr = truth["tip_left_height_m"], truth["tip_right_height_m"]
    rc = main(["zero", d, "--known-height", f"{hl},{hr}", "--calibration", str(start), "--out", str(out),
               "--json", str(tmp_path / "z.json")])
    assert rc == 0
    cal = calibration.load(out)
    assert cal["stroke_at_l20_m"] == pytest.approx(truth["stroke_at_l20_m"] + INJECT["stroke"], abs=5e-6)
    assert cal["imu_offset_rad"] == pytest.approx(INJECT["imu_roll"], abs=math.radians(0.005))
    assert cal["imu_rate_offset_rad_s"] == pytest.approx(INJECT["imu_rate"], abs=math.radians(0.01))
    sc = truth["tip_scale"]
    assert cal["tip_left_offset_m"] == pytest.approx(INJECT["tip_left"] + (sc - 1.0) * hl, abs=2e-3)
    assert cal["tip_right_offset_m"] == pytest.approx(INJECT["tip_right"] + (sc - 1.0) * hr, abs=2e-3)
    assert cal["k1"] == 42.0  # everything else kept from the starting file
    assert not [f for f in os.listdir(tmp_path) if f.startswith(".cal-")]  # atomic: no temp file left
    import json
    doc = json.loads((tmp_path / "z.json").read_text())
    assert doc["items"]["valve_null"]["status"] == "not measured"
    assert "ramp" in doc["items"]["valve_null"]["reason"]


def test_zero_without_known_height_leaves_tip_offsets(pinned, tmp_path, capsys):
    d, truth = pinned
    start = tmp_path / "c.toml"
    from firmware.params import defaults
    calibration.save(start, {**defaults(), "tip_left_offset_m": 0.3})
    assert main(["zero", d, "--calibration", str(start)]) == 0
    text = capsys.readouterr().out
    assert "not measured" in text and "known-height" in text
    cal = calibration.load(start)  # written back into --calibration
    assert cal["tip_left_offset_m"] == 0.3
    assert cal["stroke_at_l20_m"] == pytest.approx(truth["stroke_at_l20_m"] + INJECT["stroke"], abs=5e-6)


def test_zero_refuses_a_moving_boom(tmp_path, capsys):
    from sim_target import lockstep as L
    from sim_target.faults import FaultKnob
    d = str(tmp_path / "moving")
    # the stroke reading jumps by 1 mm half way: the boom was not at rest
    cfg = L.RunConfig("lab", "rigid", seed=1, still=True, log_dir=d,
                      faults={"stroke": FaultKnob("wrong", 1.5, math.inf, 1e-3)})
    with L.Rig(cfg) as rig:
        for _ in range(2600):
            rig.step()
    assert main(["zero", d, "--out", str(tmp_path / "x.toml")]) == 2
    assert "not at rest" in capsys.readouterr().err
    assert not (tmp_path / "x.toml").exists()


def test_zero_bad_inputs(tmp_path, capsys):
    assert main(["zero", str(tmp_path)]) == 2
    assert "no seam.bin" in capsys.readouterr().err
    (tmp_path / "seam.bin").write_bytes(b"junk")
    assert main(["zero", str(tmp_path), "--known-height", "x"]) == 2
    assert "--known-height" in capsys.readouterr().err
