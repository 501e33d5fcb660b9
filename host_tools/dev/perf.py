"""`make bench`: the performance figures of the product, into bench.json (written atomically).

    python -m host_tools.dev.perf --json bench.json [--sil-seconds 20] [--strict]

Keys (design.md, "Command-line contracts"):

- ``tick_us``: {LAW: {median, p99, max}}: ``Core.tick`` alone (host_tools.dev.perf_core.measure_tick);
- ``tick_alloc_bytes``: {LAW: N}: tracemalloc peak per tick, median (measure_tick_alloc);
- ``hal_poll_us``: the drivers' work per tick at the DBC rate plan, transport excluded (bench_hal);
- ``plant_realtime_factor``: simulated / wall seconds for the plant alone (field set, RK4 sub-steps);
- ``sil_realtime_factor``: the lockstep lab run with NRCDC (plant, sensor models, emulators, python-can
  virtual bus, pty, the real drivers and the core), simulated / wall seconds including rig set-up, best
  of two runs; ``sil_cpu_realtime_factor`` is the same per CPU second of this process;
- the C core (firmware/c, issue 14): ``c_tick_us`` {LAW: {median, p99, max}} (``ob_core_tick`` timed in a
  C loop), ``c_binding_tick_us`` (``CCore.tick`` through ctypes), ``sil_realtime_factor_c`` (the lockstep
  run with ``--core c``), ``m4`` (Cortex-M4F build: core text/data/bss bytes, worst-case stack of the
  tick call tree; ``m4.cost``: QEMU instructions per ``ob_core_tick`` over every law's mode tour, median and
  worst ``by_law``, ``by_mode``, ``by_law_mode``, with the cycles and the share of 1 ms at 168 MHz under the
  stated CPI (``host_tools.dev.pil.cost``); ``m4.make_arm``: the same from make arm's out/pil.json over
  every case, with its coverage, compilers, sanitizers, mutants and the FPU-less M3 figures; ``m4.app``: the
  whole C application (host_tools.dev.app_pil) on the same tours: text/data/bss, sizeof(ob_app_t), the
  worst stack of ob_loop_tick, instructions per ob_loop_tick by law and mode, frame-for-frame identity; skipped
  without gcc-arm-none-eabi / qemu-system-arm).
- ``campaign`` (issue 27): a 16-cell ``boom-sim campaign`` on 1 and 2 local workers: ``wall_s_N``,
  ``cell_s_N`` (the cells' own time), ``overhead_per_cell_ms_N``, ``two_to_one``, ``tables_equal``.

Plus ``targets`` and ``missed`` (the names of figures outside their target) and ``host``. The figures
are from a shared machine: they vary with its load; ``--strict`` turns a missed target into exit 1.
Progress goes to stderr, the summary table to stdout.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

from firmware.laws import LAW_NAMES
from hal.logdir import write_json_atomic

# (key path, bound, "<=" or ">=")
TARGETS = {
    "tick_us.nrcdc.median": (30.0, "<="),
    "tick_us.nrcdc.p99": (60.0, "<="),
    "hal_poll_us": (20.0, "<="),
    "plant_realtime_factor": (20.0, ">="),
    "sil_realtime_factor": (5.0, ">="),
    "c_tick_us.nrcdc.median": (2.0, "<="),
    "m4.cost.all.worst_pct_of_1ms": (5.0, "<="),  # issue 25: the core's worst M4 tick (aim 2 %)
    # issue 24: the whole application's worst tick on schedule (aim 5 %); a tick after a stall is apart
    "m4.app.cost.on_schedule.worst_pct_of_1ms": (10.0, "<="),
    "campaign.two_to_one": (0.6, "<="),  # issue 27: two local workers take <= 0.6x one's time
}


def _log(msg: str) -> None:
    print(f"bench: {msg}", file=sys.stderr, flush=True)


def _get(doc: dict, path: str):
    for part in path.split("."):
        doc = doc[part]
    return doc


def measure_sil_realtime_factor(seconds: float = 20.0, scenario: str = "lab", controller: str = "nrcdc",
                                seed: int = 1, repeats: int = 2, core: str = "py") -> tuple[float, float]:
    """(wall, cpu) simulated seconds per second of one lockstep run, rig set-up included; best of repeats.

    Wall is the contract figure; CPU (this process's time) shows what the code costs when the shared
    machine's other load takes the cores away (the pty hand-over runs in a kernel worker, not counted).
    """
    from sim_target import lockstep

    best_wall = best_cpu = 0.0
    for _ in range(max(1, repeats)):
        t0, c0 = time.perf_counter(), time.process_time()
        lockstep.run(lockstep.RunConfig(scenario, controller, seed=seed, duration_s=seconds, core=core))
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        best_wall = max(best_wall, seconds / wall)
        best_cpu = max(best_cpu, seconds / cpu)
    return best_wall, best_cpu


CAMPAIGN_SPEC = """kind = "compare"
name = "bench"
[fixed]
scenario = "lab"
duration_s = 2.0
[axes]
law = ["nrcdc", "flc", "rfc", "vfpi"]
seed = [1, 2, 3, 4]
[run]
batch = 4
"""


def measure_campaign(workers: tuple[int, ...] = (1, 2)) -> dict:
    """``boom-sim campaign`` on a 16-cell spec of 2 s lab runs, once per LocalCluster size: the wall time
    (cluster start included), the cells' own time, and the runner's overhead per cell (wall minus the
    cells' time over the workers, per cell) with one worker. The tables must be equal."""
    import shutil
    import tempfile

    from host_tools.sim import campaign as C
    tmp = tempfile.mkdtemp(prefix="bench-campaign-")
    try:
        spec_path = os.path.join(tmp, "bench.toml")
        with open(spec_path, "w", encoding="utf-8") as fh:
            fh.write(CAMPAIGN_SPEC)
        spec = C.load_spec(spec_path)
        out: dict = {"cells": len(spec.cells())}
        tables = []
        for n in workers:
            d = os.path.join(tmp, f"w{n}")
            t0 = time.monotonic()
            C.run(spec, d, workers=n, progress=False)
            wall = time.monotonic() - t0
            rows = C.load_table(d).to_pylist()
            cell_s = sum(r["wall_s"] for r in rows)
            out[f"wall_s_{n}"] = round(wall, 2)
            out[f"cell_s_{n}"] = round(cell_s, 2)
            out[f"overhead_per_cell_ms_{n}"] = round(1000 * (wall - cell_s / n) / len(rows), 1)
            tables.append([{k: v for k, v in r.items() if k not in C.WALL_CLOCK} for r in rows])
        if len(workers) >= 2:
            out["two_to_one"] = round(out[f"wall_s_{workers[1]}"] / out[f"wall_s_{workers[0]}"], 3)
            out["tables_equal"] = all(t == tables[0] for t in tables)
        return out
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def run(sil_seconds: float = 20.0, laws=LAW_NAMES, campaign: bool = True) -> dict:
    from host_tools.dev.perf_core import measure_tick, measure_tick_alloc
    from host_tools.dev.perf_hal import measure_hal_poll_us
    from sim_target.plant import measure_realtime_factor

    doc: dict = {"tick_us": {}, "tick_alloc_bytes": {}}
    for law in laws:
        _log(f"core tick {law} ...")
        t = measure_tick(law)
        doc["tick_us"][law] = {k: round(v, 3) for k, v in t.items()}
        doc["tick_alloc_bytes"][law] = measure_tick_alloc(law)
    _log("hal poll ...")
    doc["hal_poll_us"] = round(measure_hal_poll_us(), 3)
    _log("plant alone (field, 60 s simulated) ...")
    doc["plant_realtime_factor"] = round(measure_realtime_factor(), 2)
    _log(f"lockstep SIL (lab, nrcdc, {sil_seconds:g} s simulated) ...")
    wall, cpu = measure_sil_realtime_factor(sil_seconds)
    doc["sil_realtime_factor"] = round(wall, 2)
    doc["sil_cpu_realtime_factor"] = round(cpu, 2)
    c_core(doc, sil_seconds, laws)
    if campaign:
        _log("campaign throughput (16 cells, 1 then 2 local workers) ...")
        doc["campaign"] = measure_campaign()
    doc["targets"] = {k: f"{op} {bound:g}" for k, (bound, op) in TARGETS.items()}
    missed = []
    for k, (bound, op) in TARGETS.items():
        try:
            v = _get(doc, k)
        except KeyError:  # a figure not measured this time (--no-campaign, no cross tools)
            continue
        if not (v <= bound if op == "<=" else v >= bound):
            missed.append(k)
    doc["missed"] = missed
    doc["host"] = {"python": platform.python_version(), "machine": platform.machine(),
                   "cpus": os.cpu_count(), "loadavg_1m": round(os.getloadavg()[0], 2),
                   "sil_seconds": sil_seconds}
    return doc


def c_core(doc: dict, sil_seconds: float, laws) -> None:
    """The C core's figures (issue 14) into doc."""
    import tempfile

    from host_tools.dev import perf_ccore as bench_ccore
    from host_tools.dev import pil
    doc["c_tick_us"] = {}
    doc["c_binding_tick_us"] = {}
    for law in laws:
        _log(f"C core tick {law} ...")
        doc["c_tick_us"][law] = {k: round(v, 3) for k, v in bench_ccore.measure_c_tick(law).items()}
        doc["c_binding_tick_us"][law] = {k: round(v, 3) for k, v in bench_ccore.measure_binding_tick(law).items()}
    _log(f"lockstep SIL with the C core (lab, nrcdc, {sil_seconds:g} s simulated) ...")
    wall, cpu = measure_sil_realtime_factor(sil_seconds, core="c")
    doc["sil_realtime_factor_c"] = round(wall, 2)
    doc["sil_cpu_realtime_factor_c"] = round(cpu, 2)
    miss = pil.missing()
    if miss:
        doc["m4"] = {"skipped": f"needs {', '.join(miss)}: {pil.APT}"}
        return
    _log("Cortex-M4F build and every law's mode tour (lab) under QEMU ...")
    with tempfile.TemporaryDirectory(prefix="obbench-") as tmp:
        cases = [pil.record_tour(os.path.join(tmp, law), law) for law in laws]
        r = pil.run_cases(cases, os.path.join(tmp, "pil"))
        _log("the whole C application on the same tours under QEMU ...")
        from host_tools.dev import app_pil
        app = app_pil.run_cases(cases, os.path.join(tmp, "app"))
    doc["m4"] = pil.bench_figures(r)
    doc["m4"]["app"] = app_pil.bench_figures(app)
    full = os.path.join("out", "pil.json")  # make arm's full record: every case, coverage, compilers
    if os.path.exists(full):
        import json
        with open(full) as fh:
            doc["m4"]["make_arm"] = pil.bench_figures(json.load(fh))


def summary(doc: dict) -> str:
    lines = ["law     tick median   p99      max      alloc/tick"]
    for law, t in doc["tick_us"].items():
        lines.append(f"{law:7s} {t['median']:8.2f} us {t['p99']:6.2f} us {t['max']:8.1f} us "
                     f"{doc['tick_alloc_bytes'][law]:6d} B")
    lines.append(f"hal poll per tick     {doc['hal_poll_us']:.2f} us")
    lines.append(f"plant realtime factor {doc['plant_realtime_factor']:.1f}x")
    lines.append(f"SIL realtime factor   {doc['sil_realtime_factor']:.1f}x wall, {doc['sil_cpu_realtime_factor']:.1f}x "
                 f"CPU  (lockstep lab, nrcdc; load {doc['host']['loadavg_1m']})")
    for law, t in doc.get("c_tick_us", {}).items():
        b = doc["c_binding_tick_us"][law]
        lines.append(f"C core {law:6s} tick median {t['median']:.3f} us (p99 {t['p99']:.3f}); through ctypes "
                     f"{b['median']:.2f} us")
    if "sil_realtime_factor_c" in doc:
        lines.append(f"SIL realtime factor, C core {doc['sil_realtime_factor_c']:.1f}x wall")
    cp = doc.get("campaign")
    if cp:
        lines.append(f"campaign {cp['cells']} cells: {cp['wall_s_1']:.1f} s on 1 worker, {cp['wall_s_2']:.1f} s on 2 "
                     f"({cp['two_to_one']:.2f}x); runner overhead {cp['overhead_per_cell_ms_1']:.0f} ms/cell; "
                     f"tables equal: {cp['tables_equal']}")
    m4 = doc.get("m4", {})
    if "text" in m4:
        w = m4["cost"]["all"]
        lines.append(f"Cortex-M4F core: text {m4['text']} B, data {m4['data']} B, bss {m4['bss']} B, tick stack "
                     f"{m4['tick_stack_bytes']} B, median {w['median_insn']:.0f} / worst {w['worst_insn']:.0f} "
                     f"instructions/tick (QEMU) = {w['worst_pct_of_1ms']:.2f} % of 1 ms at 168 MHz, "
                     f"PIL bit-identical: {m4['pil_bit_identical']}")
        a = m4.get("app")
        if a:
            w = a["cost"]["on_schedule"]
            lines.append(f"Cortex-M4F whole application: text {a['text']} B, data {a['data']} B, bss {a['bss']} B, "
                         f"ob_app_t {a['sizeof_app']} B, tick stack {a['tick_stack_bytes']} B, median "
                         f"{w['median_insn']:.0f} / worst {w['worst_insn']:.0f} instructions/tick = "
                         f"{w['worst_pct_of_1ms']:.2f} % of 1 ms, frames bit-identical: {a['pil_bit_identical']}")
    elif m4:
        lines.append(f"Cortex-M4F: {m4['skipped']}")
    miss = doc.get("missed") or []
    lines.append("all targets met" if not miss else "MISSED: " + ", ".join(
        f"{k} = {_get(doc, k)} (target {doc['targets'][k]})" for k in miss))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m host_tools.dev.perf", description=__doc__.split("\n")[0])
    p.add_argument("--json", metavar="PATH", default="bench.json")
    p.add_argument("--sil-seconds", type=float, default=20.0, help="simulated seconds of the lockstep run")
    p.add_argument("--laws", default=",".join(LAW_NAMES), help="comma-separated laws to time")
    p.add_argument("--strict", action="store_true", help="exit 1 when a figure misses its target")
    p.add_argument("--no-campaign", action="store_true", help="skip the campaign throughput (about 2 min)")
    args = p.parse_args(argv)
    laws = [w.strip() for w in args.laws.split(",") if w.strip()]
    bad = [w for w in laws if w not in LAW_NAMES]
    if bad or "nrcdc" not in laws:
        p.error(f"--laws must name known laws including nrcdc; known: {','.join(LAW_NAMES)}")
    if not args.sil_seconds > 0:
        p.error("--sil-seconds must be positive")
    doc = run(args.sil_seconds, laws, campaign=not args.no_campaign)
    write_json_atomic(args.json, doc)
    print(summary(doc))
    print(f"wrote {args.json}")
    return 1 if (args.strict and doc["missed"]) else 0


if __name__ == "__main__":
    sys.exit(main())
