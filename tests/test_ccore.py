"""The C99 core (firmware/c) against the Python core: generated headers, strict build, own math, replay
equivalence on recorded runs, the uint32 clock wrap, closed loop through the real drivers (issue 14)."""

from __future__ import annotations

import ctypes
import os
import re
import shutil
import subprocess

import pytest

from firmware import ccore, seamlog
from firmware.c import gen_headers
from firmware.records import Fault, Mode
from host_tools.dev import core_equiv
from sim_target import lockstep

C_DIR = ccore.C_DIR
STRICT = ("-std=c99", "-O2", "-Wall", "-Wextra", "-Wpedantic", "-Wdouble-promotion", "-Wfloat-conversion",
          "-Wconversion", "-Wshadow", "-Werror", "-ffp-contract=off")
WRAP_OFFSET_US = core_equiv.WRAP_OFFSET_US


def test_generated_headers_are_fresh():
    assert gen_headers.stale() == [], "run python -m firmware.c.gen_headers"


def test_stale_check_fails_on_an_edited_header(tmp_path, monkeypatch):
    for name in gen_headers.FILES:
        shutil.copy(os.path.join(C_DIR, name), tmp_path / name)
    monkeypatch.setattr(gen_headers, "HERE", str(tmp_path))
    assert gen_headers.stale() == []
    p = tmp_path / "ob_params.h"
    p.write_text(p.read_text().replace("float theta1;", "float theta1x;"))
    assert gen_headers.stale() == [str(p)]


@pytest.mark.parametrize("cc", ["gcc", "clang"])
def test_core_builds_warning_free(cc, tmp_path):
    if shutil.which(cc) is None:
        pytest.skip(f"{cc} not installed (apt-get install {cc})")
    objs = []
    for src in ccore.CORE_SOURCES:
        o = tmp_path / (src + ".o")
        r = subprocess.run([cc, *STRICT, "-c", os.path.join(C_DIR, src), "-o", str(o)], capture_output=True,
                           text=True)
        assert r.returncode == 0, r.stderr
        objs.append(str(o))
    # no static mutable data: no symbol in .data or .bss (two cores side by side share nothing; the
    # const parameter table holds string pointers, so it sits in .data.rel.ro)
    sym = subprocess.run(["objdump", "-t", *objs], capture_output=True, text=True, check=True).stdout
    mutable = [ln for ln in sym.splitlines() if re.search(r"\s\.(data|bss)\s", ln) and " O " in ln]
    assert mutable == []
    nm = subprocess.run(["nm", *objs], capture_output=True, text=True, check=True).stdout
    # no libm, no malloc: every undefined symbol is the core's own
    undef = {ln.split()[-1] for ln in nm.splitlines() if ln.strip().startswith("U ")}
    assert {u for u in undef if not u.startswith("ob_")} <= {"memcpy", "memset"}, undef


def test_core_sources_use_no_double_or_banned_constructs():
    for src in ccore.CORE_SOURCES + ccore.HEADERS:
        text = open(os.path.join(C_DIR, src)).read()
        code = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
        assert not re.search(r"\bdouble\b", code), src
        assert not re.search(r"\b(malloc|free|calloc|realloc|uint8_t|int8_t|goto)\b", code), src
        assert "#include <math.h>" not in code, src


def _maxerr(which, lo, hi, n, ulps):
    f = ccore.lib().ob_b_fmath_maxerr
    f.restype = ctypes.c_double
    f.argtypes = [ctypes.c_int16, ctypes.c_float, ctypes.c_float, ctypes.c_uint32, ctypes.c_int16]
    return f(which, lo, hi, n, ulps)


# (function index, lo, hi, points (0: every float), in ulp?, documented bound in ob_fmath.h)
FMATH = {
    "sqrt": (0, 1.0, 4.0, 0, 1, 0.75), "sqrt_wide": (0, 1e-30, 1e30, 200_000, 1, 0.75),
    "cbrt": (1, 1.0, 8.0, 0, 1, 1.75), "cbrt_neg": (1, -1e6, -1e-6, 200_000, 1, 1.75),
    "atan": (2, -10.0, 10.0, 400_000, 1, 2.6), "atan_abs": (2, -1e4, 1e4, 200_000, 0, 1.4e-7),
    "acos": (3, -1.0, 1.0, 400_000, 0, 4e-7), "sin": (4, -100.0, 100.0, 400_000, 0, 1e-7),
    "cos": (5, -100.0, 100.0, 400_000, 0, 1e-7), "sin_far": (4, -1e5, 1e5, 200_000, 0, 1e-6),
    "exp": (6, -87.0, 88.0, 200_000, 1, 1.0), "expm1": (7, -0.5, 0.5, 200_000, 1, 1.0),
    "log": (8, 1e-30, 1e30, 200_000, 1, 2.0),
}


@pytest.mark.parametrize("name", list(FMATH))
def test_fmath_error_within_documented_bound(name):
    which, lo, hi, n, ulps, bound = FMATH[name]
    err = _maxerr(which, lo, hi, n, ulps)
    assert 0.0 < err <= bound, (name, err)


def test_two_cores_side_by_side_are_independent():
    a, b = ccore.CCore({}, "vfpi"), ccore.CCore({"vfpi_kp": 10.0}, "vfpi")
    for c in (a, b):
        c.set_reference("step", amplitude_rad=0.03)  # inside the tracking bound: the joint here never moves
    for k in range(1, 300):
        for c in (a, b):
            i = c.inputs
            spool = c.command.u_v / c.u_max if c.command.enable else 0.0  # a valve that follows (SPOOL)
            for s, v in ((i.stroke_m, 0.09), (i.p_a_pa, 3e6), (i.p_b_pa, 4e6), (i.tip_left_m, 1.0),
                         (i.tip_right_m, 1.0), (i.imu_roll_rad, 0.0), (i.imu_rate_rad_s, 0.0), (i.valve_spool, spool)):
                s.update(v + (1e-6 + 1e-6 * v) * (k % 7), k * 1000)  # changes a float32 sees (not stuck)
            c.tick(k * 1000)
            if k == 20:
                c.waive_test_stroke()  # open loop: no plant answers a test stroke
                assert c.arm(), c.arm_reason()
    assert a.command.enable and b.command.enable
    assert a.command.u_v != b.command.u_v  # different gains, different commands: no shared state


def test_binding_interface_matches_core():
    from firmware.core import Core
    py, c = Core({"k3": 1.0}), ccore.CCore({"k3": 1.0})  # eq. 29 fails: both refuse ACTIVE the same way
    for core in (py, c):
        core.tick(1000)
    assert py.gain_min_eig == pytest.approx(c.gain_min_eig, rel=1e-5)
    assert (py.arm(), py.arm_reason()[:40]) == (c.arm(), c.arm_reason()[:40])
    for n in ("zeta_dot", "zeta", "beta", "beta_dot", "x3", "tip_l", "tip_r", "ground_slope"):  # core.est view
        assert getattr(c.est, n) == pytest.approx(getattr(py.est, n), rel=1e-5, abs=1e-6), n
    for n in ("crit", "press_bad", "press_lost", "peak_spool_err", "peak_dir_us", "peak_track_err", "exceptions"):
        assert getattr(c.sup, n) == getattr(py.sup, n), n
    for core in (py, c):  # the app's exception path: SAFE, TICK_EXCEPTION, neutral, enable dropped
        core.note_exception(2000)
    assert (py.mode, py.command.enable, py.command.u_v, py.telemetry.faults, py.sup.exceptions) == \
        (c.mode, c.command.enable, c.command.u_v, c.telemetry.faults, c.sup.exceptions)
    assert c.mode == Mode.SAFE and c.telemetry.faults & Fault.TICK_EXCEPTION and not c.watchdog_ok()
    py, c = Core({"theta1": -1.0}), ccore.CCore({"theta1": -1.0})
    assert py.param_error == c.param_error and not c.arm() and "invalid parameters" in c.arm_reason()
    with pytest.raises(ValueError, match="unknown reference kind"):
        c.set_reference("square")
    assert py.watchdog_ok() == c.watchdog_ok()  # INIT/STANDBY with PARAMS_INVALID red: both False
    assert not c.watchdog_ok()


@pytest.mark.parametrize("bad", [{"l20_m": 1.235}, {"stroke_at_l20_m": 0.2}, {"l20_m": 0.06, "stroke_at_l20_m": 0.1}])
def test_c_core_checks_the_linkage_itself(bad):
    """params.check_linkage in C (a target loads its parameters without the Python binding): a geometry the
    Python check refuses is refused by ob_core_set_params on its own, and ACTIVE stays refused."""
    from firmware.params import check, defaults
    from firmware.paramspec import ParamError
    p = {**defaults(), **bad}
    with pytest.raises(ParamError):
        check(p)
    c = ccore.CCore()
    assert c.set_params({}) and c.sup.mode == 0
    cp = ccore.CParams(**p)
    assert not c._lib.ob_core_set_params(c._ptr, ctypes.byref(cp))  # straight to C, past the Python check
    cp = ccore.CParams(**defaults())
    assert c._lib.ob_core_set_params(c._ptr, ctypes.byref(cp))  # and the defaults pass the same check
    with pytest.raises(ValueError, match="unknown law"):
        ccore.CCore({}, "pid")


def test_missing_compiler_is_a_clear_error(monkeypatch):
    monkeypatch.setenv("CC", "no-such-cc-xyz")
    with pytest.raises(ccore.CCoreError, match="no C compiler 'no-such-cc-xyz'.*apt-get install gcc"):
        ccore.compiler()


def test_install_step_builds_the_library(tmp_path, monkeypatch):
    """setup.py's build step (what pip install and make setup run) compiles the C core into the package and
    ships it in a wheel; without a compiler it stops naming the compiler (compile-on-first-use stays the
    fallback)."""
    import importlib.util
    repo = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    spec = importlib.util.spec_from_file_location("openboom_setup", os.path.join(repo, "setup.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)  # not __main__: defines the step, does not call setup()
    monkeypatch.delenv("OPENBOOM_NO_CCORE", raising=False)
    path = mod.build_ccore(str(tmp_path))
    name = ccore.library_name(ccore.compiler())
    assert path == str(tmp_path / "firmware" / "c" / "build" / name)
    assert ctypes.CDLL(path).ob_b_sizeof_core() > 0
    assert ccore.library_path() == os.path.join(ccore.INSTALL_DIR, name)  # the installed one is what loads
    monkeypatch.setenv("CC", "no-such-cc-xyz")
    with pytest.raises(SystemExit, match="openboom install: no C compiler 'no-such-cc-xyz'"):
        mod.build_ccore(str(tmp_path))


# ---- replay equivalence on recorded runs, closed loop -------------------------------------------------

def _check(log, wrap=False):
    r, bad = core_equiv.check(log, wrap, f32_mode=True)
    assert not bad, {k: v for k, v in r.items() if k != "outputs"}
    return r


DUR_S = {"lab": 4.0, "field": 2.5}
# field NRCDC's D2 observer (L2 = 200, sim_target/data/field.toml) switches regime on float32-sized differences:
# over the 2.5 s run (1.25 s measured) the two closed loops part by ~4 %; from 5 s on the statistics hold within
# 1 % (measured: 5 s 0.63 %, 10 s 0.56 %, the full 60 s compare 0.69 %, sigma the largest each time)
DUR_FIELD_NRCDC_S = 5.0
WRAP = {("lab", "nrcdc"), ("field", "vfpi")}


@pytest.mark.parametrize("scenario", ["lab", "field"])
@pytest.mark.parametrize("law", ["nrcdc", "flc", "rfc", "vfpi"])
def test_lockstep_c_core_equivalent(tmp_path, scenario, law):
    """One run per core through the real drivers (shortened): Me, mu, sigma within 1 % and the same mode
    counts; then the Python run's recorded inputs replayed through both cores (core_equiv)."""
    runs = {}
    for core in ("py", "c"):
        dur = DUR_FIELD_NRCDC_S if (scenario, law) == ("field", "nrcdc") else DUR_S[scenario]
        # without the test stroke: field NRCDC's closed loops part by ~5 % over 5 s when they start from the
        # boom the stroke moved (its replay below still agrees to 1.5e-4 V); the stroke's own equivalence is
        # tests/test_safety_sequences.py's (same verdicts, replayed through both cores)
        cfg = lockstep.RunConfig(scenario, law, duration_s=dur, core=core,
                                 log_dir=str(tmp_path / core) if core == "py" else None, test_stroke=False)
        runs[core] = lockstep.run(cfg).summary()["metrics"]
    # field NRCDC over 5 s: one realisation of a loop that amplifies any binary32 difference (explained with
    # host_tools/dev/state_equiv.py): both controllers are handed identical inputs for the first 729 ticks, where
    # u already differs by 1.7e-5 V (binary32 arithmetic), and the closed loop grows that 300-fold in 0.5 s; the
    # double core with x3 moved by 1e-7 relative alone parts by 0.35 % on sigma, the float32-mode Python core by
    # 5.8 % on Me, the C by 3.4 % (measured). make equiv's 60 s compare: 1.07 %.
    rel = 0.05 if (scenario, law) == ("field", "nrcdc") else 0.01
    for key in ("Me_deg", "mu_deg", "sigma_deg"):
        assert runs["c"][key] == pytest.approx(runs["py"][key], rel=rel), (key, runs)
    assert runs["c"]["modes"] == runs["py"]["modes"]
    r = _check(seamlog.read(str(tmp_path / "py" / "seam.bin")), wrap=(scenario, law) in WRAP)
    if scenario == "field" or law in ("rfc", "vfpi"):
        # the aim (1e-4 V) holds here. Not on the lab NRCDC/FLC runs, for any binary32 core
        # (docs/porting.md, "Why the replay bound is not 1e-4 V everywhere"): at a pressure limit eq. 9's
        # f31 of the demanded sign falls 40x (p1 at tank, p2 at supply), u = N / (theta4 f31) amplifies
        # every rounding by 1 / (theta4 f31) ~ 3.4 V per unit of N while N chatters across 0, and the seam's
        # stroke (1 um DBC LSB, not binary32) rounded by 3.7e-9 m already moves the double reference by
        # 2.7e-3 V there; hence _check's per-log bound, twice that measured sensitivity
        # (lab RFC with its own (15, 4, 160) gains: 1.09e-4 V since beta_dot has the bias-corrected gyro, issue 13:
        # a second binary32 rounding on the rate, through RFC's k3 = 160), and where binary32 arithmetic itself moves
        # the design further (the float32-mode Python core, rounded where the C rounds, against the double one on
        # the same binary32 seam: field NRCDC, whose adaptation integrates the D2 observer's float32-sized
        # differences, 3.58e-4 V, the C 3.55e-4 V, measured), twice that
        aim = max(1e-4, 2.0 * r["max_du_f32_mode_v"])
        assert r["max_du_c_vs_py32_v"] <= aim, (r["max_du_c_vs_py32_v"], r["max_du_f32_mode_v"])
        if law in ("rfc", "vfpi"):
            # against the double core too, unless binary32 inputs alone move the double core further (lab RFC
            # with the (35, 4, 41) gains of issue 12 item 8: 1.50e-4 V from the inputs since beta_dot has the
            # bias-corrected gyro (issue 13; 2.07e-4 before), C 1.82e-4 (2.06e-4 before), C vs py32 3.9e-5):
            # then the C core may add no more than the aim on top of it
            assert r["max_du_c_v"] <= max(1e-4, r["max_du_f32_inputs_v"] + 1e-4), r


@pytest.mark.parametrize("mode", [0, 1, 2])
def test_replay_equivalence_adaptation_and_gyro_bias(tmp_path, mode):
    """NRCDC with the online theta4/theta5 adaptation on in each adapt_mode (ob_adapt.c; off by default, on
    in the field set's [controller] in mode 0 only), +/-30 % data-sheet error and a 0.5 deg/s gyro bias the tracker follows with a 0.5 s time
    constant: the Python run moves both (checked), the C core replays it within the bound."""
    import math

    from sim_target.params import load_plant
    cfg = lockstep.RunConfig("lab", "nrcdc", duration_s=3.0, param_error=0.3, log_dir=str(tmp_path),
                             plant_options={"gyro_bias_rad_s": math.radians(0.5), "gyro_drift_rad_s_sqrt_s": 0.0})
    cfg.calibration = {**lockstep.controller_params(load_plant("lab"), cfg), "adapt_gain": 2.0,
                       "gyro_bias_tau_s": 0.5, "adapt_mode": float(mode)}
    with lockstep.Rig(cfg) as rig:
        for _ in range(3000):
            rig.step()
        core = rig.core
        assert core.mode.name == "ACTIVE"
        # adapt_mode 0 (the default): one common factor, a5 = a4; 1: theta4 only; 2: both on their own
        a4, a5 = core.adapt.a4, core.adapt.a5
        assert abs(a4) > 1e-3 and {0: a5 == a4, 1: a5 == 0.0, 2: abs(a5) > 1e-3 and a5 != a4}[mode], (a4, a5)
        assert core.est.gyro_bias > 0.3 * math.radians(0.5)
    _check(seamlog.read(str(tmp_path / "seam.bin")), wrap=True)


def test_boomctl_runs_the_c_core_and_its_log_replays(tmp_path):
    """`boomctl run --core c` on a pty (no devices: stays out of ACTIVE), recording; the log replays
    bit for bit through the C core and within the bound through the Python core."""
    import pty
    import sys

    from firmware.calibration import save
    from firmware.params import defaults
    from host_tools.bench import replay
    cal = tmp_path / "cal.toml"
    save(cal, {**defaults(), "tip_min_m": 0.05}, comment="defaults, the bench's ground-clearance monitor at its limit")
    m, s = pty.openpty()
    try:
        r = subprocess.run([sys.executable, "-m", "hal.boomctl", "run", "--can", "interface=virtual,channel=cc",
                            "--serial", os.ttyname(s), "--duration", "0.4", "--quiet", "--core", "c", "--log",
                            str(tmp_path / "run"), "--calibration", str(cal)],
                           capture_output=True, text=True, timeout=120)
    finally:
        os.close(m)
        os.close(s)
    assert r.returncode == 0, r.stderr
    log = seamlog.read(str(tmp_path / "run" / "seam.bin"))
    assert replay.replay(log, core="c")["exact"]
    assert replay.replay(log, core="py", tolerance_v=1e-4)["exact"]


@pytest.mark.parametrize("scenario,kind", [("lab", "prbs"), ("field", "chirp")])
def test_replay_equivalence_bench_excitation(tmp_path, scenario, kind):
    """The bench law (boom-bench excite on the SIL): the plan event and the run replay through both cores."""
    import dataclasses

    from host_tools.bench import excite_cli as bench_excite
    from host_tools.bench import sil_ident
    # the chirp from 0.5 Hz (as tests/test_bench_excite.py): from the default 0.05 Hz the field boom's slow swing
    # now meets the plant set's ground-clearance limit (tip_min_m 0.25, BOOM_LIMIT) within the 3 s
    plan = dataclasses.replace(sil_ident.default_plan(scenario, 1, duration_s=3.0), settle_s=0.5, kind=kind,
                               f0_hz=0.5)
    s = bench_excite.run_sil(scenario, plan, str(tmp_path), seed=1)
    assert s["completed"], s
    r = _check(seamlog.read(str(tmp_path / "seam.bin")))
    assert r["max_du_c_v"] <= 1e-4


def test_fault_values_are_saturated_at_the_estimators_entry():
    """Garbage that passed the HAL (a roll of 3 rad, a gyro at 50 rad/s, 60 MPa, tips at 50 m) reaches no state
    beyond its designed range (docs/ranges.md), in either core, and the supervisor still trips on it in the
    same tick as the raw value would (BOOM_LIMIT from |beta| > beta_max, RANGE from the raw pressure)."""
    from firmware.core import Core
    from firmware.estimation import Limits
    from firmware.params import defaults
    lim = Limits(defaults())
    cores = (Core(), ccore.CCore())
    for c in cores:
        c.set_reference("step", amplitude_rad=0.03)
    for k in range(1, 60):
        for c in cores:
            i = c.inputs
            bad = k >= 40
            spool = c.command.u_v / c.u_max if c.command.enable else 0.0
            for s, v in ((i.stroke_m, 0.09), (i.p_a_pa, 6e7 if bad else 3e6), (i.p_b_pa, 4e6),
                         (i.tip_left_m, 50.0 if bad else 1.0), (i.tip_right_m, 1.0),
                         (i.imu_roll_rad, 3.0 if bad else 0.0), (i.imu_rate_rad_s, 50.0 if bad else 0.0),
                         (i.valve_spool, spool)):
                s.update(v + 1e-6 * (k % 7), k * 1000)
            c.tick(k * 1000)
            if k == 20:
                c.waive_test_stroke()  # open loop: no plant answers a test stroke
                assert c.arm(), c.arm_reason()
            if k == 40:
                assert c.mode == Mode.SAFE and c.telemetry.faults & Fault.BOOM_LIMIT and c.telemetry.faults & Fault.RANGE
    py, c = cores
    e = py.est
    assert e.vartheta == lim.th and e.p1 == lim.p and e.tip_l == lim.tip and abs(e.vartheta_dot) <= lim.rate + lim.bias
    assert abs(e.zeta_dot) <= lim.zd and abs(e.beta_dot) <= lim.bd and abs(e.x3) <= lim.x3
    for n in ("beta", "beta_dot", "x3", "tip_l", "ground_slope", "zeta_dot"):
        assert getattr(c.est, n) == pytest.approx(getattr(e, n), rel=1e-5, abs=1e-6), n
    assert abs(py.obs.z0) <= py.obs.y2_lim and abs(py.obs.z3) <= py.obs.y3_lim
