"""docs/safety.md's detection times per fault class, from the matrix's JSON (never by hand).

Reads ``out/faults_<machine>_<core>.json`` (``make faults-all``, ``host_tools.sim.faults_all``; or
``boom-sim faults --plant M --core C --json out/faults_M_C.json``) and writes, between the markers
``<!-- BEGIN MATRIX ... -->`` and ``<!-- END MATRIX -->``: per machine and core the cases run, judged, passed
and pending (the failing ones named), then per class (device and fault kind of the case table) the designed
reaction and its measured time from the fault becoming detectable, min / median / max over every judged case
of the class on every machine and core that was run.

    python -m host_tools.sim.faults_doc --dir out --write docs/safety.md   # or --check, or print to stdout
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import re
import statistics
import sys

from host_tools.sim.fault_cases import CASES

BEGIN = "<!-- BEGIN MATRIX (python -m host_tools.sim.faults_doc --dir out --write docs/safety.md) -->"
END = "<!-- END MATRIX -->"
_NAME = re.compile(r"faults_(?P<plant>[A-Za-z0-9]+)_(?P<core>py|c)\.json$")


def load(d: str) -> dict[tuple[str, str], list[dict]]:
    out = {}
    for path in glob.glob(os.path.join(d, "faults_*_*.json")):
        m = _NAME.search(os.path.basename(path))
        if m:
            with open(path, encoding="utf-8") as fh:
                out[(m["plant"], m["core"])] = json.load(fh)["cases"]
    order = {p: i for i, p in enumerate(("lab", "field", "field24", "compact15"))}
    return dict(sorted(out.items(), key=lambda kv: (order.get(kv[0][0], 99), kv[0][0], kv[0][1] != "py")))


def _ms(v: float) -> str:
    return f"{v:.0f}"


def block(runs: dict[tuple[str, str], list[dict]]) -> str:
    if not runs:
        return "(no matrix JSON found: run `make faults-all`)"
    lines = ["Generated from the matrix's JSON (`make faults-all`; " + ", ".join(f"{p}/{c}" for p, c in runs)
             + "; a machine with fewer runs than the table's cases ran a subset). Pending cases (a detection not "
             "yet on main, or an open defect named in its reason, docs/safety.md section 6) run and are listed, "
             "never counted.", "",
             "| machine / core | run | judged | passed | pending | failing |", "|---|---:|---:|---:|---:|---|"]
    for (p, c), cases in runs.items():
        judged = [x for x in cases if not x.get("pending")]
        failed = [x["name"] for x in judged if not x["passed"]]
        lines.append(f"| {p} / {c} | {len(cases)} | {len(judged)} | {sum(x['passed'] for x in judged)} | "
                     f"{len(cases) - len(judged)} | {', '.join(failed) or '-'} |")
    classes: dict[tuple[str, str, str], list[float]] = {}
    counts: dict[tuple[str, str, str], list[int]] = {}
    for cases in runs.values():
        for x in cases:
            case = CASES.get(x["name"])
            if case is None or x.get("pending"):
                continue
            key = (case.device, case.fault, case.expect)
            n = counts.setdefault(key, [0, 0])
            n[0] += 1
            n[1] += bool(x["passed"])
            if x["passed"] and x.get("reaction_ms") is not None:
                classes.setdefault(key, []).append(float(x["reaction_ms"]))
    lines += ["", "Detection time per class: from the fault becoming detectable (the case's definition) to the "
              "designed mode, over every passing judged case of the class on every machine and core above "
              "(a budget above 50 ms is the case's own: a test stroke's 1 s, a cross-check's persistence).", "",
              "| device | fault | reaction | runs (passed) | min ms | median ms | max ms |",
              "|---|---|---|---:|---:|---:|---:|"]
    for key in sorted(counts):
        dev, fault, expect = key
        t = classes.get(key)
        stats = (f"{_ms(min(t))} | {_ms(statistics.median(t))} | {_ms(max(t))}" if t else "- | - | -")
        n, ok = counts[key]
        lines.append(f"| {dev} | {fault} | {expect} | {n} ({ok}) | {stats} |")
    return "\n".join(lines)


def render(doc: str, body: str) -> str:
    from firmware.files import marked_span
    try:
        i, j = marked_span(doc, BEGIN, END)
    except ValueError as e:
        raise SystemExit(f"faults_doc: {e}") from None
    return doc[:i] + "\n" + body + "\n" + doc[j:]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m host_tools.sim.faults_doc", description=__doc__.split("\n")[0])
    ap.add_argument("--dir", default="out")
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--write", metavar="MD")
    g.add_argument("--check", metavar="MD")
    a = ap.parse_args(argv)
    body = block(load(a.dir))
    if not (a.write or a.check):
        print(body)
        return 0
    path = a.write or a.check
    with open(path, encoding="utf-8") as fh:
        doc = fh.read()
    new = render(doc, body)
    if a.check:
        if new != doc:
            print(f"faults_doc: {path} is stale: python -m host_tools.sim.faults_doc --dir {a.dir} --write {path}")
            return 1
        return 0
    from firmware.files import atomic_write_text
    atomic_write_text(path, new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
