"""Every tool, every subcommand: one option name per concept, --version, -v/-q, ``--json -`` and the exit codes.

The parsers are walked as built (``build_parser`` of each console script, every plugin and nested
subcommand), so an option another module adds later is judged too: a second name for a concept fails here.
Exit codes (README "Exit codes"): 0 success, 1 a verdict failed, 2 usage or bad input, 3 a device or bus
fault at run time, 130 interrupted.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

from hal.cliutil import subparsers_of

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable

# concept -> its one name (and the stem that marks an option as being about it)
CANONICAL = {"plant": {"--plant"}, "calib": {"--calibration"}, "json": {"--json"}, "report": {"--report"},
             "seed": {"--seed", "--seeds"}, "duration": {"--duration"}, "core": {"--core"},
             "serial": {"--serial"}, "can": {"--can"}}
# options that contain a stem but name another concept (each with why)
OTHER_CONCEPT = {
    "--max-duration": "a cap on how far identify may extend the run, not the run's length",
    "--can-format": "the CAN log's file format",
}
# spellings seen in the project's history or common elsewhere: never a second name
SYNONYMS = {"--params", "--plant-file", "--plant-toml", "--machine-file", "--stats-json", "--json-out",
            "--output-json", "--seconds", "--minutes", "--hold-s", "--run-s", "--length", "--bus", "--can-config",
            "--channel", "--port", "--tty", "--imu-port", "--cal", "--calibration-file", "--impl", "--rng-seed",
            "--report-dir", "--out-dir", "--quiet-mode"}


def _tools() -> dict[str, argparse.ArgumentParser]:
    from hal import boomctl
    from host_tools.bench import cli as bench
    from host_tools.sim import cli as sim
    return {"boom-sim": sim.build_parser(), "boom-bench": bench.build_parser(), "boomctl": boomctl.build_parser()}


def _retired(a: argparse.Action) -> bool:
    return type(a).__name__ == "_Retired"


def _walk():
    for tool, parser in _tools().items():
        yield tool, parser
        for name, sp in subparsers_of(parser):
            yield f"{tool} {name}", sp


def test_one_name_per_concept_in_every_subcommand():
    bad = []
    seen = 0
    for where, p in _walk():
        for a in p._actions:
            if _retired(a):
                continue
            for opt in a.option_strings:
                if not opt.startswith("--"):
                    continue
                seen += 1
                if opt in SYNONYMS:
                    bad.append(f"{where}: {opt} is a second name for a concept")
                    continue
                words = opt[2:].split("-")
                for stem, names in CANONICAL.items():
                    about = any(w.startswith(stem) for w in words) if stem != "can" else "can" in words
                    if about and opt not in names and opt not in OTHER_CONCEPT:
                        bad.append(f"{where}: {opt} is about {stem!r}: its one name is {' / '.join(sorted(names))}")
    assert seen > 150, f"walked only {seen} options: the parser walk is broken"
    assert not bad, "\n".join(bad)


def test_old_spellings_fail_with_the_new_one(capsys):
    from hal import boomctl
    from host_tools.bench import cli as bench
    from host_tools.sim import cli as sim
    mains = {"boom-sim": sim.main, "boom-bench": bench.main, "boomctl": boomctl.main}
    tried = 0
    for where, p in _walk():
        tool, *sub = where.split()
        for a in p._actions:
            if not _retired(a):
                continue
            old = a.option_strings[0]
            argv = [*sub, old, "x"]
            with pytest.raises(SystemExit) as exc:
                mains[tool](argv)
            err = capsys.readouterr().err
            assert exc.value.code == 2, (where, old)
            assert f"{old} is now --" in err, (where, old, err)
            tried += 1
    assert tried >= 6  # --params (excite, identify), --plant-file, --hold-s, --stats-json, --minutes, ...


def test_version_on_every_tool_from_the_package_metadata():
    want = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    for _tool, p in _tools().items():
        with pytest.raises(SystemExit) as exc:
            p.parse_args(["--version"])
        assert exc.value.code == 0
    from hal.cliutil import version
    assert version() == want  # one place: pyproject.toml -> the installed metadata -> every tool


def test_verbosity_options_on_every_subcommand():
    for where, p in _walk():
        opts = {o for a in p._actions for o in a.option_strings}
        assert {"-v", "-q", "--log-level"} <= opts, where
    ns = _tools()["boomctl"].parse_args(["-q", "run", "--can", "x", "--serial", "y"])
    assert ns.quiet == 1  # a subcommand does not reset the top level's -q
    ns = _tools()["boomctl"].parse_args(["run", "--can", "x", "--serial", "y", "-qq"])
    assert ns.quiet == 2


def test_every_json_writer_takes_dash():
    # every --json goes through hal.cliutil.emit_json (``-``: stdout, alone), directly or via bench's write_json
    src = [ROOT / f for f in ("host_tools/bench/cli.py", "host_tools/sim/cli.py", "hal/boomctl.py",
                              "host_tools/sim/faults.py", "host_tools/sim/robust.py", "host_tools/sim/soak.py")]
    assert all("emit_json" in f.read_text() for f in src)
    for f in ROOT.glob("host_tools/bench/*.py"):
        text = f.read_text()
        if "args.json" in text:
            assert "write_json(" in text and "write_json_atomic(args.json" not in text, f


def _cli(argv, capsys):
    from hal import boomctl
    from host_tools.bench import cli as bench
    from host_tools.sim import cli as sim
    main = {"boom-sim": sim.main, "boom-bench": bench.main, "boomctl": boomctl.main}[argv[0]]
    try:
        rc = main([str(a) for a in argv[1:]])
    except SystemExit as exc:
        rc = exc.code
    out, err = capsys.readouterr()
    return rc, out, err


@pytest.fixture(scope="module")
def sil_log(tmp_path_factory):
    """A short lockstep run recorded as a log directory (CAN log, IMU bytes, seam log, meta.json): the first
    ARM's test stroke (to 0.77 s), the arming transient (the valve saturated to 1.95 s), then tracking."""
    from sim_target import lockstep as L
    d = tmp_path_factory.mktemp("log") / "run"
    with L.Rig(L.RunConfig("lab", "nrcdc", duration_s=2.4, log_dir=str(d))) as rig:
        while rig.k < 2400:
            rig.step()
    return d


def test_json_dash_is_the_json_and_nothing_else(sil_log, tmp_path, capsys):
    cal = tmp_path / "cal.toml"
    assert _cli(["boom-bench", "calibration", "from-plant", "lab", "--out", cal], capsys)[0] == 0
    for argv in (["boom-bench", "busload", "--json", "-"],
                 ["boom-bench", "decode", sil_log, "--json", "-"],
                 ["boom-bench", "replay", sil_log, "--json", "-"],
                 ["boom-bench", "calibration", "check", cal, "--json", "-"],
                 ["boom-sim", "compare", "--scenario", "lab", "--controllers", "nrcdc", "--duration", "0.5",
                  "--calibration", cal, "--jobs", "1", "--json", "-"]):
        rc, out, err = _cli(argv, capsys)
        doc = json.loads(out)  # all of stdout is one JSON document
        assert isinstance(doc, dict) and doc, argv
        # 0, or for the 0.5 s compare (the arming transient is all it has) the verdict's 1
        assert rc == (0 if "verdict" not in doc else (0 if doc["verdict"]["passed"] else 1)), (argv, err)
    assert doc["calibration"] == str(cal)  # compare ran on the user's file, and says so
    assert doc["window"]["standard"] is False


def test_decode_takes_a_log_directory(sil_log, capsys):
    rc, out, err = _cli(["boom-bench", "decode", sil_log, "--json", "-"], capsys)
    assert rc == 0, err
    doc = json.loads(out)
    sources = {f["source"] for f in doc["frames"]}
    assert sources == {"can", "sbg"}, sources  # both recordings of the directory
    assert doc["stats"]["by_name"].get("VALVE_CMD", 0) > 100 and len(doc["stats"]["files"]) == 2
    rc, out, err = _cli(["boom-bench", "decode", sil_log.parent], capsys)  # a directory with no log in it
    assert rc == 2 and "no CAN log" in err


def test_exit_codes_0_1_2(sil_log, tmp_path, capsys):
    assert _cli(["boom-bench", "busload"], capsys)[0] == 0
    cal = tmp_path / "cal.toml"
    _cli(["boom-bench", "calibration", "from-plant", "lab", "--out", cal], capsys)
    bad = tmp_path / "bad.toml"
    bad.write_text(re.sub(r"^k1 = [^\n]*$", "k1 = 1e9", cal.read_text(), flags=re.M))
    assert _cli(["boom-bench", "calibration", "check", bad], capsys)[0] == 1  # the verdict: refused
    assert _cli(["boom-bench", "calibration", "check", tmp_path / "nope.toml"], capsys)[0] == 2
    assert _cli(["boom-sim", "compare", "--scenario", "moon"], capsys)[0] == 2
    assert _cli(["boomctl", "run", "--can", "interface=virtual", "--serial", "x", "--calibration", bad],
                capsys)[0] == 2  # bad input before anything runs


def test_exit_code_3_when_the_run_ends_on_a_fault(tmp_path, capsys):
    # the excitation's angle guard trips at once: the run stops on the machine (valve neutral): exit 3
    rc, out, err = _cli(["boom-bench", "excite", "--sil", "lab", "--arm", "--duration", "2", "--hold-deg", "0", "--steps-deg", "0", "--limit-deg", "0.02",
                         "--log-dir", tmp_path / "x", "--json", tmp_path / "x.json"], capsys)
    assert rc == 3, (out, err)
    assert json.loads((tmp_path / "x.json").read_text())["completed"] is False


def test_exit_code_130_on_ctrl_c(tmp_path):
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    p = subprocess.Popen([PY, "-m", "host_tools.bench.cli", "excite", "--sil", "lab", "--arm", "--duration", "60",
                          "--log-dir", str(tmp_path / "x")], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, env=env, cwd=ROOT)
    try:
        line = p.stdout.readline()  # the plan line: the run is under way
        assert "excite on SIL lab" in line, line + p.stderr.read()
        time.sleep(0.5)
        p.send_signal(signal.SIGINT)
        out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 130, (out, err)
    assert "interrupted" in out + err  # the run's own stop, or Ctrl-C before its handler was in place


def test_every_command_that_runs_the_controller_takes_a_calibration():
    want = {"boom-sim compare", "boom-sim faults", "boom-sim robust", "boom-sim soak", "boom-bench excite",
            "boom-bench replay", "boomctl run"}
    have = {where for where, p in _walk() if any("--calibration" in a.option_strings for a in p._actions)}
    assert want <= have, want - have


def test_replay_with_another_calibration_is_a_what_if(sil_log, tmp_path, capsys):
    cal = tmp_path / "cal.toml"
    _cli(["boom-bench", "calibration", "from-plant", "lab", "--out", cal], capsys)
    from host_tools.bench import calibration_cli as cc
    c = cc.read(str(cal))
    from firmware.calibration import load
    cal.write_text(cc.dumps(load(cal) | {"k3": 60.0}, c["origins"], c["header"]))  # stiffer pressure loop
    rc, out, err = _cli(["boom-bench", "replay", sil_log, "--calibration", cal, "--json", "-"], capsys)
    doc = json.loads(out)
    assert rc == 0 and doc["what_if"] and doc["calibration"] == str(cal), err
    # it ran, and it differs (where the valve is not saturated: the log's last 0.45 s)
    assert doc["ticks"] > 2300 and doc["mismatches"] > 0 and doc["max_du_v"] > 0


def test_boomctl_json_dash_is_the_summary_alone(tmp_path, capsys):
    import pty
    cal = tmp_path / "cal.toml"
    _cli(["boom-bench", "calibration", "from-plant", "lab", "--out", cal], capsys)
    m, s = pty.openpty()
    try:
        r = subprocess.run([PY, "-m", "hal.boomctl", "run", "--can", "interface=virtual,channel=conv-json",
                            "--serial", os.ttyname(s), "--duration", "0.3", "--calibration", str(cal),
                            "--json", "-"], capture_output=True, text=True, timeout=120, cwd=ROOT)
    finally:
        os.close(m)
        os.close(s)
    doc = json.loads(r.stdout)  # one JSON document, the start-up line went to stderr
    assert doc["loop"]["ticks"] > 0 and "controller: law" in r.stderr  # (how many: the box's load)
    assert r.returncode == (3 if doc["mode_at_end"] == "SAFE" else 0), r.stderr
