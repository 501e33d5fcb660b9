"""Rank the suite's tests by CPU time: ``OPENBOOM_CPU_DURATIONS=FILE make test`` (tests/conftest.py writes
one JSON line per test), then ``python -m host_tools.dev.cpu_durations FILE [--top N]``: the top tests, the
total per module and per xdist worker, and the whole suite's CPU (what a 2-core box must run in the budget)."""

from __future__ import annotations

import argparse
import json
from collections import defaultdict


def load(path: str) -> list[dict]:
    with open(path, encoding="utf-8") as fh:
        return [json.loads(line) for line in fh if line.strip()]


def report(rows: list[dict], top: int = 20) -> str:
    cost = [(r["cpu_s"] + r["children_cpu_s"], r) for r in rows]
    cost.sort(key=lambda c: -c[0])
    out = [f"{'cpu s':>8} {'wall s':>8}  test"]
    out += [f"{c:8.2f} {r['wall_s']:8.2f}  {r['test']}" for c, r in cost[:top]]
    mods: dict[str, float] = defaultdict(float)
    workers: dict[str, float] = defaultdict(float)
    for c, r in cost:
        mods[r["test"].split("::")[0]] += c
        workers[r.get("worker") or "-"] += c
    out.append("\nper module:")
    out += [f"{v:8.1f}  {k}" for k, v in sorted(mods.items(), key=lambda kv: -kv[1])[:top]]
    out.append("\nper worker: " + ", ".join(f"{k} {v:.1f} s" for k, v in sorted(workers.items())))
    out.append(f"total: {sum(c for c, _ in cost):.1f} CPU s over {len(cost)} tests")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m host_tools.dev.cpu_durations", description=__doc__)
    ap.add_argument("file")
    ap.add_argument("--top", type=int, default=20)
    args = ap.parse_args(argv)
    print(report(load(args.file), args.top))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
