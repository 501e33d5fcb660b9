"""Processor in the loop (issue 25, `make arm`): the C core cross-built for a Cortex-M4F (newlib, hard float)
and run under qemu-system-arm (MPS2 AN386) gives the same bits in every output field as the host build,
which gives the same bits as the ctypes binding the SIL uses; a trace that exercised nothing fails; an
M4-only change fails. The full proof (every law's mode tour on lab and field, the bench law, every
fault-matrix case, the mutants) is `make arm`; this is one tour."""

from __future__ import annotations

import os
import struct

import numpy as np
import pytest

from firmware import seamlog
from firmware.records import Fault, Mode
from host_tools.bench.replay import apply_event, make_core
from host_tools.dev import pil


def _need_arm():
    miss = pil.missing()
    if miss:
        pytest.skip(f"PIL needs {', '.join(miss)}: {pil.APT}")


@pytest.fixture(scope="module")
def tour(tmp_path_factory):
    d = tmp_path_factory.mktemp("pil")
    return pil.record_tour(str(d / "vfpi"), "vfpi")


def _ccore_outputs(path):
    lg = seamlog.read(path)
    c = make_core(lg.header, "c")
    out = []
    for kind, v in lg.items:
        if kind == "event":
            r = apply_event(c, v)
            if v["op"] in ("arm", "reset"):
                out.append((0xFFFFFFFF, int(bool(r)), 0, 0))
            continue
        cmd = c.tick(seamlog.load_inputs(c.inputs, v))
        out.append((struct.unpack("<I", struct.pack("<f", cmd.u_v))[0], int(cmd.enable), int(c.telemetry.mode),
                    int(c.telemetry.faults)))
    return out


def test_pil_tour_bit_identical_exercised_and_mutants_caught(tour, tmp_path):
    _need_arm()
    r = pil.run_cases([tour], str(tmp_path / "w"))
    c = r["cases"][0]
    assert r["ok"], pil.summary(r)
    assert set(c["exercised"]["modes"]) == set(pil._TOUR_MODES)
    assert c["exercised"]["active_command_ticks"] >= 1200
    assert r["m4_core"]["data"] == 0 and r["m4_core"]["bss"] == 0  # no static data on the target either
    assert 0 < r["m4_core"]["tick_stack_bytes"] < 1024
    assert r["m4_cost"]["by_law"]["vfpi"]["worst_insn"] > 0
    assert set(r["m4_cost"]["by_mode"]) >= {"STANDBY", "ACTIVE", "DEGRADED", "SAFE"}
    # the host build against the ctypes binding the SIL runs (u_v, enable, mode, faults; events: the result)
    rows = pil.read_rows(os.path.join(tmp_path, "w", "host", tour.name, "pil_out.bin"))
    ix = [pil.field_names().index(f) for f in ("command.u_v", "command.enable", "telemetry.mode", "telemetry.faults")]
    host = [tuple(int(row[i]) for i in ix) for row in rows if row[0] == 1]
    want = _ccore_outputs(os.path.join(tour.log, "seam.bin"))
    assert host == [w for w in want if w[0] != 0xFFFFFFFF] and len(host) == 3500
    # an M4-only change of 1 ulp in VFPI's gain fails, naming the field
    m = pil.run_mutants([tour], str(tmp_path / "m"), ("vfpi_kp_plus_1ulp",), host_exe=r["host_exe"])
    m = m["vfpi_kp_plus_1ulp"]
    assert m["caught"], m
    assert "tour_lab_vfpi: M4 vs host: row" in m["first"][0] and "field command.u_v" in m["first"][0]


def test_claims_fail_on_a_trace_that_exercised_nothing():
    names = pil.field_names()
    rows = np.zeros((50, len(names)), dtype=np.uint32)
    rows[:, 0] = 1
    rows[:, names.index("telemetry.mode")] = Mode.STANDBY
    got, bad = pil.check_claims(rows, pil.Claims(active_ticks=10, modes=("STANDBY", "ACTIVE", "SAFE"),
                                                 faults=int(Fault.STROKE_STALE), latched=int(Fault.STROKE_STALE)))
    assert got["active_command_ticks"] == 0
    assert len(bad) == 5 and "0 ACTIVE ticks" in bad[0]
    # ACTIVE and enabled but a zero (or -0.0) command still counts as nothing
    rows[:, names.index("telemetry.mode")] = Mode.ACTIVE
    rows[:, names.index("command.enable")] = 1
    rows[::2, names.index("command.u_v")] = 0x80000000
    _, bad = pil.check_claims(rows, pil.Claims(active_ticks=1, modes=()))
    assert bad and "0 ACTIVE ticks" in bad[0]


def test_compare_names_case_tick_and_field():
    names = pil.field_names()
    a = np.zeros((4, len(names)), dtype=np.uint32)
    a[:, 0] = [1, 2, 1, 1]
    b = a.copy()
    b[:, 2] = 77  # the cycle count is the target's alone
    assert pil.compare(a, b, "x")["identical"]
    b[3, names.index("telemetry.x1d_rad")] = 1
    r = pil.compare(a, b, "case_q")
    assert not r["identical"] and r["differing_words"] == 1
    assert r["first"] == ["case_q: M4 vs host: row 3 (tick 3, tick), field telemetry.x1d_rad: 0.0 (0x00000000) vs "
                          "1.401298464324817e-45 (0x00000001)"]
    assert not pil.compare(a, b[:3], "c")["identical"]


def test_every_telemetry_field_is_compared():
    from firmware.records import Telemetry, ValveCommand
    names = pil.field_names()
    assert all(f"telemetry.{f}" in names for f in Telemetry.__slots__)
    assert all(f"command.{f}" in names for f in ValveCommand.__slots__)


def test_trace_rejects_an_unknown_law(tmp_path):
    lg = seamlog.SeamLog({"law": "lqr", "params": {}, "reference": {"kind": "hold"}}, [], False, "x")
    with pytest.raises(ValueError, match="lqr"):
        pil.write_trace(lg, str(tmp_path / "t.bin"))


def test_divide_build_routes_every_float_division():
    from host_tools.dev import divide
    ir = ("define float @f(float %0, float %1) {\n  %3 = fdiv float %0, %1\n  %4 = fdiv arcp float 1.000000e+00, %3\n"
          "  ret float %4\n}\ndefine float @ob_div_c28x(float %0, float %1) {\n  %3 = fmul float %0, %1\n"
          "  ret float %3\n}\n")
    out, n = divide.rewrite_ir(ir)
    assert n == 2 and " fdiv " not in out
    assert "%3 = call float @ob_div_c28x(float %0, float %1)" in out
    assert "%4 = call float @ob_div_c28x(float 1.000000e+00, float %3)" in out
    with pytest.raises(RuntimeError, match="cannot route"):
        divide.rewrite_ir("define double @g(double %0) {\n  %2 = fdiv double %0, %0\n}\n")


def test_misra_deviation_table_parses():
    from host_tools.dev import cstatic
    d = cstatic.documented()
    assert {"12.1", "15.7", "10.4", "19.2"} <= set(d) and all(v > 0 for v in d.values())


def test_app_frames_compare_names_case_tick_message_and_signal():
    """The whole application's frame comparison (host_tools.dev.app_pil): one flipped bit of a sent frame
    fails and names the case, the tick, the message and the signal; a missing frame and a kick too."""
    from hal import protocol as P
    from host_tools.dev import app_pil
    n = 3 + len(pil.out_fields())
    st = bytes(P.CTRL_STATUS.encode([0] * len(P.CTRL_STATUS.names)))
    frames = ((), ((P.CTRL_STATUS.frame_id, 8, st),))

    def out(fr, kick=(1, 1)):
        return app_pil.AppOut([1000, 2000], list(fr), np.zeros((2, n), dtype=np.uint32), list(kick))
    a = out(frames)
    assert app_pil.compare_frames(a, out(frames), "c")["identical"]
    flipped = bytearray(st)
    flipped[2] ^= 1 << (P.CTRL_STATUS.signal("Saturated").start - 16)
    r = app_pil.compare_frames(a, out(((), ((P.CTRL_STATUS.frame_id, 8, bytes(flipped)),))), "case_q")
    assert not r["identical"] and r["differing_frames"] == 1
    assert "case_q" in r["first"][0] and "tick 2 (now_us 2000)" in r["first"][0]
    assert "CTRL_STATUS (0x700)" in r["first"][0] and "Saturated: 0 vs 1" in r["first"][0]
    assert not app_pil.compare_frames(a, out(((), ())), "c")["identical"]
    assert not app_pil.compare_frames(a, out(frames, (1, 0)), "c")["identical"]


def test_app_claims_fail_when_nothing_was_commanded():
    """A whole-application trace with no valve command sent in ACTIVE (and no kick) fails its claims."""
    from host_tools.dev import app_pil
    names = pil.field_names()
    rows = np.zeros((50, len(names)), dtype=np.uint32)
    rows[:, 0] = 1
    rows[:, names.index("telemetry.mode")] = int(pil.Mode.ACTIVE)
    o = app_pil.AppOut(list(range(50)), [()] * 50, rows, [0] * 50)
    got, bad = app_pil.frame_claims(o, pil.Claims(active_ticks=10, modes=("ACTIVE",)))
    assert got["active_valve_cmd_frames"] == 0
    assert any("VALVE_CMD" in b for b in bad) and any("watchdog" in b for b in bad)
