"""issue 23 item 6: safety parameters carry hard limits no file can cross (a file may only tighten them, no file
switches a monitor off), refused in one line naming key, value, limit and file; calibrations carry their
machine's identity and a checksum."""

import ctypes

import pytest

from firmware import calibration
from firmware.calibration import CalibrationError
from firmware.params import CONTROLLER_PARAMS, SAFETY_LIMITS, SAFETY_PARAMS, TUNABLE_PARAMS, check, defaults
from firmware.paramspec import ParamError


def test_the_split_covers_the_table_and_the_defaults_are_inside_the_limits():
    names = [s.name for s in CONTROLLER_PARAMS]
    assert sorted(s.name for s in SAFETY_PARAMS + TUNABLE_PARAMS) == sorted(names)
    assert set(SAFETY_LIMITS) <= set(names)
    for must in ("tip_min_m", "mon_spool_tol", "mon_dir_settle_us", "plaus_rate_tol_rad_s", "timeout_stroke_us",
                 "ts_zeta_max_rad", "ts_u_v", "heal_us", "reset_max", "track_err_max_rad"):
        assert must in SAFETY_LIMITS
    check(defaults())  # the firmware's own defaults are inside every hard limit


@pytest.mark.parametrize("spec", SAFETY_PARAMS, ids=lambda s: s.name)
def test_a_file_beyond_a_hard_limit_is_refused_in_one_line(spec, tmp_path):
    """The loosest end of the declared range (what used to switch a monitor off) is refused; a value on the
    tight side of the limit is accepted."""
    loosest = spec.hi if spec.tighter < 0 else spec.lo
    if loosest == spec.limit:  # the range already ends at the limit: go beyond it
        loosest = spec.limit * (1.5 if spec.tighter < 0 else 0.5)
    good = calibration.dumps(defaults(), machine="sil-field")
    path = tmp_path / "cal.toml"
    path.write_text(good.replace(f"{spec.name} = {defaults()[spec.name]!r}\n", f"{spec.name} = {float(loosest)!r}\n"))
    with pytest.raises(CalibrationError) as e:
        calibration.load(path)
    msg = str(e.value)
    assert "\n" not in msg and spec.name in msg and str(path) in msg
    if spec.lo <= loosest <= spec.hi:
        assert "hard limit" in msg and repr(spec.limit) in msg and repr(float(loosest)) in msg
    # tightening is allowed (a file may only tighten)
    tight = spec.limit if spec.tighter < 0 else max(spec.limit, defaults()[spec.name])
    p = dict(defaults(), **{spec.name: min(tight, defaults()[spec.name]) if spec.tighter < 0 else tight})
    check(p, source="cal.toml")


def test_no_file_switches_a_monitor_off():
    p = defaults()
    off = {"tip_min_m": 0.0, "mon_spool_tol": 2.0, "mon_dir_settle_us": 1e8, "mon_dir_min": 1.0,
           "mon_stuck_swing": 1.0, "track_err_max_rad": 1.0, "plaus_rate_tol_rad_s": 10.0, "send_fail_max": 1e4,
           "ts_gain_lo": 0.02 * 0.5, "reset_max": 5.0 + 1}
    for k, v in off.items():
        with pytest.raises(ParamError, match=k):
            check(dict(p, **{k: v}), source="cal.toml")


def test_the_c_core_refuses_a_limit_crossing_set_on_its_own():
    from firmware.ccore import CCore, CParams
    c = CCore({})
    cp = CParams()
    for k, v in defaults().items():
        setattr(cp, k, v)
    assert c._lib.ob_core_set_params(c._ptr, ctypes.byref(cp))
    cp.mon_spool_tol = 2.0  # inside its declared range, beyond its hard limit
    assert not c._lib.ob_core_set_params(c._ptr, ctypes.byref(cp))
    assert not c.arm()


def test_identity_and_checksum(tmp_path):
    path = tmp_path / "cal.toml"
    calibration.save(path, defaults(), machine="sil-field24")
    p, machine, mid = calibration.load_identity(path)
    assert machine == "sil-field24" and mid == calibration.machine_id_of("sil-field24") and p == defaults()
    text = path.read_text()
    for mutate, words in ((lambda t: t.replace("k1 = 35.0", "k1 = 36.0"), "checksum"),
                          (lambda t: t.replace('machine = "sil-field24"', 'machine = "sil-field"'), "machine_id"),
                          (lambda t: t.replace(f"machine_id = {mid}\n", ""), "machine_id"),
                          (lambda t: "\n".join(x for x in t.splitlines() if not x.startswith("checksum")), "checksum")):
        path.write_text(mutate(text))
        with pytest.raises(CalibrationError) as e:
            calibration.load(path)
        assert words in str(e.value) and str(path) in str(e.value)


def test_the_shipped_plants_name_their_machine():
    from sim_target.params import load_plant
    ids = set()
    for name in ("lab", "field", "field24", "compact15"):
        ps = load_plant(name)
        assert ps.machine and ps.machine_id == calibration.machine_id_of(ps.machine)
        ids.add(ps.machine_id)
    assert len(ids) == 4
