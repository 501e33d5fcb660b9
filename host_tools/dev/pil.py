"""Processor in the loop: the C core cross-built for a Cortex-M4F, run under QEMU, against the host build.

``python -m host_tools.dev.pil LOG [--json PATH]`` (``make arm``): converts a seam log into the PIL trace
(firmware/c/pil/pil_main.c documents the format), builds ``pil_main.c`` + the core twice, for the host
(``cc``) and for the MPS2 AN386 board (``arm-none-eabi-gcc -mcpu=cortex-m4 -mfpu=fpv4-sp-d16
-mfloat-abi=hard``, newlib with semihosting), runs both on the same trace (``qemu-system-arm -machine
mps2-an386 -semihosting``) and compares the commands, modes and fault words bit for bit. It also reports
the M4 core's text/data/bss (the core objects alone), the worst-case stack of the ``ob_core_tick`` call
tree (``-fcallgraph-info=su``) and the SysTick count per tick under ``-icount`` (QEMU's virtual clock
advances 2^shift ns per instruction, so counts convert to instructions).

Needs: ``apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm``; ``missing()`` names
what is absent.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import struct
import subprocess
import sys
import tempfile

from firmware import seamlog
from firmware.ccore import C_DIR, CORE_SOURCES
from firmware.params import CONTROLLER_PARAMS
from firmware.reference import KINDS

PIL_DIR = os.path.join(C_DIR, "pil")
M4_FLAGS = ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard")
STRICT = ("-std=c99", "-O2", "-ffp-contract=off", "-Wall", "-Wextra", "-Wdouble-promotion", "-Wfloat-conversion",
          "-Wconversion", "-Wshadow", "-Werror")
APT = "apt-get install gcc-arm-none-eabi libnewlib-arm-none-eabi qemu-system-arm"
OPS = {"arm": 0, "reset": 1, "disarm": 2, "set_reference": 3, "note_overrun": 4}
ICOUNT_SHIFT = 0  # 1 ns of virtual time per instruction
SYSTICK_HZ = 25e6  # the AN386 CPU clock QEMU models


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


def write_trace(log: seamlog.SeamLog, path: str) -> int:
    """The seam log as a PIL trace; returns the number of ticks. Values go in as binary32 (the seam)."""
    from host_tools.bench.replay import make_core
    h = log.header
    if h["law"] not in ("nrcdc", "flc", "rfc", "vfpi"):
        raise ValueError(f"PIL trace: law {h['law']!r} not supported (the four controllers)")
    laws = ("nrcdc", "flc", "rfc", "vfpi")
    py = make_core(h, "py")  # the validated parameter set, the reference as the core holds it
    b = bytearray(struct.pack("<4I", 0x4C50424F, 1, laws.index(h["law"]), len(CONTROLLER_PARAMS)))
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
            words = [0] * 16
            a = v.get("args") or {}
            if op == "note_overrun":
                words[0] = int(a.get("missed_cycles", 1))
                b += struct.pack("<II", 2, OPS[op]) + struct.pack("<16I", *words)
            elif op == "set_reference":
                from firmware.reference import Reference
                ref = Reference(py.p)
                ref.set(a["kind"], **a.get("args", {}))
                b += struct.pack("<III", 2, OPS[op], KINDS[a["kind"]]) + _f(ref.amp) + _f(ref.w) + _f(ref.phase)
                b += struct.pack("<I", ref.t0_us & 0xFFFFFFFF) + _f(ref.offset) + _f(ref.f0) + _f(ref.f1)
                b += _f(ref.dur) + struct.pack("<7I", *([0] * 7))
            else:
                b += struct.pack("<II", 2, OPS[op]) + struct.pack("<16I", *words)
            continue
        ticks += 1
        b += struct.pack("<II", 1, v[0] & 0xFFFFFFFF)
        i = 1
        for _ in seamlog.SAMPLES:
            b += _f(v[i]) + struct.pack("<III", v[i + 1] & 0xFFFFFFFF, v[i + 2], v[i + 3] & 0xFFFFFFFF)
            i += 4
        b += struct.pack("<10I", *(int(x) & 0xFFFFFFFF for x in v[i:i + 10]))
    b += struct.pack("<I", 0)
    with open(path, "wb") as fh:
        fh.write(b)
    return ticks


def _run(cmd: list[str], cwd: str | None = None, timeout: float = 600.0) -> subprocess.CompletedProcess:
    r = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=timeout)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({r.returncode}):\n{r.stdout}\n{r.stderr}")
    return r


def build_host(out_dir: str) -> str:
    exe = os.path.join(out_dir, "pil_host")
    cc = os.environ.get("CC") or "cc"
    _run([cc, *STRICT, "-o", exe, os.path.join(PIL_DIR, "pil_main.c"),
          *[os.path.join(C_DIR, s) for s in CORE_SOURCES]])
    return exe


def build_m4(out_dir: str) -> str:
    elf = os.path.join(out_dir, "pil_m4.elf")
    _run(["arm-none-eabi-gcc", *M4_FLAGS, *STRICT, "-DOB_PIL_CYCLES", "-specs=rdimon.specs", "-nostartfiles",
          "-T", os.path.join(PIL_DIR, "mps2_an386.ld"), "-o", elf, os.path.join(PIL_DIR, "startup_m4.c"),
          os.path.join(PIL_DIR, "pil_main.c"), *[os.path.join(C_DIR, s) for s in CORE_SOURCES]])
    return elf


def m4_core_figures(out_dir: str) -> dict:
    """text/data/bss of the core objects for the M4 and the worst-case stack of the ob_core_tick tree."""
    objs = []
    for s in CORE_SOURCES:
        o = os.path.join(out_dir, s[:-2] + ".o")
        _run(["arm-none-eabi-gcc", *M4_FLAGS, *STRICT, "-fstack-usage", "-fcallgraph-info=su", "-c",
              os.path.join(C_DIR, s), "-o", o])
        objs.append(o)
    size = _run(["arm-none-eabi-size", "-t", *objs]).stdout.splitlines()[-1].split()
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

    return {"text": int(size[0]), "data": int(size[1]), "bss": int(size[2]),
            "tick_stack_bytes": worst("ob_core_tick"), "set_params_stack_bytes": worst("ob_core_set_params")}


def read_outputs(path: str) -> list[tuple[int, ...]]:
    with open(path, "rb") as fh:
        data = fh.read()
    return [struct.unpack_from("<5I", data, i) for i in range(0, len(data) - len(data) % 20, 20)]


def run(log_path: str, work: str | None = None) -> dict:
    miss = missing()
    if miss:
        raise RuntimeError(f"PIL needs {', '.join(miss)}: {APT}")
    log = seamlog.read(log_path)
    with tempfile.TemporaryDirectory(prefix="obpil-") as tmp:
        work = work or tmp
        os.makedirs(os.path.join(work, "host"), exist_ok=True)
        os.makedirs(os.path.join(work, "m4"), exist_ok=True)
        ticks = write_trace(log, os.path.join(work, "host", "pil_in.bin"))
        shutil.copy(os.path.join(work, "host", "pil_in.bin"), os.path.join(work, "m4", "pil_in.bin"))
        exe = build_host(work)
        elf = build_m4(work)
        _run([exe], cwd=os.path.join(work, "host"))
        _run(["qemu-system-arm", "-machine", "mps2-an386", "-cpu", "cortex-m4", "-nographic", "-monitor", "none",
              "-serial", "none", "-semihosting", "-icount", f"shift={ICOUNT_SHIFT}", "-kernel", elf],
             cwd=os.path.join(work, "m4"))
        host = read_outputs(os.path.join(work, "host", "pil_out.bin"))
        m4 = read_outputs(os.path.join(work, "m4", "pil_out.bin"))
        figs = m4_core_figures(work)
    mism = [i for i, (a, b) in enumerate(zip(host, m4)) if a[:4] != b[:4]]
    counts = sorted(r[4] for r in m4 if r[0] != 0xFFFFFFFF)
    per_count = 1e9 / SYSTICK_HZ / (1 << ICOUNT_SHIFT)  # instructions per SysTick count
    insn = {"median": counts[len(counts) // 2] * per_count, "max": counts[-1] * per_count} if counts else {}
    return {"source": log.source, "law": log.header["law"], "ticks": ticks, "records_host": len(host),
            "records_m4": len(m4), "mismatches": len(mism) + abs(len(host) - len(m4)),
            "first_mismatch": mism[0] if mism else None, "identical": not mism and len(host) == len(m4) > 0,
            "m4_instructions_per_tick": insn, "m4_core": figs}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="PIL: the C core on a Cortex-M4F under QEMU vs the host build")
    ap.add_argument("logs", nargs="*", metavar="LOG", help="seam.bin or a log directory")
    ap.add_argument("--record", metavar="DIR", help="first record lab and field NRCDC runs (lockstep SIL, "
                    "--seconds each) into DIR and use them as the traces")
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--json", metavar="PATH")
    a = ap.parse_args(argv)
    from host_tools.bench.replay import seam_path
    miss = missing()
    if miss:
        print(f"host_tools.dev.pil: needs {', '.join(miss)}: {APT}", file=sys.stderr)
        return 2
    if a.record:
        from sim_target import lockstep
        for sc in ("lab", "field"):
            d = os.path.join(a.record, sc)
            lockstep.run(lockstep.RunConfig(sc, "nrcdc", duration_s=a.seconds, log_dir=d))
            a.logs.append(d)
    if not a.logs:
        ap.error("give LOG(s) or --record DIR")
    results = []
    ok = True
    for lp in a.logs:
        r = run(seam_path(lp))
        results.append(r)
        ok &= r["identical"]
        print(f"{r['source']}: {r['law']}, {r['ticks']} ticks: M4 (QEMU) vs host "
              f"{'bit-identical' if r['identical'] else str(r['mismatches']) + ' mismatches'}; "
              f"M4 core text/data/bss {r['m4_core']['text']}/{r['m4_core']['data']}/{r['m4_core']['bss']} B, "
              f"tick stack {r['m4_core']['tick_stack_bytes']} B, "
              f"~{r['m4_instructions_per_tick'].get('median', 0):.0f} instructions/tick (median)")
    if a.json:
        from firmware.files import atomic_write_json
        atomic_write_json(a.json, results)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
