"""Calibration TOML: round trip, atomic write, clear errors, bad values refuse ACTIVE."""

import os

import pytest

from firmware import calibration
from firmware.calibration import CalibrationError
from firmware.core import Core
from firmware.params import CONTROLLER_PARAMS, PARAM_TABLE, defaults

REQUIRED = "theta1 theta2 theta3 theta4 theta5 theta6 l_pq_m l_pr_m l20_m stroke_at_l20_m a1_m2 a2_m2 v01_m3 " \
           "v02_m3 ps_pa pr_pa u_max_v half_span_m".split()


def test_table_has_the_architecture_names_and_sane_defaults():
    for n in REQUIRED:
        assert n in PARAM_TABLE
    for s in CONTROLLER_PARAMS:
        assert s.lo <= s.default <= s.hi, s.name
        assert s.doc and s.unit


def test_round_trip(tmp_path):
    p = defaults()
    p["k3"] = 33.25
    p["theta5"] = 1.234567890123e4
    f = tmp_path / "cal.toml"
    calibration.save(f, p, comment="bench 2024-05")
    assert calibration.load(f) == p
    assert not [x for x in os.listdir(tmp_path) if x.startswith(".cal-")]  # no temp file left


@pytest.mark.parametrize("text, words", [
    ("schema = 'openboom.calibration'\nschema_version = 1\n[params\n", ["not valid TOML"]),
    ("schema = 'other'\nschema_version = 1\n[params]\n", ["schema", "other"]),
    ("schema = 'openboom.calibration'\nschema_version = 2\n[params]\n", ["schema_version", "2"]),
    ("schema = 'openboom.calibration'\nschema_version = 1\n", ["[params]"]),
    ("schema = 'openboom.calibration'\nschema_version = 1\n[params]\nk1 = 'fast'\n", ["k1", "not a number"]),
    ("schema = 'openboom.calibration'\nschema_version = 1\n[params]\nkk1 = 1.0\n", ["unknown", "kk1"]),
    ("schema = 'openboom.calibration'\nschema_version = 1\n[params]\nk1 = nan\n", ["k1", "not finite"]),
])
def test_corrupt_or_mismatched_file_is_a_clear_error(tmp_path, text, words):
    f = tmp_path / "cal.toml"
    f.write_text(text)
    with pytest.raises(CalibrationError) as e:
        calibration.load(f)
    for w in words:
        assert w in str(e.value)
    assert str(f) in str(e.value)


def test_binary_garbage_and_missing_file(tmp_path):
    f = tmp_path / "cal.toml"
    f.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(CalibrationError, match="UTF-8"):
        calibration.load(f)
    with pytest.raises(CalibrationError, match="cannot read"):
        calibration.load(tmp_path / "missing.toml")


def test_save_refuses_bad_value_and_keeps_old_file(tmp_path):
    f = tmp_path / "cal.toml"
    calibration.save(f, defaults())
    before = f.read_text()
    bad = defaults()
    bad["ps_pa"] = -1.0
    with pytest.raises(Exception, match="ps_pa"):
        calibration.save(f, bad)
    assert f.read_text() == before


def test_bad_value_refuses_active():
    p = defaults()
    p["u_max_v"] = 1e3
    c = Core(p, "nrcdc")
    assert not c.arm()
    assert "u_max_v" in c.arm_reason()


def test_a_calibration_without_tip_min_is_refused_with_a_clear_message():
    """issue 12 item 3: the ground-clearance monitor must not be off by omission."""
    import pytest as _pytest

    from firmware.calibration import CalibrationError, dumps, parse
    from firmware.params import defaults
    text = dumps(defaults())
    parse(text, "cal.toml")
    without = "\n".join(ln for ln in text.splitlines() if not ln.startswith("tip_min_m"))
    with _pytest.raises(CalibrationError, match="cal.toml: tip_min_m is missing"):
        parse(without, "cal.toml")


def test_both_plant_sets_give_an_explicit_tip_min():
    from sim_target.params import load_plant, nominal_calibration
    for name in ("lab", "field"):
        assert nominal_calibration(load_plant(name).nominal)["tip_min_m"] == 0.25
