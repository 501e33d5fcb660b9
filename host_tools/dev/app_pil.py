"""The whole C application on the Cortex-M4F (QEMU) against the host build, frame for frame (issue 24 item 10,
issue 25 item 1).

    python -m host_tools.dev.app_pil LOGDIR [LOGDIR...] [--json PATH]
    python -m host_tools.dev.app_pil --record DIR [--seconds 3]    # first record lab and field NRCDC runs

``make arm`` runs it through ``host_tools.dev.pil --app`` on the PIL cases' LogDirs (every law's mode tour
on lab and field, a set of fault-matrix cases: ``APP_MATRIX``). A LogDir's received frames and serial reads
(at their recorded ticks) and what its link counters say failed (receive errors, failed sends) go into a
trace (firmware/c/platform/trace/app_trace_main.c documents it) with the header's law, parameters
(binary32), reference and operator nonce seed; the trace runs through ob_loop_tick (the application with
its codecs, E2E, SBG parser, drivers, core and transmit schedule) built twice: for the host and for the
MPS2 AN386 board under ``qemu-system-arm -semihosting -icount`` (firmware/c/pil's start-up and linker
script, newlib's rdimon). Compared bit for bit, per tick: every frame sent (count, identifier, length,
octets; a difference names the message and its signals), every command and telemetry field and the
supervisor/core words of ``pil.EXTRA_FIELDS`` (the ``pil.compare`` naming: case, tick, field), the watchdog
kick. Each case also checks what it claims happened (``pil.Claims`` over the host's words, plus VALVE_CMD
frames with a non-zero enabled setpoint sent in ACTIVE): a trace that commanded nothing fails.

Also the M4 footprint of the application (text/data/bss of the library objects, sizeof(ob_app_t), the
worst-case stack of the ob_loop_tick call tree) and the instructions per ob_loop_tick by law and by mode
(``pil.cost``: SysTick under ``-icount shift=0``, the resolution and CPI stated there).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import re
import shutil
import struct
import subprocess
import sys
import tempfile

import numpy as np

from firmware import seamlog
from firmware.ccore import C_DIR, LAWS
from firmware.params import CONTROLLER_PARAMS
from firmware.reference import KINDS, Reference
from host_tools.dev import pil
from host_tools.dev.build_lib import M4_FLAGS, PLATFORM_DIR, STRICT, library_sources

PIL_DIR = os.path.join(C_DIR, "pil")
TRACE_MAIN = os.path.join(PLATFORM_DIR, "trace", "app_trace_main.c")
APP_LAWS = tuple(x for x in LAWS if x != "excite")  # the bench law's session arms in-process, not by frames
APT = pil.APT
LOOP_OPS = ("note_overrun", "note_lateness")  # the loop's notes: the C application measures lateness itself
RX_BUDGET = 32
PERIOD_US = 1000  # frames a tick reads before the poll stops (hal's budget; replay_whole's rule)
# the fault-matrix cases whose LogDirs also run through the whole application: one or more per class of
# input (sensor frames, IMU bytes, E2E, the operator, the valve, the bus, the loop's timing), from ACTIVE
# and from the other modes
APP_MATRIX = ("stroke_off", "stroke_garbage", "press_a_off", "tip_right_garbage", "imu_off", "imu_crc_burst",
              "imu_byte_loss", "valve_reports_fault", "valve_hard_over", "e2e_repeated_once", "e2e_bad_crc",
              "operator_lost", "operator_corrupt", "can_error_frames", "can_send_fail", "babbling_node",
              "loop_stall_50ms", "loop_late_scattered", "stroke_off_from_standby", "imu_off_from_standby")


def missing() -> list[str]:
    return pil.missing()


def write_trace(path: str, out: str) -> int:
    """The LogDir as an app trace; returns the number of ticks."""
    from hal.logdir import read_can, read_sbg_chunks
    from host_tools.bench.replay_whole import _files
    seam_path, can_path = _files(path)
    log = seamlog.read(seam_path)
    h = log.header
    if h["law"] not in APP_LAWS:
        raise ValueError(f"{path}: law {h['law']!r}: the trace runs the control laws ({', '.join(APP_LAWS)})")
    for kind, v in log.items:
        if kind == "event" and v["op"] not in LOOP_OPS:
            raise ValueError(f"{path}: in-process operator call {v['op']!r}: the trace carries frames only")
    from firmware.params import check
    p = check(dict(h["params"]))
    ref = Reference(p)
    r = h.get("reference") or {"kind": "hold"}
    ref.set(r["kind"], **r.get("args", {}))
    rx: dict[int, list] = {}
    for t, msg in read_can(can_path):
        if msg.is_rx:
            rx.setdefault(t, []).append(msg)
    serial: dict[int, bytes] = {}
    for t, data in read_sbg_chunks(path) or []:
        serial[t] = serial.get(t, b"") + data
    seed = h.get("nonce_seed")
    b = bytearray(struct.pack("<6I", 0x5441424F, 2, LAWS.index(h["law"]), len(CONTROLLER_PARAMS),
                              0 if seed is None else 1, 0 if seed is None else int(seed) & 0xFFFFFFFF))
    b += struct.pack(f"<{len(CONTROLLER_PARAMS)}f", *(p[s.name] for s in CONTROLLER_PARAMS))
    b += struct.pack("<i3fI4f", KINDS[r["kind"]], ref.amp, ref.w, ref.phase, ref.t0_us & 0xFFFFFFFF, ref.offset,
                     ref.f0, ref.f1, ref.dur)
    # what the frame log cannot hold, from the seam's link counters (as boom-bench replay --whole): receive
    # errors beyond the error frames read (and a poll stopped at its budget); the sends of tick k that failed
    # are the next tick's send-failure count less this one's
    i_sf = seamlog.TICK_FIELDS.index("link.send_failures")
    i_ef = seamlog.TICK_FIELDS.index("link.error_frames")
    sf = [t[i_sf] for t in log.ticks]
    send_failed = {t[0]: sf[j + 1] - sf[j] for j, t in enumerate(log.ticks[:-1]) if sf[j + 1] > sf[j]}
    prev_ef = 0
    ticks = 0
    for kind, v in log.items:
        if kind != "tick":
            continue
        now = v[0]
        frames = rx.get(now, [])
        data = serial.get(now, b"")
        budget_hit = 1 if len(frames) >= RX_BUDGET else 0
        recv_err = max(0, v[i_ef] - prev_ef - sum(m.is_error_frame for m in frames) - budget_hit)
        prev_ef = v[i_ef]
        b += struct.pack("<6I", 1, now & 0xFFFFFFFF, len(frames), len(data), recv_err, send_failed.get(now, 0))
        for m in frames:
            fid = m.arbitration_id | (0x80000000 if m.is_extended_id else 0) | (0x20000000 if m.is_error_frame else 0)
            d = bytes(m.data[:8]).ljust(8, b"\0")
            b += struct.pack("<2I", fid, len(m.data)) + d
        b += data + bytes(-len(data) % 4)
        ticks += 1
    b += struct.pack("<I", 0)
    with open(out, "wb") as fh:
        fh.write(b)
    return ticks


def _run(cmd: list[str], cwd: str | None = None) -> None:
    r = subprocess.run(cmd, cwd=cwd, capture_output=True, text=True, timeout=900)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({r.returncode}):\n{r.stdout}\n{r.stderr}")


def _sources(src_dir: str = C_DIR) -> list[str]:
    return [os.path.join(src_dir, "platform", "trace", "app_trace_main.c")] + \
        [os.path.join(src_dir, s) for s in library_sources()]


def _incs(src_dir: str, gen: str) -> list[str]:
    return ["-I", src_dir, "-I", os.path.join(src_dir, "platform"), "-I", gen]


def build_host(work: str, src_dir: str = C_DIR) -> str:
    pil._gen(work)  # pil_fields.h: the output words
    exe = os.path.join(work, "app_host")
    _run([os.environ.get("CC") or "cc", *STRICT, *_incs(src_dir, work), "-o", exe, *_sources(src_dir)])
    return exe


def build_m4(work: str, src_dir: str = C_DIR) -> str:
    pil._gen(work)
    elf = os.path.join(work, "app_m4.elf")
    start = os.path.join(work, "startup_m4.o")  # c-proof's start-up (its vector table is not -Wpedantic C)
    _run(["arm-none-eabi-gcc", *M4_FLAGS, *(f for f in STRICT if f != "-Wpedantic"), "-c",
          os.path.join(src_dir, "pil", "startup_m4.c"), "-o", start])
    _run(["arm-none-eabi-gcc", *M4_FLAGS, *STRICT, "-DOB_PIL_CYCLES", "-specs=rdimon.specs", "-nostartfiles",
          *_incs(src_dir, work), "-T", os.path.join(src_dir, "pil", "mps2_an386.ld"), "-o", elf, start,
          *_sources(src_dir)])
    return elf


@dataclasses.dataclass
class AppOut:
    """One build's output: per tick the frames sent ((id, dlc, octets)), the core words as pil rows (tag 1,
    result 0, cycles, pil.out_fields()), the watchdog kick."""
    now: list[int]
    frames: list[tuple]
    rows: np.ndarray
    kick: list[int]


def read_out(path: str, cycles: bool) -> AppOut:
    with open(path, "rb") as fh:
        d = fh.read()
    n_out = len(pil.out_fields())
    tail = n_out + (2 if cycles else 1)
    now, frames, rows, kick = [], [], [], []
    i = 0
    while i + 8 <= len(d):
        t, n = struct.unpack_from("<2I", d, i)
        i += 8
        fr = []
        for k in range(n):
            fid, dlc, a, b = struct.unpack_from("<4I", d, i + 16 * k)
            fr.append((fid, dlc, struct.pack("<2I", a, b)[:min(dlc, 8)]))
        i += 16 * n
        if i + 4 * tail > len(d):
            break
        w = struct.unpack_from(f"<{tail}I", d, i)
        i += 4 * tail
        now.append(t)
        frames.append(tuple(fr))
        rows.append((1, 0, w[-1] if cycles else 0) + w[:n_out])
        kick.append(w[n_out])
    return AppOut(now, frames, np.asarray(rows, dtype=np.uint32).reshape(-1, 3 + n_out), kick)


def _msg(fid: int) -> str:
    from host_tools.bench.replay_whole import _CODECS
    c = _CODECS.get(fid & 0x1FFFFFFF)
    return f"{c.name} (0x{fid & 0x1FFFFFFF:03x})" if c else f"0x{fid:x}"


def compare_frames(a: AppOut, b: AppOut, case: str, what: str = "M4 vs host", keep: int = 5) -> dict:
    """Every frame of every tick, octet for octet: the first differences named by case, tick, now_us,
    message and signal."""
    from host_tools.bench.replay_whole import _CODECS, _raw
    first: list[str] = []
    bad_ticks = bad_frames = 0
    if len(a.frames) != len(b.frames):
        first.append(f"{case}: {what}: {len(a.frames)} vs {len(b.frames)} ticks of output")
    for k, (fa, fb) in enumerate(zip(a.frames, b.frames)):
        if fa == fb and a.now[k] == b.now[k]:
            continue
        bad_ticks += 1
        if len(fa) != len(fb):
            bad_frames += 1
            if len(first) < keep:
                first.append(f"{case}: {what}: tick {k + 1} (now_us {a.now[k]}): {len(fa)} vs {len(fb)} frames sent "
                             f"({', '.join(_msg(f[0]) for f in fa)} vs {', '.join(_msg(f[0]) for f in fb)})")
            continue
        for j, (x, y) in enumerate(zip(fa, fb)):
            if x == y:
                continue
            bad_frames += 1
            if len(first) >= keep:
                continue
            codec = _CODECS.get(x[0] & 0x1FFFFFFF)
            if x[0] != y[0] or x[1] != y[1] or codec is None:
                sig = "identifier/length" if x[:2] != y[:2] else "octets"
            else:
                sig = ", ".join(f"{n}: {_raw(codec, x[2], n)} vs {_raw(codec, y[2], n)}" for n in codec.names
                                if _raw(codec, x[2], n) != _raw(codec, y[2], n)) or "octets"
            first.append(f"{case}: {what}: tick {k + 1} (now_us {a.now[k]}), frame {j} {_msg(x[0])}: {sig} "
                         f"({x[2].hex()} vs {y[2].hex()})")
    kicks = [k for k, (x, y) in enumerate(zip(a.kick, b.kick)) if x != y]
    if kicks and len(first) < keep:
        first.append(f"{case}: {what}: tick {kicks[0] + 1}: watchdog kick {a.kick[kicks[0]]} vs {b.kick[kicks[0]]}")
    return {"ticks": [len(a.frames), len(b.frames)], "frames": sum(len(f) for f in a.frames),
            "differing_ticks": bad_ticks, "differing_frames": bad_frames, "differing_kicks": len(kicks),
            "first": first, "identical": len(a.frames) == len(b.frames) > 0 and not bad_ticks and not kicks}


def frame_claims(out: AppOut, c: pil.Claims) -> tuple[dict, list[str]]:
    """What the frames show: VALVE_CMD frames sent in ACTIVE with Enable and a non-zero setpoint (the
    schedule sends one every 2 ms: at least a third of the claimed ACTIVE ticks), and the words' claims."""
    from hal import protocol as P
    from host_tools.bench.replay_whole import _raw
    got, bad = pil.check_claims(out.rows, c)
    imode = pil.field_names().index("telemetry.mode")
    vid = P.VALVE_CMD.frame_id
    n = 0
    for k, fr in enumerate(out.frames):
        if out.rows[k, imode] != int(pil.Mode.ACTIVE):
            continue
        n += sum(1 for f in fr if f[0] == vid and _raw(P.VALVE_CMD, f[2], "Enable")
                 and _raw(P.VALVE_CMD, f[2], "SpoolSetpoint") != 0)
    got["active_valve_cmd_frames"] = n
    got["frames_sent"] = sum(len(f) for f in out.frames)
    got["watchdog_kicks"] = int(sum(out.kick))
    need = max(1, c.active_ticks // 3)
    if n < need:
        bad.append(f"{n} VALVE_CMD frames with Enable and a non-zero setpoint sent in ACTIVE, claimed >= {need}")
    if not got["watchdog_kicks"]:
        bad.append("the watchdog was never kicked")
    return got, bad


def m4_figures(work: str, src_dir: str = C_DIR) -> dict:
    """text/data/bss of the application's objects, sizeof(ob_app_t) and the worst stack of ob_loop_tick."""
    objs = []
    os.makedirs(work, exist_ok=True)
    for s in library_sources():
        o = os.path.join(work, os.path.basename(s)[:-2] + ".o")
        _run(["arm-none-eabi-gcc", *M4_FLAGS, *STRICT, "-I", src_dir, "-I", os.path.join(src_dir, "platform"),
              "-fstack-usage", "-fcallgraph-info=su", "-c", os.path.join(src_dir, s), "-o", o])
        objs.append(o)
    r = subprocess.run(["arm-none-eabi-size", "-t", *objs], capture_output=True, text=True, check=True)
    text, data, bss = (int(x) for x in r.stdout.splitlines()[-1].split()[:3])
    worst = pil.stack_worst(objs)

    sz = os.path.join(work, "sizeof.c")
    with open(sz, "w") as fh:
        fh.write('#include "ob_app.h"\nconst unsigned long ob_sizeof_app = sizeof(ob_app_t);\n'
                 'const unsigned long ob_sizeof_core = sizeof(ob_core_t);\n')
    _run(["arm-none-eabi-gcc", *M4_FLAGS, "-std=c99", "-O2", "-I", src_dir, "-S", sz, "-o", sz[:-2] + ".s"])
    with open(sz[:-2] + ".s") as fh:
        asm = fh.read()
    words = {n: int(v) for n, v in re.findall(r"^(ob_sizeof_\w+):\s*\n\s*\.word\s+(\d+)", asm, re.M)}
    return {"text": text, "data": data, "bss": bss, "sizeof_app": words["ob_sizeof_app"],
            "sizeof_core": words["ob_sizeof_core"],
            "tick_stack_bytes": worst("ob_loop_tick"), "app_tick_stack_bytes": worst("ob_app_tick"),
            "load_calibration_stack_bytes": worst("ob_app_load_calibration"),
            "budget": {"flash_bytes": 65536, "ram_bytes": 8192}}


def _qemu(elf: str, cwd: str) -> None:
    _run(["qemu-system-arm", "-machine", "mps2-an386", "-cpu", "cortex-m4", "-nographic", "-monitor", "none",
          "-serial", "none", "-semihosting", "-icount", f"shift={pil.ICOUNT_SHIFT}", "-kernel", elf], cwd=cwd)


def run_cases(cases: list[pil.PilCase], work: str, src_dir: str = C_DIR, jobs: int = 2, figures: bool = True) -> dict:
    """Every case's LogDir through the whole application on the host build and the M4 build: the frames and
    words compared, the claims, the cost (instructions per ob_loop_tick) and the footprint."""
    miss = missing()
    if miss:
        raise RuntimeError(f"the M4 run needs {', '.join(miss)}: {APT}")
    work = os.path.abspath(work)
    os.makedirs(work, exist_ok=True)
    exe, elf = pil._map(lambda f: f(), [lambda: build_host(os.path.join(work, "build_host"), src_dir),
                                        lambda: build_m4(os.path.join(work, "build_m4"), src_dir)], jobs)

    def one(c: pil.PilCase) -> dict:
        h, m = os.path.join(work, "host", c.name), os.path.join(work, "m4", c.name)
        for d in (h, m):
            os.makedirs(d, exist_ok=True)
        ticks = write_trace(c.log, os.path.join(h, "app_in.bin"))
        shutil.copy(os.path.join(h, "app_in.bin"), os.path.join(m, "app_in.bin"))
        _run([exe], cwd=h)
        _qemu(elf, m)
        ho, mo = read_out(os.path.join(h, "app_out.bin"), False), read_out(os.path.join(m, "app_out.bin"), True)
        fr = compare_frames(mo, ho, c.name)
        words = pil.compare(mo.rows, ho.rows, c.name)
        got, bad = frame_claims(ho, c.claims)
        if ticks != len(ho.frames):
            bad.append(f"{ticks} ticks in the trace, {len(ho.frames)} in the host's output")
        return {"case": c.name, "law": c.law, "group": c.group, "frames": fr, "compare": words, "exercised": got,
                "claims": dataclasses.asdict(c.claims), "claim_failures": bad,
                "identical": fr["identical"] and words["identical"], "_m4": mo.rows, "_now": mo.now}

    res = pil._map(one, cases, jobs)
    per = [(c, r.pop("_m4")) for c, r in zip(cases, res)]
    nows = [np.asarray(r.pop("_now"), dtype=np.int64) for r in res]
    ok = bool(res) and all(r["identical"] and not r["claim_failures"] for r in res)
    out = {"ok": ok, "cases": res, "m4_cost": pil.cost(per)}
    out["m4_cost"]["assumption"] = out["m4_cost"]["assumption"].replace("ob_core_tick", "ob_loop_tick")
    # a tick after a stall of the loop (its time more than a period after the last) works off the backlog of
    # frames and IMU bytes that queued meanwhile: its cost is a recovery's, so reported apart
    on_time = []
    worst = (0, "", 0, 0)
    for (c, rows), now in zip(per, nows):
        gap = np.diff(now, prepend=now[:1] - PERIOD_US)
        on_time.append((c, rows[gap <= PERIOD_US]))
        if len(rows):
            k = int(np.argmax(rows[:, 2]))
            if rows[k, 2] > worst[0]:
                worst = (int(rows[k, 2]), c.name, k + 1, int(now[k]))
    out["m4_cost"]["on_schedule"] = pil.cost(on_time)["all"]
    out["m4_cost"]["worst_tick"] = {"case": worst[1], "tick": worst[2], "now_us": worst[3],
                                    "insn": worst[0] * pil.INSN_PER_COUNT}
    if figures:
        out["m4_app"] = m4_figures(os.path.join(work, "build_fig"), src_dir)
    return out


# M4-only changes (``#ifdef __arm__``) in the application around the core that only its frames show: (file,
# the line after which it goes, the code, the words a first difference must name)
APP_MUTANTS = {
    "ctrl_status_saturated_flip": ("ob_hal.c", "            m.tick_count = tm->tick_count & 0xFFu;\n",
                                   "#ifdef __arm__\n            if (tm->tick_count >= 2000u && tm->tick_count < 2100u) "
                                   "{ m.saturated ^= 1u; }\n#endif\n", ("CTRL_STATUS (0x700)", "Saturated:")),
}


def run_mutants(cases: list[pil.PilCase], work: str, jobs: int = 2) -> dict:
    """Each of APP_MUTANTS on ``cases``: caught when a case differs and the first difference names it."""
    out = {}
    for name, (_, _, _, want) in APP_MUTANTS.items():
        d = os.path.join(work, name)
        r = run_cases(cases, d, src_dir=pil.mutate(os.path.join(d, "src"), name, APP_MUTANTS), jobs=jobs,
                      figures=False)
        first = [f for c in r["cases"] for f in c["frames"]["first"] + c["compare"]["first"]]
        out[name] = {"caught": not r["ok"] and any(all(w in f for w in want) for f in first),
                     "differing_cases": [c["case"] for c in r["cases"] if not c["identical"]], "first": first[:3]}
    return out


def app_cases(cases: list[pil.PilCase]) -> list[pil.PilCase]:
    """Of make arm's PIL cases, those the whole application runs: every law's mode tour and APP_MATRIX."""
    from host_tools.sim import faults
    unknown = [n for n in APP_MATRIX if n not in faults.CASES]
    if unknown:
        raise ValueError(f"host_tools/dev/app_pil.py APP_MATRIX: {', '.join(unknown)} not in the fault matrix")
    keep = {f"matrix_{n}" for n in APP_MATRIX}
    return [c for c in cases if (c.group == "tour" and c.name.startswith("tour_")) or c.name in keep]


def summary(r: dict) -> list[str]:
    lines = []
    for c in r["cases"]:
        e = c["exercised"]
        ok = c["identical"] and not c["claim_failures"]
        lines.append(f"app {c['case']:32s} {c['law']:6s} {e['ticks']:5d} ticks, {e['frames_sent']:5d} frames, "
                     f"{e['active_valve_cmd_frames']:5d} ACTIVE valve commands, modes {'/'.join(e['modes'])}: "
                     f"{'frames and words bit-identical' if c['identical'] else 'DIFFERENT'}"
                     f"{'' if not c['claim_failures'] else '; CLAIMS FAILED'}: {'ok' if ok else 'FAIL'}")
        for f in c["frames"]["first"] + c["compare"]["first"]:
            lines.append("    " + f)
        for f in c["claim_failures"]:
            lines.append(f"    {c['case']}: {f}")
    s, o, w = r["m4_cost"]["all"], r["m4_cost"]["on_schedule"], r["m4_cost"]["worst_tick"]
    if s:
        lines.append(f"M4 whole application (ob_loop_tick), ticks on schedule: median {o['median_insn']:.0f}, worst "
                     f"{o['worst_insn']:.0f} instructions = {o['worst_us_168mhz']:.1f} us at 168 MHz (CPI {pil.CPI}) = "
                     f"{o['worst_pct_of_1ms']:.2f} % of 1 ms; every tick: worst {s['worst_insn']:.0f} = "
                     f"{s['worst_pct_of_1ms']:.2f} % ({w['case']} tick {w['tick']}, now_us {w['now_us']})")
    f = r.get("m4_app")
    if f:
        lines.append(f"M4 whole application text/data/bss {f['text']}/{f['data']}/{f['bss']} B, ob_app_t "
                     f"{f['sizeof_app']} B, ob_loop_tick stack {f['tick_stack_bytes']} B, calibration load stack "
                     f"{f['load_calibration_stack_bytes']} B")
    return lines


def bench_figures(r: dict) -> dict:
    """bench.json's ``m4.app`` entry from a ``run_cases`` result."""
    def rnd(d):
        return {k: (rnd(v) if isinstance(v, dict) else round(v, 2) if isinstance(v, float) else v)
                for k, v in d.items()}
    return {**r.get("m4_app", {}), "pil_bit_identical": bool(r["ok"]), "pil_cases": len(r["cases"]),
            "pil_ticks": sum(c["exercised"]["ticks"] for c in r["cases"]), "cost": rnd(r["m4_cost"])}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("logs", nargs="*", metavar="LOGDIR")
    ap.add_argument("--record", metavar="DIR", help="first record lab and field NRCDC runs with the C application")
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--json", metavar="PATH")
    a = ap.parse_args(argv)
    miss = missing()
    if miss:
        print(f"host_tools.dev.app_pil: needs {', '.join(miss)}: {APT}", file=sys.stderr)
        return 2
    if a.record:
        from sim_target import lockstep
        for sc in ("lab", "field"):
            d = os.path.join(a.record, sc)
            lockstep.run(lockstep.RunConfig(sc, "nrcdc", duration_s=a.seconds, core="c", log_dir=d))
            a.logs.append(d)
    if not a.logs:
        ap.error("give LOGDIR(s) or --record DIR")
    cases = []
    for d in a.logs:
        law = seamlog.read(os.path.join(d, "seam.bin")).header["law"]
        cases.append(pil.PilCase(os.path.basename(os.path.normpath(d)), law, d, pil.Claims(active_ticks=1, modes=())))
    with tempfile.TemporaryDirectory(prefix="obapp-") as tmp:
        r = run_cases(cases, tmp)
    for ln in summary(r):
        print(ln)
    if a.json:
        from firmware.files import atomic_write_json
        atomic_write_json(a.json, r)
    return 0 if r["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
