"""`make faults-all`: the whole fault matrix on every shipped machine with both cores, as one pool.

Every (machine, core, case) is one job of one flat list on the campaign runner's pool
(``host_tools.sim.campaign.dask_unordered``: a LocalCluster of ``--jobs`` processes), longest first, so the
workers never wait at the tail of one machine's matrix while the next could start. Nothing is skipped: each
machine and core gets the whole matrix, judged by ``host_tools.sim.faults.run_case`` as ``boom-sim faults``
judges it. Per machine and core it writes ``out/faults_<machine>_<core>.json`` (the ``boom-sim faults --json``
record, plus ``cpu_s`` per case) and ``.txt`` (its table), and ``out/faults_all.json``: the summary (cases
run, judged, passed, pending, failing names, CPU and wall seconds) that ``host_tools.sim.faults_doc`` puts
into docs/safety.md. Exit 1 when any judged case fails.

    python -m host_tools.sim.faults_all --plants lab,field,field24,compact15 --cores py,c --out out --jobs 2
"""

from __future__ import annotations

import argparse
import os
import sys
import time

from host_tools.sim import faults as F

PLANTS = ("lab", "field", "field24", "compact15")
CORES = ("py", "c")


def cost_s(name: str) -> float:
    """A case's simulated seconds, roughly (longest first keeps the pool's tail short)."""
    c = F.CASES[name]
    d = c.duration_s or (F.RESET_DURATION_S if c.reset else F.DURATION_S)
    blocked = c.expect in ("SAFE", "STANDBY", "BLOCKED") or c.start == "SAFE"
    return d + (F.POST_SAFE_S if blocked else 0.0) + (2.0 if c.realtime else 0.0)


def _job(arg: tuple) -> dict:
    t = time.process_time()
    r = F._worker(arg)
    r["cpu_s"] = round(time.process_time() - t, 3)
    return r


def run_grid(plants, cores, names=None, jobs: int = 2, progress=None) -> dict[tuple[str, str], list[dict]]:
    """Every case of ``names`` (default: the whole matrix) on each machine and core; returns the records by
    (machine, core) in the matrix's order."""
    from host_tools.sim.campaign import dask_unordered
    names = list(names or F.CASES)
    items = [(n, c, p, None, None) for p in plants for c in cores for n in names]
    items.sort(key=lambda it: -cost_s(it[0]))
    got: dict[tuple[str, str, str], dict] = {}
    if jobs <= 1:
        stream = ((i, _job(it)) for i, it in enumerate(items))
    else:
        stream = dask_unordered(_job, items, workers=jobs)
    for k, (i, r) in enumerate(stream, 1):
        n, c, p = items[i][:3]
        got[(p, c, n)] = r
        if progress:
            progress(k, len(items), p, c, r)
    return {(p, c): [got[(p, c, n)] for n in names] for p in plants for c in cores}


def summary(cases: list[dict]) -> dict:
    judged = [c for c in cases if not c.get("pending")]
    pending = [c for c in cases if c.get("pending")]
    return {"run": len(cases), "judged": len(judged), "passed": sum(bool(c["passed"]) for c in judged),
            "pending": len(pending), "pending_passing": sum(bool(c["passed"]) for c in pending),
            "failed": [c["name"] for c in judged if not c["passed"]],
            "pending_names": [c["name"] for c in pending],
            "cpu_s": round(sum(c.get("cpu_s", 0.0) for c in cases), 1)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m host_tools.sim.faults_all", description=__doc__.split("\n")[0])
    ap.add_argument("--plants", default=",".join(PLANTS))
    ap.add_argument("--cores", default=",".join(CORES))
    ap.add_argument("--only", default="", help="comma-separated case names (default: the whole matrix)")
    ap.add_argument("--out", default="out")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("-q", "--quiet", action="store_true")
    a = ap.parse_args(argv)
    plants = [p for p in a.plants.split(",") if p]
    cores = [c for c in a.cores.split(",") if c]
    names = [n for n in a.only.split(",") if n] or None
    bad = [n for n in names or () if n not in F.CASES]
    if bad:
        print(f"faults_all: unknown case(s) {', '.join(bad)}", file=sys.stderr)
        return 2
    os.makedirs(a.out, exist_ok=True)
    t0 = time.monotonic()

    def progress(k, total, p, c, r):
        if not a.quiet:
            print(f"[{k:>4}/{total}] {p:<9} {c:<2} {r['name']:<40} {'pass' if r['passed'] else 'FAIL'}"
                  f"{' (pending)' if r.get('pending') else ''} {r.get('cpu_s', 0):.1f} s cpu "
                  f"({time.monotonic() - t0:.0f} s)", file=sys.stderr, flush=True)

    grid = run_grid(plants, cores, names, a.jobs, progress)
    wall = time.monotonic() - t0
    from hal.cliutil import emit_json
    from host_tools import verdict
    keys = ("name", "passed", "mode", "reaction_ms", "detail", "pending", "pending_reason", "cpu_s", "device",
            "fault", "expect", "start")
    rc = 0
    doc = {"wall_s": round(wall, 1), "jobs": a.jobs, "machines": {}}
    for (p, c), cases in grid.items():
        s = summary(cases)
        doc["machines"][f"{p}/{c}"] = s
        rc |= bool(s["failed"])
        emit_json({"cases": [{k: r[k] for k in keys if k in r} for r in cases],
                   "verdict": verdict.faults_verdict(cases)}, os.path.join(a.out, f"faults_{p}_{c}.json"))
        lines = [F.table(cases)] + [f"{'PENDING' if r.get('pending') else 'FAIL'} {r['name']}: {r['detail']}"
                                    for r in cases if not r["passed"]]
        with open(os.path.join(a.out, f"faults_{p}_{c}.txt"), "w", encoding="utf-8") as fh:
            fh.write("\n".join(lines) + "\n")
        print(f"faults {p} {c}: {s['run']} run, {s['judged']} judged, {s['passed']} passed, {s['pending']} pending"
              f" ({s['pending_passing']} of them pass), {s['cpu_s']:.0f} s cpu"
              + (f"; FAILED: {', '.join(s['failed'])}" if s["failed"] else ""))
    cpu = sum(m["cpu_s"] for m in doc["machines"].values())
    doc["cpu_s"] = round(cpu, 1)
    emit_json(doc, os.path.join(a.out, "faults_all.json"))
    print(f"faults-all: {len(grid)} matrices, {sum(m['run'] for m in doc['machines'].values())} runs in "
          f"{wall / 60:.1f} min wall on {a.jobs} workers ({cpu / 60:.1f} min cpu)")
    return 1 if rc else 0


if __name__ == "__main__":
    sys.exit(main())
