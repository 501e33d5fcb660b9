"""Processor in the loop: the C core cross-built for a Cortex-M4F, run under QEMU, against the host build.

``python -m host_tools.dev.pil --record DIR --json PATH`` (``make arm``) records the PIL cases (``cases``)
as seam logs through the lockstep SIL, converts each into a PIL trace (firmware/c/pil/pil_main.c documents
the format), builds ``pil_main.c`` + the core for the host (``cc``) and for the MPS2 AN386 board
(``arm-none-eabi-gcc -mcpu=cortex-m4 -mfpu=fpv4-sp-d16 -mfloat-abi=hard``, newlib with semihosting), runs
both on every trace (``qemu-system-arm -machine mps2-an386 -semihosting -icount shift=0``) and compares
every word of every output row: the command, every telemetry field and the supervisor/core words of
``EXTRA_FIELDS``. One differing bit fails and names the case, the row (tick) and the field.

Each case states what it must have exercised (``Claims``): the law's commands non-zero and enabled on at
least ``active_ticks`` ACTIVE ticks, the modes visited, the fault bits seen; a trace that did not do so
fails however identical the two builds are.

Also: the M4 core's text/data/bss, the worst-case stack of the ``ob_core_tick`` call tree
(``-fcallgraph-info=su``) and the instructions per tick by law and by mode (``cost``): SysTick counts the
emulated CPU clock, and under ``-icount shift=0`` QEMU advances 1 ns of virtual time per instruction, so one
count of the 25 MHz SysTick is 40 instructions (the resolution). Cycles at 168 MHz assume ``CPI``.

``--app`` (``make arm``): also the whole C application (``host_tools.dev.app_pil``: the recorded frames and
serial bytes in, the frames out, through ob_loop_tick) on every law's tour and app_pil.APP_MATRIX's
fault-matrix cases, frame for frame and word for word, with its claims, its M4-only mutant, its cost per
tick and footprint (``app`` in the record, ``m4.app`` in bench.json).

Needs: ``apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm``; ``missing()`` names
what is absent.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import os
import re
import shutil
import struct
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from firmware import seamlog
from firmware.ccore import C_DIR, CORE_SOURCES, LAWS, CCommand, CTelemetry
from firmware.params import CONTROLLER_PARAMS
from firmware.records import Fault, Mode
from firmware.reference import KINDS

PIL_DIR = os.path.join(C_DIR, "pil")
try:  # what firmware.ccore links into the ctypes library (the application and its binding, once they exist)
    from firmware.ccore import APP_SOURCES, BINDING_SOURCES
    LIB_SOURCES = CORE_SOURCES + APP_SOURCES + BINDING_SOURCES
except ImportError:
    LIB_SOURCES = CORE_SOURCES + ("ob_binding.c",)
M4_FLAGS = ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard")
WARN = ("-Wall", "-Wextra", "-Wdouble-promotion", "-Wfloat-conversion", "-Wconversion", "-Wshadow", "-Werror")
STRICT = ("-std=c99", "-O2", "-ffp-contract=off", *WARN)
APT = "apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm"
OPS = {"arm": 0, "reset": 1, "disarm": 2, "set_reference": 3, "note_overrun": 4, "set_excitation": 5,
       "waive_test_stroke": 6, "note_lateness": 7}
EV_WORDS = 24
ICOUNT_SHIFT = 0  # 1 ns of virtual time per instruction
SYSTICK_HZ = 25e6  # the AN386 CPU clock QEMU models
INSN_PER_COUNT = 1e9 / SYSTICK_HZ / (1 << ICOUNT_SHIFT)  # 40 instructions per SysTick count
CPU_HZ = 168e6  # an STM32F4-class Cortex-M4F
# cycles per instruction assumed to convert QEMU's instruction count (QEMU models no pipeline): the M4's
# single-cycle ALU/FPU ops, 2-cycle loads and pipeline refills on taken branches, VDIV/VSQRT at 14 cycles,
# and flash wait states hidden by an ART-style prefetch; 1.5 is a conservative average for this FPU code
CPI = 1.5
PERIOD_S = 1e-3
BUDGET = 0.05  # the core's worst tick <= 5 % of the period (aim 2 %)
_EXC_KINDS = {"prbs": 0, "chirp": 1, "ramp": 2}

# every output row: tag, result, cycles, then these words. Command and telemetry: every field, from the
# records (a field added there is compared without an edit here); then the words a target-only change in
# the supervisor, the laws or the observers would show first.
EXTRA_FIELDS = (("sup.latched", "u"), ("sup.arm_reason", "u"), ("sup.trip_us", "u"), ("sup.exceptions", "u"),
                ("sup.overrun_cycles", "u"), ("sup.peak_spool_err", "f"), ("sup.peak_track_err", "f"),
                ("u_prev", "f"), ("param_error_index", "u"), ("gain_min_eig", "f"), ("law.integ", "f"),
                ("law.e", "f"), ("fallback.integ", "f"), ("obs.d1", "f"), ("obs.d2", "f"), ("obs.z2", "f"),
                ("adapt.th4", "f"), ("adapt.th5", "f"), ("est.gyro_bias", "f"), ("est.g1", "f"),
                ("ref.r0", "f"), ("law.ex.u_exc", "f"), ("law.ex.k", "u"))
_KIND = {"c_float": "f", "c_bool": "b", "c_ushort": "u", "c_uint": "u", "c_short": "u", "c_int": "u"}


def out_fields() -> list[tuple[str, str]]:
    """(C member of ob_core_t, kind f/b/u) of every output word after tag, result, cycles."""
    f = [(f"command.{n}", _KIND[t.__name__]) for n, t in CCommand._fields_]
    f += [(f"telemetry.{n}", _KIND[t.__name__]) for n, t in CTelemetry._fields_]
    return f + list(EXTRA_FIELDS)


ROW_HEAD = ("tag", "result", "cycles")


def fields_header() -> str:
    """pil_fields.h: the output words, and the trace's samples and link words (from firmware.seamlog and
    the records, so the trace format follows the seam without an edit of pil_main.c)."""
    from firmware.ccore import CLink
    lines = ["/* GENERATED by host_tools/dev/pil.py (fields_header): the PIL trace and output words */",
             f"#define PIL_N_SAMPLES {len(seamlog.SAMPLES)}u", f"#define PIL_N_LINK {len(seamlog.LINK_FIELDS)}u",
             f"#define PIL_N_OUT {len(out_fields())}u", "#define PIL_FILL(o, c) do { \\"]
    for i, (m, k) in enumerate(out_fields()):
        e = {"f": f"pil_bits((c)->{m})", "b": f"((c)->{m} ? 1u : 0u)", "u": f"(uint32_t)(c)->{m}"}[k]
        lines.append(f"    (o)[{i}] = {e}; \\")
    lines.append("} while (0)")
    kinds = {n: _KIND[t.__name__] for n, t in CLink._fields_}
    lines.append("#define PIL_LOAD_LINK(lk, w) do { \\")
    for i, n in enumerate(seamlog.LINK_FIELDS):
        e = f"(w)[{i}] != 0u" if kinds[n] == "b" else f"(w)[{i}]"
        lines.append(f"    (lk)->{n} = {e}; \\")
    lines.append("} while (0)")
    return "\n".join(lines) + "\n"


def missing() -> list[str]:
    """Tools of the PIL run that are not installed (empty: all there)."""
    out = [t for t in ("arm-none-eabi-gcc", "qemu-system-arm") if shutil.which(t) is None]
    if not out:
        r = subprocess.run(["arm-none-eabi-gcc", *M4_FLAGS, "-print-file-name=librdimon.a"], capture_output=True,
                           text=True)
        if r.returncode != 0 or not os.path.isabs(r.stdout.strip()):
            out.append("libnewlib-arm-none-eabi (librdimon.a)")
    return out


def _f(x: float) -> bytes:
    return struct.pack("<f", x)


def _event_words(op: str, a: dict, params: dict) -> bytes:
    w = bytearray(struct.pack("<I", OPS[op]))
    if op == "note_overrun":
        w += struct.pack("<I", int(a.get("missed_cycles", 1)) & 0xFFFFFFFF)
    elif op == "note_lateness":
        w += struct.pack("<I", max(0, int(a.get("late_us", 0))) & 0xFFFFFFFF)
    elif op == "set_reference":
        from firmware.reference import Reference
        ref = Reference(params)
        ref.set(a["kind"], **a.get("args", {}))
        w += struct.pack("<I", KINDS[a["kind"]]) + _f(ref.amp) + _f(ref.w) + _f(ref.phase)
        w += struct.pack("<I", ref.t0_us & 0xFFFFFFFF) + _f(ref.offset) + _f(ref.f0) + _f(ref.f1) + _f(ref.dur)
    elif op == "set_excitation":
        # as firmware.ccore._LawView.set_plan: the defaults, 1..4 steps padded with the last
        d = {"kind": "prbs", "kp_v_rad": 40.0, "amplitude_v": 1.0, "u_limit_v": 4.0, "hold_rad": 0.0,
             "steps_rad": (0.0,), "settle_s": 2.0, "duration_s": 60.0, "bit_s": 0.3, "seed": 1, "f0_hz": 0.05,
             "f1_hz": 3.0, "taper_s": 0.5}
        d.update(a)
        steps = tuple(float(s) for s in d["steps_rad"])
        if not 1 <= len(steps) <= 4:
            raise ValueError(f"PIL trace: set_excitation needs 1..4 steps_rad, got {len(steps)}")
        w += struct.pack("<I", _EXC_KINDS[d["kind"]])
        for k in ("kp_v_rad", "amplitude_v", "u_limit_v", "hold_rad"):
            w += _f(d[k])
        for s in steps + (steps[-1],) * (4 - len(steps)):
            w += _f(s)
        w += struct.pack("<I", len(steps))
        for k in ("settle_s", "duration_s", "bit_s"):
            w += _f(d[k])
        w += struct.pack("<I", int(d["seed"]) & 0xFFFFFFFF)
        for k in ("f0_hz", "f1_hz", "taper_s"):
            w += _f(d[k])
    w += bytes(4 * (1 + EV_WORDS) - len(w))
    return bytes(w)


def write_trace(log: seamlog.SeamLog, path: str) -> int:
    """The seam log as a PIL trace; returns the number of ticks. Values go in as binary32 (the seam)."""
    from host_tools.bench.replay import make_core
    h = log.header
    if h["law"] not in LAWS:
        raise ValueError(f"PIL trace: law {h['law']!r} not supported (one of {', '.join(LAWS)})")
    py = make_core(h, "py")  # the validated parameter set, the reference as the core holds it
    seed = h.get("nonce_seed")
    b = bytearray(struct.pack("<6I", 0x4C50424F, 3, LAWS.index(h["law"]), len(CONTROLLER_PARAMS),
                              0 if seed is None else 1, 0 if seed is None else int(seed) & 0xFFFFFFFF))
    for s in CONTROLLER_PARAMS:
        b += _f(py.p[s.name])
    r = py.ref
    b += struct.pack("<i", r.kind) + _f(r.amp) + _f(r.w) + _f(r.phase) + struct.pack("<I", r.t0_us & 0xFFFFFFFF)
    b += _f(r.offset) + _f(r.f0) + _f(r.f1) + _f(r.dur)
    ticks = 0
    for kind, v in log.items:
        if kind == "event":
            op = v["op"]
            if op not in OPS:
                raise ValueError(f"PIL trace: event {op!r} not supported")
            b += struct.pack("<I", 2) + _event_words(op, v.get("args") or {}, py.p)
            continue
        ticks += 1
        b += struct.pack("<II", 1, v[0] & 0xFFFFFFFF)
        i = 1
        for _ in seamlog.SAMPLES:
            b += _f(v[i]) + struct.pack("<III", v[i + 1] & 0xFFFFFFFF, v[i + 2], v[i + 3] & 0xFFFFFFFF)
            i += 4
        n = len(seamlog.LINK_FIELDS)
        b += struct.pack(f"<{n}I", *(int(x) & 0xFFFFFFFF for x in v[i:i + n]))
    b += struct.pack("<I", 0)
    with open(path, "wb") as fh:
        fh.write(b)
    return ticks


def _run(cmd: list[str], cwd: str | None = None, timeout: float = 600.0, env=None) -> subprocess.CompletedProcess:
    r = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout, env=env)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({r.returncode}):\n{r.stdout}\n{r.stderr}")
    return r


def _gen(out_dir: str) -> None:
    os.makedirs(out_dir, exist_ok=True)
    with open(os.path.join(out_dir, "pil_fields.h"), "w") as fh:
        fh.write(fields_header())


def _sources(src_dir: str, driver: str = "pil_main.c") -> list[str]:
    return [os.path.join(src_dir, "pil", driver), *[os.path.join(src_dir, s) for s in CORE_SOURCES]]


def build_host(out_dir: str, src_dir: str = C_DIR, cc: str | None = None, flags: tuple[str, ...] = STRICT,
               name: str = "pil_host", link: tuple[str, ...] = (), driver: str = "pil_main.c") -> str:
    """The PIL driver (or ``driver``: unit_main.c) + core for this machine: ``cc`` (default $CC or cc)."""
    _gen(out_dir)
    exe = os.path.join(out_dir, name)
    _run([cc or os.environ.get("CC") or "cc", *flags, "-I", out_dir, "-o", exe, *_sources(src_dir, driver), *link,
          "-lm"])
    return exe


M3_SOFT_FLAGS = ("-mcpu=cortex-m3", "-mthumb", "-mfloat-abi=soft")  # an FPU-less part: libgcc's soft float


def build_m4(out_dir: str, src_dir: str = C_DIR, driver: str = "pil_main.c", name: str = "pil_m4.elf",
             cpu: tuple[str, ...] = M4_FLAGS) -> str:
    _gen(out_dir)
    elf = os.path.join(out_dir, name)
    _run(["arm-none-eabi-gcc", *cpu, *STRICT, "-DOB_PIL_CYCLES", "-I", out_dir, "-specs=rdimon.specs",
          "-nostartfiles", "-T", os.path.join(PIL_DIR, "mps2_an386.ld"), "-o", elf,
          os.path.join(PIL_DIR, "startup_m4.c"), *_sources(src_dir, driver)])
    return elf


def _qemu(elf: str, cwd: str, machine: tuple[str, str] = ("mps2-an386", "cortex-m4")) -> None:
    _run(["qemu-system-arm", "-machine", machine[0], "-cpu", machine[1], "-nographic", "-monitor", "none",
          "-serial", "none", "-semihosting", "-icount", f"shift={ICOUNT_SHIFT}", "-kernel", elf], cwd=cwd)


def unit(work: str, src_dir: str = C_DIR, host_only: bool = False) -> dict:
    """pil/unit_main.c (the target code's edge paths, its expectations checked in C) on the host and, unless
    ``host_only``, on the M4: both pass, and their result words are bit-identical."""
    work = os.path.abspath(work)
    os.makedirs(os.path.join(work, "host"), exist_ok=True)
    exe = build_host(work, src_dir, name="unit_host", driver="unit_main.c")
    _run([exe], cwd=os.path.join(work, "host"))
    with open(os.path.join(work, "host", "pil_unit.bin"), "rb") as fh:
        h = fh.read()
    out = {"words": len(h) // 4, "host_passed": True}
    if not host_only:
        os.makedirs(os.path.join(work, "m4"), exist_ok=True)
        _qemu(build_m4(work, src_dir, driver="unit_main.c", name="unit_m4.elf"), os.path.join(work, "m4"))
        with open(os.path.join(work, "m4", "pil_unit.bin"), "rb") as fh:
            m = fh.read()
        diff = [i for i in range(0, min(len(h), len(m)) - 3, 4) if h[i:i + 4] != m[i:i + 4]]
        out.update({"m4_passed": True, "identical": h == m and len(h) > 0,
                    "first_differing_word": diff[0] // 4 if diff else None})
    return out


def stack_worst(objs: list[str]):
    """The worst stack (bytes) below a function, from GCC's -fstack-usage/-fcallgraph-info ``.ci`` files beside
    the objects: ``worst(name)`` is its own frame plus its deepest callee chain."""
    own: dict[str, int] = {}
    edges: dict[str, set[str]] = {}
    for o in objs:
        with open(o[:-2] + ".ci") as fh:
            for ln in fh:
                m = re.match(r'node: \{ title: "([^"]+)" label: "[^"]*\\n(\d+) bytes', ln)
                if m:
                    own[m.group(1)] = int(m.group(2))
                m = re.match(r'edge: \{ sourcename: "([^"]+)" targetname: "([^"]+)"', ln)
                if m:
                    edges.setdefault(m.group(1), set()).add(m.group(2))

    def worst(n: str, depth: int = 0) -> int:
        if depth > 64:
            raise RuntimeError(f"call tree deeper than 64 at {n}: recursion?")
        return own.get(n, 0) + max((worst(c, depth + 1) for c in edges.get(n, ())), default=0)
    return worst


def m4_core_figures(out_dir: str, src_dir: str = C_DIR) -> dict:
    """text/data/bss of the core objects for the M4 and the worst-case stack of the ob_core_tick tree."""
    objs = []
    os.makedirs(out_dir, exist_ok=True)
    for s in CORE_SOURCES:
        o = os.path.join(out_dir, s[:-2] + ".o")
        _run(["arm-none-eabi-gcc", *M4_FLAGS, *STRICT, "-fstack-usage", "-fcallgraph-info=su", "-c",
              os.path.join(src_dir, s), "-o", o])
        objs.append(o)
    size = _run(["arm-none-eabi-size", "-t", *objs]).stdout.splitlines()[-1].split()
    worst = stack_worst(objs)

    return {"text": int(size[0]), "data": int(size[1]), "bss": int(size[2]),
            "tick_stack_bytes": worst("ob_core_tick"), "set_params_stack_bytes": worst("ob_core_set_params")}


def read_rows(path: str) -> np.ndarray:
    """The output rows (n x (3 + len(out_fields()))) as uint32."""
    w = len(ROW_HEAD) + len(out_fields())
    a = np.fromfile(path, dtype="<u4")
    return a[:len(a) - len(a) % w].reshape(-1, w)


def field_names() -> list[str]:
    return list(ROW_HEAD) + [m for m, _ in out_fields()]


def run_host(exe: str, trace: str, work: str, env=None) -> np.ndarray:
    os.makedirs(work, exist_ok=True)
    shutil.copy(trace, os.path.join(work, "pil_in.bin"))
    _run([exe], cwd=work, env=env)
    return read_rows(os.path.join(work, "pil_out.bin"))


def run_m4(elf: str, trace: str, work: str, machine: tuple[str, str] = ("mps2-an386", "cortex-m4")) -> np.ndarray:
    os.makedirs(work, exist_ok=True)
    shutil.copy(trace, os.path.join(work, "pil_in.bin"))
    _qemu(elf, work, machine)
    return read_rows(os.path.join(work, "pil_out.bin"))


def _fmt(name: str, w: int) -> str:
    kind = dict(out_fields()).get(name, "u")
    if kind == "f":
        return f"{struct.unpack('<f', struct.pack('<I', int(w)))[0]!r} (0x{int(w):08x})"
    return f"{int(w)} (0x{int(w):08x})"


def compare(a: np.ndarray, b: np.ndarray, case: str, what: str = "M4 vs host", keep: int = 5) -> dict:
    """Every word of every row but the cycle count; the first differences named by case, row, tick, field."""
    names = field_names()
    out = {"rows": [len(a), len(b)], "differing_rows": 0, "differing_words": 0, "first": []}
    n = min(len(a), len(b))
    if len(a) != len(b):
        out["first"].append(f"{case}: {what}: {len(a)} vs {len(b)} output rows")
    d = a[:n] != b[:n]
    d[:, 2] = False  # the cycle count is the target's alone
    rows = np.nonzero(d.any(axis=1))[0]
    out["differing_rows"] = int(len(rows))
    out["differing_words"] = int(d.sum())
    ticks = np.cumsum(a[:n, 0] == 1)
    for r in rows[:keep]:
        for c in np.nonzero(d[r])[0][:3]:
            out["first"].append(f"{case}: {what}: row {int(r)} (tick {int(ticks[r])}, "
                                f"{'event' if a[r, 0] == 2 else 'tick'}), field {names[c]}: "
                                f"{_fmt(names[c], a[r, c])} vs {_fmt(names[c], b[r, c])}")
    out["identical"] = len(a) == len(b) > 0 and not len(rows)
    return out


# ---- the cases and what each must have exercised -----------------------------------------------------

@dataclasses.dataclass
class Claims:
    """What a case's output must show: commands non-zero and enabled on at least ``active_ticks`` ACTIVE
    ticks; every mode of ``modes`` visited; every bit of ``faults`` in the fault word at some tick (and in
    the latched word, for ``latched``)."""
    active_ticks: int = 1000
    modes: tuple[str, ...] = ("STANDBY", "ACTIVE")
    faults: int = 0
    latched: int = 0


@dataclasses.dataclass
class PilCase:
    name: str
    law: str
    log: str  # seam.bin or its directory
    claims: Claims
    group: str = "tour"  # tour (a law through every mode), matrix (a fault-matrix case), bench


def check_claims(rows: np.ndarray, c: Claims) -> tuple[dict, list[str]]:
    """What the rows show and what of ``c`` they do not."""
    names = field_names()
    ix = {n: i for i, n in enumerate(names)}
    t = rows[rows[:, 0] == 1]
    mode = t[:, ix["telemetry.mode"]]
    u = t[:, ix["command.u_v"]]
    en = t[:, ix["command.enable"]]
    active_cmd = int(((mode == Mode.ACTIVE) & en.astype(bool) & ((u & 0x7FFFFFFF) != 0)).sum())
    visited = [m.name for m in Mode if (mode == m).any()]
    seen = int(np.bitwise_or.reduce(t[:, ix["telemetry.faults"]])) if len(t) else 0
    latched = int(np.bitwise_or.reduce(t[:, ix["sup.latched"]])) if len(t) else 0
    got = {"ticks": int(len(t)), "active_command_ticks": active_cmd, "modes": visited,
           "faults_seen": f"0x{seen:08x}", "latched": f"0x{latched:08x}",
           "mode_ticks": {m.name: int((mode == m).sum()) for m in Mode}}
    bad = []
    if active_cmd < max(1, c.active_ticks):
        bad.append(f"{active_cmd} ACTIVE ticks with a non-zero enabled command, claimed >= {c.active_ticks}")
    for m in c.modes:
        if m not in visited:
            bad.append(f"mode {m} never visited (visited {', '.join(visited) or 'none'})")
    if c.faults & ~seen:
        bad.append(f"fault bits {Fault(c.faults & ~seen)!r} never in the fault word")
    if c.latched & ~latched:
        bad.append(f"fault bits {Fault(c.latched & ~latched)!r} never latched")
    return got, bad


TOUR_S = 3.5
TOUR_RESET_MS = 3200
_TOUR_MODES = ("INIT", "STANDBY", "TEST", "ACTIVE", "DEGRADED", "SAFE")


def record_tour(d: str, law: str, scenario: str = "lab", overrides: dict | None = None,
                refs: tuple = (), name: str | None = None, claims: Claims | None = None) -> PilCase:
    """A law through every mode, closed loop (lockstep SIL, the real drivers): INIT (the IMU silent for the
    first 60 ms), STANDBY, TEST (the cab terminal's arm at 0.3 s: the test stroke, about 0.47 s), ACTIVE,
    DEGRADED (pressure A silent 1.7-2.0 s, then its settling time), SAFE (the stroke silent 2.9-2.95 s),
    reset at 3.2 s (TEST again) and re-armed.
    ``overrides``: controller parameters on top of the scenario's; ``refs``: (tick, kind, args) reference
    changes (the operator's set_reference, recorded as events)."""
    from sim_target.faults import FaultKnob
    from sim_target.lockstep import Rig, RunConfig, controller_params
    from sim_target.params import load_plant
    from sim_target.scenarios import SCENARIOS
    knobs = {"imu_roll": FaultKnob("off", 0.0, 0.06), "p_a": FaultKnob("off", 1.7, 2.0),
             "stroke": FaultKnob("off", 2.9, 2.95)}
    cfg = RunConfig(scenario, law, log_dir=d, faults=knobs)
    if overrides:
        cal = controller_params(load_plant(SCENARIOS[scenario].plant), cfg)
        cal.update(overrides)
        cfg = dataclasses.replace(cfg, calibration=cal)
    at = {k: (kind, args) for k, kind, args in refs}
    with contextlib.nullcontext() if _have(d) else Rig(cfg) as rig:
        for k in range(0 if rig is None else int(TOUR_S * 1000)):
            if k == TOUR_RESET_MS:
                rig.ops.reset()
                rig.armed = False  # and arm again, as the rig's own arming does
            if k in at:
                rig.ops.set_reference(at[k][0], **at[k][1])
            rig.step()
    return PilCase(name or f"tour_{scenario}_{law}", law, d, claims or Claims(
        active_ticks=1200, modes=_TOUR_MODES,
        faults=int(Fault.IMU_STALE | Fault.DEVICE | Fault.STROKE_STALE), latched=int(Fault.STROKE_STALE)))


_STEP_CHIRP = ((800, "step", {"amplitude_rad": 0.03}), (1900, "chirp", {"amplitude_rad": 0.03, "f0_hz": 0.2,
                                                                         "f1_hz": 2.0, "duration_s": 0.5}),
               (2700, "hold", {}), (3200, "sine", {"amplitude_rad": 0.02, "freq_rad_s": 3.0}))
_ALL = _TOUR_MODES
_TOUR_SEEN = int(Fault.IMU_STALE | Fault.DEVICE)
# the other forms a user can configure, each through the same mode tour: (name, law, overrides, refs[,
# claims where the form trips on its own before the stroke fault: as measured, and as designed])
VARIANTS = (
    ("nrcdc_eso_step_chirp", "nrcdc", {"observer": 1.0}, _STEP_CHIRP),
    # the paper's explicit FTDO at 1 ms chatters: the boom limit trips after the pressures come back
    ("nrcdc_ftdo_explicit_paper_gains", "nrcdc", {"observer": 2.0, "ftdo_paper_gains": 1.0}, (),
     Claims(600, _ALL, _TOUR_SEEN, int(Fault.BOOM_LIMIT))),
    ("nrcdc_adapt_common", "nrcdc", {"adapt_gain": 20.0, "adapt_mode": 0.0}, ()),
    ("nrcdc_adapt_theta4", "nrcdc", {"adapt_gain": 20.0, "adapt_mode": 1.0}, ()),
    ("nrcdc_adapt_both", "nrcdc", {"adapt_gain": 20.0, "adapt_mode": 2.0}, ()),
    ("nrcdc_f32_paper_no_gyro_bias", "nrcdc", {"f32_mode": 0.0, "gyro_bias_tau_s": 0.0}, ()),
    ("flc_paper_form", "flc", {"baseline_f32_mode": 0.0}, _STEP_CHIRP),
    ("rfc_paper_form", "rfc", {"baseline_f32_mode": 0.0}, ()),
    # without its feed-forward VFPI lags the chirp beyond the tracking bound
    ("vfpi_no_pendulum_ff", "vfpi", {"vfpi_pendulum_ff": 0.0}, _STEP_CHIRP,
     Claims(1200, _ALL, _TOUR_SEEN, int(Fault.TRACKING))),
)


def record_bench(d: str) -> PilCase:
    """The bench law (excite): a PRBS, a chirp and a ramp plan, each armed from STANDBY and disarmed."""
    from sim_target.lockstep import Rig, RunConfig
    plans = ({"kind": "prbs", "settle_s": 0.2, "duration_s": 0.8, "bit_s": 0.05, "amplitude_v": 1.0},
             {"kind": "chirp", "settle_s": 0.2, "duration_s": 0.8, "f0_hz": 0.5, "f1_hz": 5.0, "amplitude_v": 1.0,
              "taper_s": 0.2},
             {"kind": "ramp", "kp_v_rad": 0.0, "amplitude_v": 0.5, "u_limit_v": 0.5, "settle_s": 0.1,
              "duration_s": 0.6, "steps_rad": (0.0, 0.02)})
    with contextlib.nullcontext() if _have(d) else Rig(RunConfig("lab", "excite", log_dir=d, arm_at_s=0.0)) as rig:
        for _ in range(0 if rig is None else 200):
            rig.step()
        for plan in plans if rig is not None else ():
            rig.ops.set_excitation(**plan)
            rig.ops.arm()
            for _ in range(1200):
                rig.step()
            rig.ops.disarm()
            for _ in range(100):
                rig.step()
    return PilCase("bench_excite", "excite", d, Claims(active_ticks=1500, modes=("STANDBY", "ACTIVE")), "bench")


TEST_STROKE_S = 0.6  # the first ARM's test stroke (about 0.47 s in TEST) before ACTIVE, with a margin


def matrix_claims(name: str, log_path: str) -> Claims:
    """A fault-matrix case: ACTIVE from the arm until the injection, its designed mode reached, and (SAFE,
    DEGRADED) a fault bit that the recording (Python) core had in its fault word there in the word too.
    Exception cases: their SAFE comes from the app's handler (note_exception), not from the inputs."""
    from host_tools.sim import faults
    case = faults.CASES[name]
    modes = ["STANDBY", "ACTIVE"]
    bits = 0
    if not case.exception and case.expect != "ACTIVE":
        if case.expect not in modes:
            modes.append(case.expect)
        log = seamlog.read(log_path)
        i_mode, i_f = seamlog.TICK_FIELDS.index("mode"), seamlog.TICK_FIELDS.index("faults")
        for kind, v in log.items:
            if kind == "tick" and v[0] >= faults.T_INJ_S * 1e6 and Mode(v[i_mode]).name == case.expect and v[i_f]:
                bits = v[i_f] & -v[i_f]  # its lowest bit
                break
    return Claims(active_ticks=int((faults.T_INJ_S - 0.6 - TEST_STROKE_S) * 1000), modes=tuple(modes),
                  faults=int(bits))


def _record_matrix_one(arg: tuple[str, str]) -> str:
    name, d = arg
    from host_tools.sim import faults
    faults.run_case(name, log_dir=d)
    return name


def record_matrix(root: str, names: list[str] | None = None, jobs: int = 2) -> list[PilCase]:
    """Every fault-matrix case's seam log (host_tools.sim.faults, Python core, closed loop)."""
    import multiprocessing as mp

    from host_tools.sim import faults
    names = list(faults.CASES) if names is None else names
    args = [(n, os.path.join(root, n)) for n in names]
    todo = [a for a in args if not _have(a[1])]
    if jobs > 1:
        with mp.get_context("fork").Pool(jobs) as pool:
            list(pool.imap_unordered(_record_matrix_one, todo))
    else:
        for a in todo:
            _record_matrix_one(a)
    return [PilCase(f"matrix_{n}", faults.CONTROLLER, d, matrix_claims(n, os.path.join(d, "seam.bin")), "matrix")
            for n, d in args]


REUSE = False  # --reuse: keep a case's seam log recorded before (development; make arm records afresh)


def _have(d: str) -> bool:
    return REUSE and os.path.exists(os.path.join(d, "seam.bin"))


def record_all(root: str, laws: tuple[str, ...] = (), matrix: list[str] | None = None, jobs: int = 2,
               scenarios: tuple[str, ...] = ("lab", "field")) -> list[PilCase]:
    from firmware.laws import LAW_NAMES
    cases = [record_tour(os.path.join(root, f"tour_{sc}_{law}"), law, sc)
             for sc in scenarios for law in (laws or LAW_NAMES)]
    cases += [record_tour(os.path.join(root, f"variant_{v[0]}"), v[1], "lab", v[2], v[3], f"variant_{v[0]}",
                          *v[4:]) for v in VARIANTS if not laws or v[1] in laws]
    cases.append(record_bench(os.path.join(root, "bench_excite")))
    return cases + record_matrix(os.path.join(root, "matrix"), matrix, jobs)


# ---- the run ---------------------------------------------------------------------------------------

def _stats(x: list[int]) -> dict:
    if not x:
        return {}
    a = np.sort(np.asarray(x, dtype=np.float64)) * INSN_PER_COUNT
    worst = float(a[-1])
    return {"ticks": int(len(a)), "median_insn": float(np.median(a)), "p99_insn": float(a[int(0.99 * (len(a) - 1))]),
            "worst_insn": worst, "worst_cycles_168mhz": worst * CPI,
            "worst_us_168mhz": worst * CPI / CPU_HZ * 1e6, "worst_pct_of_1ms": 100.0 * worst * CPI / CPU_HZ / PERIOD_S}


def cost(per_case: list[tuple[PilCase, np.ndarray]]) -> dict:
    """M4 instructions per tick (QEMU -icount) by law, by mode and by law x mode; cycles at 168 MHz."""
    imode = field_names().index("telemetry.mode")
    by_law: dict[str, list[int]] = {}
    by_mode: dict[str, list[int]] = {}
    by_both: dict[str, list[int]] = {}
    for case, rows in per_case:
        t = rows[rows[:, 0] == 1]
        for m in Mode:
            c = t[t[:, imode] == m][:, 2].tolist()
            by_law.setdefault(case.law, []).extend(c)
            by_mode.setdefault(m.name, []).extend(c)
            by_both.setdefault(f"{case.law}/{m.name}", []).extend(c)
    allc = [x for v in by_law.values() for x in v]
    s = _stats(allc)
    return {"assumption": f"QEMU -icount shift={ICOUNT_SHIFT}: 1 instruction per ns of virtual time; the "
                          f"{SYSTICK_HZ / 1e6:.0f} MHz SysTick around ob_core_tick gives instructions with a "
                          f"resolution of {INSN_PER_COUNT:.0f}; cycles = instructions x CPI {CPI} (assumed: "
                          f"QEMU models no pipeline) at {CPU_HZ / 1e6:.0f} MHz",
            "cpi": CPI, "cpu_hz": CPU_HZ, "resolution_insn": INSN_PER_COUNT, "all": s,
            "budget_pct": 100 * BUDGET, "within_budget": bool(s) and s["worst_pct_of_1ms"] <= 100 * BUDGET,
            "by_law": {k: _stats(v) for k, v in by_law.items() if v},
            "by_mode": {k: _stats(v) for k, v in by_mode.items() if v},
            "by_law_mode": {k: _stats(v) for k, v in by_both.items() if v}}


def _map(fn, items, jobs: int):
    if jobs <= 1:
        return [fn(x) for x in items]
    with ThreadPoolExecutor(jobs) as ex:
        return list(ex.map(fn, items))


def run_cases(cases: list[PilCase], work: str, src_dir: str = C_DIR, jobs: int = 2, figures: bool = True,
              host_exe: str | None = None) -> dict:
    """Every case on the host build (``host_exe``: one built before) and the M4 build; the comparison, the
    claims, the cost."""
    miss = missing()
    if miss:
        raise RuntimeError(f"PIL needs {', '.join(miss)}: {APT}")
    from host_tools.bench.replay import seam_path
    work = os.path.abspath(work)
    os.makedirs(work, exist_ok=True)
    exe, elf = _map(lambda f: f(), [lambda: host_exe or build_host(os.path.join(work, "build_host"), src_dir),
                                    lambda: build_m4(os.path.join(work, "build_m4"), src_dir)], jobs)
    traces = {}
    for c in cases:
        traces[c.name] = os.path.join(work, "traces", c.name + ".bin")
        os.makedirs(os.path.dirname(traces[c.name]), exist_ok=True)
        write_trace(seamlog.read(seam_path(c.log)), traces[c.name])

    def one(c: PilCase) -> dict:
        h = run_host(exe, traces[c.name], os.path.join(work, "host", c.name))
        m = run_m4(elf, traces[c.name], os.path.join(work, "m4", c.name))
        cmp = compare(m, h, c.name)
        got, bad = check_claims(h, c.claims)
        return {"case": c.name, "law": c.law, "group": c.group, "compare": cmp, "exercised": got,
                "claims": dataclasses.asdict(c.claims), "claim_failures": bad, "_m4": m}

    res = _map(one, cases, jobs)
    per = [(c, r.pop("_m4")) for c, r in zip(cases, res)]
    ok = all(r["compare"]["identical"] and not r["claim_failures"] for r in res) and bool(res)
    out = {"ok": ok, "cases": res, "fields": field_names(), "m4_cost": cost(per), "host_exe": exe}
    if figures:
        out["m4_core"] = m4_core_figures(os.path.join(work, "build_fig"), src_dir)
    return out


# ---- coverage, compilers, sanitizers (host builds over the same traces) --------------------------------

COVER_FLOOR = {"line": 95.0, "branch": 85.0}  # percent of the controller core's target code
try:  # the protocol layer (issue 24) has its own tests; the core's tick path is what PIL covers
    from firmware.ccore import PROTOCOL_SOURCES
except ImportError:
    PROTOCOL_SOURCES = ()
TICK_SOURCES = tuple(s for s in CORE_SOURCES if s not in PROTOCOL_SOURCES)
TARGET_FILTER = r".*/(" + "|".join(re.escape(s) for s in TICK_SOURCES) + r")$"
COVER_EXCLUDE = r".*/ob_\w*binding\.c$"  # host-only: the ctypes accessors


# the C tests through the ctypes binding (OB_CCORE_LIB: the instrumented library); the install-step test
# checks which library loads, so it is not one of them here
C_TESTS = [sys.executable, "-m", "pytest", os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(
    os.path.abspath(__file__)))), "tests", "test_ccore.py"), "-q", "-n", "0", "-p", "no:cacheprovider",
    "-k", "not install_step"]


def coverage(traces: list[str], work: str, extra: list[list[str]] | None = None) -> dict:
    """gcov (gcc --coverage -O0) of the host build over every trace (and ``extra`` commands run with
    OB_CCORE_LIB pointing at a --coverage build of the ctypes library, e.g. the C tests); gcovr's line and
    branch figures of the target code, the uncovered lines per file."""
    import json
    work = os.path.abspath(work)
    shutil.rmtree(work, ignore_errors=True)
    flags = ("-std=c99", "-O0", "-ffp-contract=off", "--coverage")
    exe = build_host(work, flags=flags, name="pil_cov")
    for i, t in enumerate(traces):
        run_host(exe, t, os.path.join(work, "run", str(i)))
    os.makedirs(os.path.join(work, "run", "unit"), exist_ok=True)
    _run([build_host(work, flags=flags, name="unit_cov", driver="unit_main.c")], cwd=os.path.join(work, "run", "unit"))
    if extra:
        lib = os.path.join(work, "libobcore_cov.so")
        _run(["gcc", *flags, "-fPIC", "-shared", "-o", lib, *[os.path.join(C_DIR, s) for s in LIB_SOURCES], "-lm"],
             cwd=work)
        env = {**os.environ, "OB_CCORE_LIB": lib}
        tests = []
        for cmd in extra:  # a failing test fails the run, but the coverage is still measured and reported
            t = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=1800)
            tests.append({"cmd": " ".join(cmd[-8:]), "rc": t.returncode,
                          "summary": (t.stdout.strip().splitlines() or [""])[-1]})
    js = os.path.join(work, "gcovr.json")
    base = ["gcovr", "-r", C_DIR, "--object-directory", work, "--filter", TARGET_FILTER, "--exclude", COVER_EXCLUDE]
    _run([*base, "--json-summary", js, work])
    txt = _run([*base, "--txt", "-", work]).stdout
    btxt = _run([*base, "--branches", "--txt", "-", work]).stdout
    with open(js) as fh:
        d = json.load(fh)
    files = {os.path.basename(f["filename"]): {"line_pct": f["line_percent"], "branch_pct": f["branch_percent"],
                                              "lines": f["line_total"], "branches": f["branch_total"]}
             for f in d["files"]}
    missing = {}
    for ln in txt.splitlines():
        m = re.match(r"(ob_\w+\.c)\s+\d+\s+\d+\s+\d+%\s+(.*)$", ln)
        if m and m.group(2).strip():
            missing[m.group(1)] = m.group(2).strip()
    out = {"line_pct": d["line_percent"], "branch_pct": d["branch_percent"], "lines": d["line_total"],
           "branches": d["branch_total"], "floor": COVER_FLOOR, "files": files, "uncovered_lines": missing,
           "tool": "gcc --coverage -O0, gcovr", "report": txt + "\n" + btxt}
    out["meets_floor"] = out["line_pct"] >= COVER_FLOOR["line"] and out["branch_pct"] >= COVER_FLOOR["branch"]
    out["c_tests"] = tests if extra else []
    out["c_tests_passed"] = all(t["rc"] == 0 for t in out["c_tests"])
    return out


COMPILERS = ("gcc", "clang")
OPT_LEVELS = ("-O0", "-O2", "-Os")
SANITIZE = ("-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer", "-g")


def _against(exe: str, traces: dict[str, str], ref: dict[str, np.ndarray], work: str, what: str, jobs: int,
             env=None) -> dict:
    def one(item):
        name, t = item
        return compare(run_host(exe, t, os.path.join(work, name), env=env), ref[name], name, what)
    res = _map(one, sorted(traces.items()), jobs)
    return {"identical": all(r["identical"] for r in res), "cases": len(res),
            "differing_cases": [f for r in res for f in r["first"][:1]]}


def compilers(traces: dict[str, str], ref: dict[str, np.ndarray], work: str, jobs: int = 2) -> dict:
    """The host build with gcc and clang at -O0, -O2, -Os: every trace's rows against ``ref`` (the
    reference host build), bit for bit."""
    out = {}
    for cc in COMPILERS:
        if shutil.which(cc) is None:
            out[cc] = {"skipped": f"{cc} not installed"}
            continue
        for opt in OPT_LEVELS:
            d = os.path.join(os.path.abspath(work), f"{cc}{opt}")
            exe = build_host(d, cc=cc, flags=("-std=c99", opt, "-ffp-contract=off", "-fno-fast-math", *WARN))
            out[f"{cc} {opt}"] = _against(exe, traces, ref, os.path.join(d, "run"), f"{cc} {opt} vs host", jobs)
    return out


def sanitizers(traces: dict[str, str], ref: dict[str, np.ndarray], work: str, jobs: int = 2) -> dict:
    """The host build under AddressSanitizer + UndefinedBehaviorSanitizer (any report aborts the run) over
    every trace and the unit driver; the rows still bit-identical to ``ref``."""
    d = os.path.abspath(work)
    flags = ("-std=c99", "-O1", "-ffp-contract=off", *SANITIZE)
    env = {**os.environ, "ASAN_OPTIONS": "detect_leaks=1:abort_on_error=0:halt_on_error=1",
           "UBSAN_OPTIONS": "halt_on_error=1:print_stacktrace=1"}
    exe = build_host(d, flags=flags, name="pil_san")
    r = _against(exe, traces, ref, os.path.join(d, "run"), "ASan+UBSan vs host", jobs, env=env)
    u = os.path.join(d, "unit")
    os.makedirs(u, exist_ok=True)
    _run([build_host(d, flags=flags, name="unit_san", driver="unit_main.c")], cwd=u, env=env)
    return {"flags": " ".join(SANITIZE), "reports": 0, "unit_driver": "passed", **r}


def softfloat(cases: list[PilCase], traces: dict[str, str], ref: dict[str, np.ndarray], work: str,
              jobs: int = 2) -> dict:
    """The fixed-point question's cost side: the same core on an FPU-less Cortex-M3 (QEMU mps2-an385,
    libgcc's IEEE soft float) over ``cases``: bit-identical to the host, and its instructions per tick."""
    work = os.path.abspath(work)
    elf = build_m4(os.path.join(work, "build"), name="pil_m3.elf", cpu=M3_SOFT_FLAGS)

    def one(c: PilCase):
        rows = run_m4(elf, traces[c.name], os.path.join(work, c.name), ("mps2-an385", "cortex-m3"))
        return c, rows, compare(rows, ref[c.name], c.name, "M3 soft float vs host")
    res = _map(one, cases, jobs)
    return {"cpu": "Cortex-M3, no FPU (" + " ".join(M3_SOFT_FLAGS) + ")", "identical": all(r[2]["identical"] for r in res),
            "differing": [f for r in res for f in r[2]["first"][:1]], "cost": cost([(c, rows) for c, rows, _ in res])}


# M4-only changes (``#ifdef __arm__``) that PIL must catch: (file, the line after which it goes, the code,
# the output field the first difference must name)
MUTANTS = {
    "vfpi_kp_plus_1ulp": ("ob_laws.c", "        l->kp = p->vfpi_kp;\n",
                          "#ifdef __arm__\n        { union { float f; uint32_t u; } b; b.f = l->kp; b.u += 1u; "
                          "l->kp = b.f; }\n#endif\n", "command.u_v"),
    "telemetry_d2_sign_one_tick": ("ob_core.c", "    tm->op_refused = c->op_refused;\n",
                                   "#ifdef __arm__\n    if (c->tick_count == 1500u) { tm->d2_hat_n_kgm2_s = "
                                   "-tm->d2_hat_n_kgm2_s; }\n#endif\n", "telemetry.d2_hat_n_kgm2_s"),
}


def mutate(dst: str, name: str, table: dict | None = None) -> str:
    """A copy of firmware/c in ``dst`` with mutant ``name`` (of ``table``, default MUTANTS) applied; returns
    ``dst``."""
    fname, after, code, _ = (MUTANTS if table is None else table)[name]
    shutil.copytree(C_DIR, dst, ignore=shutil.ignore_patterns("build", "__pycache__", "*.so"), dirs_exist_ok=True)
    path = os.path.join(dst, fname)
    with open(path) as fh:
        src = fh.read()
    if src.count(after) != 1:
        raise RuntimeError(f"mutant {name}: anchor {after.strip()!r} not found once in {fname}")
    with open(path, "w") as fh:
        fh.write(src.replace(after, after + code))
    return dst


def run_mutants(cases: list[PilCase], work: str, names: tuple[str, ...] | None = None, jobs: int = 2,
                host_exe: str | None = None) -> dict:
    """Each mutant on ``cases``: caught when some case differs and the first difference names its field
    (the host build: ``host_exe``, the shipped sources' one, or built here from the mutated copy)."""
    out = {}
    for name in names or tuple(MUTANTS):
        d = os.path.join(work, name)
        r = run_cases(cases, d, src_dir=mutate(os.path.join(d, "src"), name), jobs=jobs, figures=False,
                      host_exe=host_exe)
        first = [f for c in r["cases"] for f in c["compare"]["first"]]
        field = MUTANTS[name][3]
        out[name] = {"caught": not r["ok"] and any(f"field {field}:" in f for f in first),
                     "differing_cases": [c["case"] for c in r["cases"] if not c["compare"]["identical"]],
                     "first": first[:3]}
    return out


def bench_figures(r: dict) -> dict:
    """The bench.json ``m4`` entry from a ``run_cases`` result (or make arm's out/pil.json)."""
    def rnd(d):
        return {k: (rnd(v) if isinstance(v, dict) else round(v, 2) if isinstance(v, float) else v)
                for k, v in d.items()}
    out = {**r.get("m4_core", {}), "pil_bit_identical": bool(r["ok"]), "pil_cases": len(r["cases"]),
           "pil_ticks": sum(c["exercised"]["ticks"] for c in r["cases"]), "cost": rnd(r["m4_cost"])}
    if "app" in r:
        from host_tools.dev import app_pil
        out["app"] = app_pil.bench_figures(r["app"])
    for k in ("coverage", "compilers", "mutants", "sanitizers", "unit"):
        if k in r:
            out[k] = r[k]
    if "coverage" in out:
        out["coverage"] = {k: v for k, v in out["coverage"].items() if k != "report"}
    if "m3_soft_float" in r:
        m3 = r["m3_soft_float"]
        out["m3_soft_float"] = {"cpu": m3["cpu"], "identical": m3["identical"], "cost": rnd(m3["cost"])}
    return out


def summary(r: dict) -> list[str]:
    lines = []
    for c in r["cases"]:
        cmp = c["compare"]
        e = c["exercised"]
        ok = cmp["identical"] and not c["claim_failures"]
        lines.append(f"{c['case']:36s} {c['law']:6s} {e['ticks']:5d} ticks, {e['active_command_ticks']:5d} ACTIVE "
                     f"commanding, modes {'/'.join(e['modes'])}: "
                     f"{'bit-identical' if cmp['identical'] else str(cmp['differing_rows']) + ' rows differ'}"
                     f"{'' if not c['claim_failures'] else '; CLAIMS FAILED'}: {'ok' if ok else 'FAIL'}")
        for f in cmp["first"]:
            lines.append("    " + f)
        for f in c["claim_failures"]:
            lines.append(f"    {c['case']}: {f}")
    s = r["m4_cost"]["all"]
    if s:
        lines.append(f"M4 ob_core_tick: median {s['median_insn']:.0f}, worst {s['worst_insn']:.0f} instructions "
                     f"= {s['worst_us_168mhz']:.1f} us at 168 MHz (CPI {CPI}) = {s['worst_pct_of_1ms']:.2f} % of 1 ms")
    if "m4_core" in r:
        f = r["m4_core"]
        lines.append(f"M4 core text/data/bss {f['text']}/{f['data']}/{f['bss']} B, tick stack {f['tick_stack_bytes']} B")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="PIL: the C core on a Cortex-M4F under QEMU vs the host build")
    ap.add_argument("logs", nargs="*", metavar="LOG", help="seam.bin or a log directory (claims: ACTIVE only)")
    ap.add_argument("--record", metavar="DIR", help="first record the PIL cases (every law through every mode "
                    "on lab and field, the bench law, every fault-matrix case) into DIR")
    ap.add_argument("--matrix", metavar="NAMES", help="comma-separated fault-matrix cases (default: all)")
    ap.add_argument("--laws", metavar="NAMES", help="comma-separated laws of the tours (default: all)")
    ap.add_argument("--work", metavar="DIR", help="build and output directory (default: a temporary one)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--compilers", action="store_true", help="also gcc and clang at -O0/-O2/-Os, and ASan+UBSan, "
                    "over every trace: bit-identical to the host build")
    ap.add_argument("--reuse", action="store_true", help="keep seam logs recorded before in --record DIR")
    ap.add_argument("--coverage", metavar="REPORT", help="gcov of the host build over every trace, the unit driver "
                    f"and tests/test_ccore.py; the report to REPORT; fails below {COVER_FLOOR['line']:g} % lines / "
                    f"{COVER_FLOOR['branch']:g} % branches of the target code")
    ap.add_argument("--mutants", action="store_true", help="also build each M4-only mutant (MUTANTS) and run it on "
                    "the tours: every one must be caught")
    ap.add_argument("--app", action="store_true", help="also the whole C application (host_tools.dev.app_pil: "
                    "frames and serial bytes in, frames out) on every law's tour and app_pil.APP_MATRIX's cases, "
                    "frame for frame and word for word, with its claims, cost and footprint")
    ap.add_argument("--json", metavar="PATH")
    a = ap.parse_args(argv)
    miss = missing()
    if miss:
        print(f"host_tools.dev.pil: needs {', '.join(miss)}: {APT}", file=sys.stderr)
        return 2
    for tool, want in (("gcovr", a.coverage), ("clang", a.compilers)):
        if want and shutil.which(tool) is None:
            print(f"host_tools.dev.pil: needs {tool}: apt-get install {tool}", file=sys.stderr)
            return 2
    global REUSE
    REUSE = a.reuse
    cases: list[PilCase] = []
    if a.record:
        print(f"PIL: recording the cases into {a.record} ...", flush=True)
        cases = record_all(a.record, tuple(a.laws.split(",")) if a.laws else (),
                           a.matrix.split(",") if a.matrix else None, a.jobs)
    for lp in a.logs:
        from host_tools.bench.replay import seam_path
        law = seamlog.read(seam_path(lp)).header["law"]
        cases.append(PilCase(os.path.basename(os.path.normpath(lp)), law, lp, Claims(active_ticks=1, modes=())))
    if not cases:
        ap.error("give LOG(s) or --record DIR")
    with tempfile.TemporaryDirectory(prefix="obpil-") as tmp:
        work = a.work or tmp
        r = run_cases(cases, work, jobs=a.jobs)
        r["unit"] = unit(os.path.join(work, "unit"))
        r["ok"] &= r["unit"]["identical"]
        if a.app:
            from host_tools.dev import app_pil
            acases = app_pil.app_cases(cases) or cases
            print(f"PIL: the whole application on {len(acases)} cases ...", flush=True)
            r["app"] = app_pil.run_cases(acases, os.path.join(work, "app"), jobs=a.jobs)
            r["ok"] &= r["app"]["ok"]
            if a.mutants:  # the application's M4-only mutants on one tour (what only its frames show)
                r["app"]["mutants"] = app_pil.run_mutants(acases[:1], os.path.join(work, "app_mutants"), a.jobs)
                r["ok"] &= all(m["caught"] for m in r["app"]["mutants"].values())
        traces = [os.path.join(work, "traces", c.name + ".bin") for c in cases]
        if a.compilers:
            tr = dict(zip((c.name for c in cases), traces))
            ref = {c.name: read_rows(os.path.join(work, "host", c.name, "pil_out.bin")) for c in cases}
            r["compilers"] = compilers(tr, ref, os.path.join(work, "cc"), a.jobs)
            r["sanitizers"] = sanitizers(tr, ref, os.path.join(work, "san"), a.jobs)
            tours = [c for c in cases if c.group == "tour"]
            r["m3_soft_float"] = softfloat(tours, tr, ref, os.path.join(work, "m3"), a.jobs)
            r["ok"] &= all(v.get("identical", True) for v in r["compilers"].values()) and \
                r["sanitizers"]["identical"] and r["m3_soft_float"]["identical"]
        if a.coverage:
            cov = coverage(traces, os.path.join(work, "coverage"), extra=[C_TESTS])
            with open(a.coverage, "w") as fh:
                fh.write(cov.pop("report"))
            r["coverage"] = cov
            r["ok"] &= cov["meets_floor"] and cov["c_tests_passed"]
        if a.mutants:
            tours = [c for c in cases if c.group == "tour"] or cases
            r["mutants"] = run_mutants(tours, os.path.join(work, "mutants"), jobs=a.jobs, host_exe=r["host_exe"])
            r["ok"] &= all(m["caught"] for m in r["mutants"].values())
    for ln in summary(r):
        print(ln)
    if "app" in r:
        from host_tools.dev import app_pil
        for ln in app_pil.summary(r["app"]):
            print(ln)
    if "unit" in r:
        print(f"unit driver (edge paths): {r['unit']['words']} result words, expectations met on host and M4, "
              f"{'bit-identical' if r['unit']['identical'] else 'DIFFERENT'}")
    if "coverage" in r:
        cv = r["coverage"]
        print(f"coverage (host, gcov) of the target code: {cv['line_pct']:.1f} % lines, {cv['branch_pct']:.1f} % "
              f"branches (floor {COVER_FLOOR['line']:g} / {COVER_FLOOR['branch']:g}): "
              f"{'ok' if cv['meets_floor'] else 'BELOW THE FLOOR'}; report {a.coverage}")
        for t in cv["c_tests"]:
            print(f"  C tests under coverage ({t['cmd']}): {'passed' if t['rc'] == 0 else 'FAILED'}: {t['summary']}")
    for name, v in r.get("compilers", {}).items():
        print(f"host build {name}: {v.get('skipped') or ('bit-identical on ' + str(v['cases']) + ' traces' if v['identical'] else 'DIFFERENT: ' + '; '.join(v['differing_cases'][:2]))}")
    if "sanitizers" in r:
        v = r["sanitizers"]
        print(f"ASan+UBSan host build: no report on {v['cases']} traces and the unit driver; rows "
              f"{'bit-identical' if v['identical'] else 'DIFFERENT'}")
    if "m3_soft_float" in r:
        v = r["m3_soft_float"]
        w = v["cost"]["all"]
        print(f"{v['cpu']}: {'bit-identical' if v['identical'] else 'DIFFERENT'}; median {w['median_insn']:.0f}, "
              f"worst {w['worst_insn']:.0f} instructions per tick")
    for name, m in list(r.get("mutants", {}).items()) + list(r.get("app", {}).get("mutants", {}).items()):
        print(f"mutant {name}: {'caught' if m['caught'] else 'NOT CAUGHT'} in {len(m['differing_cases'])} cases; "
              f"{m['first'][0] if m['first'] else 'no difference'}")
    if a.json:
        from firmware.files import atomic_write_json
        atomic_write_json(a.json, r)
    app = r.get("app")
    print(f"PIL: {sum(1 for c in r['cases'] if c['compare']['identical'] and not c['claim_failures'])} of "
          f"{len(r['cases'])} cases pass"
          + (f", the whole application {sum(1 for c in app['cases'] if c['identical'] and not c['claim_failures'])}"
             f" of {len(app['cases'])}" if app else "") + f": {'ok' if r['ok'] else 'FAIL'}")
    return 0 if r["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
