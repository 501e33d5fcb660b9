"""Processor in the loop (issue 14, `make arm`): the C core cross-built for a Cortex-M4F (newlib,
hard float) and run under qemu-system-arm (MPS2 AN386) gives the same bits as the host build, which gives
the same bits as the ctypes binding the SIL uses."""

from __future__ import annotations

import os
import struct

import pytest

from firmware import seamlog
from host_tools.bench.replay import apply_event, make_core
from host_tools.dev import pil
from sim_target import lockstep


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    d = tmp_path_factory.mktemp("pil") / "lab"
    lockstep.run(lockstep.RunConfig("lab", "nrcdc", duration_s=2.0, log_dir=str(d)))
    return str(d / "seam.bin")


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


def test_pil_m4_bit_identical_to_host_and_binding(log, tmp_path):
    miss = pil.missing()
    if miss:
        pytest.skip(f"PIL needs {', '.join(miss)}: {pil.APT}")
    r = pil.run(log, work=str(tmp_path))
    assert r["identical"], r
    assert r["ticks"] == 2000
    assert r["m4_core"]["data"] == 0 and r["m4_core"]["bss"] == 0  # no static data on the target either
    assert 0 < r["m4_core"]["tick_stack_bytes"] < 1024
    host = [t[:4] for t in pil.read_outputs(os.path.join(tmp_path, "host", "pil_out.bin"))]
    assert host == _ccore_outputs(log)
    assert any(t[1] for t in host)  # the run went ACTIVE: commands were really produced


def test_trace_rejects_the_bench_law(tmp_path):
    lg = seamlog.SeamLog({"law": "excite", "params": {}, "reference": {"kind": "hold"}}, [], False, "x")
    with pytest.raises(ValueError, match="excite"):
        pil.write_trace(lg, str(tmp_path / "t.bin"))
