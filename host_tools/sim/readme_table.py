"""The README's results tables, written from measurement rather than by hand.

    python -m host_tools.sim.readme_table [--run] [--lab out/lab.json] [--field out/field.json]
                                          [--heldout out/heldout_field.json ...]

``--run`` runs the two `make sim` comparisons first (seed 1, data sheet, every default controller) and writes
their JSON; otherwise the JSON files `make sim` wrote are read. Each ``--heldout`` is a `boom-sim commission
--heldout --json` document: its per-law median and worst ratio to the strongest fair baseline, on seeds and
excitations the commissioning did not see. Prints Markdown.
"""

from __future__ import annotations

import argparse
import json
import sys

from host_tools.sim import compare as cmp

ORDER = ("nrcdc", "flc", "flci", "rfc", "rfci", "vfpi", "rigid", "passive")


def make_sim_table(docs: dict[str, dict]) -> str:
    cols = [c for c in ORDER if any(c in d["controllers"] for d in docs.values())]
    lines = ["| scenario | " + " | ".join(cols) + " | strongest fair | NRCDC / it |",
             "|---|" + "---|" * (len(cols) + 2)]
    for sc, d in docs.items():
        c = d["controllers"]
        rk = d.get("ranking") or cmp.ranking(c)
        best = rk["best"]
        cells = []
        for n in cols:
            if n not in c:
                cells.append("-")
                continue
            v = f"{c[n]['Me_deg']:.3f}"
            if c[n].get("verdict", "ok") != "ok":
                v += f" ({c[n]['verdict']})"
            cells.append(f"**{v}**" if n == best else v)
        sf = rk["strongest_fair"]
        ratio = rk["ratio_to_strongest_fair"].get("nrcdc")
        lines.append(f"| {sc} (seed {d['seed']}, {d['duration_s']:.0f} s) | " + " | ".join(cells)
                     + f" | {sf or '-'} | {'-' if ratio is None else f'{ratio:.2f}x'} |")
    return "\n".join(lines)


def heldout_rows(docs: list[dict]) -> str:
    """Per machine, excitation and law: the median and worst Me ratio to each run's strongest fair baseline."""
    lines = ["| machine | excitations | seeds | law | median ratio | worst ratio | failed runs | compared |",
             "|---|---|---|---|---|---|---|---|"]
    for d in docs:
        for law, s in d["summary"].items():
            rows = [(", ".join(d["excitations"]), s["median_ratio"], s["worst_ratio"], s["failed_runs"], s["runs"],
                     s.get("compared", "-"))]
            if len(d["excitations"]) > 1:  # each excitation on its own row as well
                for exc, v in s.get("per_excitation", {}).items():
                    cells = [c for c in d["cells"] if c["excitation"] == exc]
                    rows.append((exc, v["median"], v["worst"], sum(c["verdict"][law] != "ok" for c in cells), len(cells),
                                 v.get("compared", "-")))
            for exc, med, worst, failed, runs, compared in rows:
                med_s = "-" if med is None else f"{med:.2f}x"
                worst_s = "-" if worst is None else f"{worst:.2f}x"
                lines.append(f"| {d['plant'] or d['scenario']} | {exc} | {_seed_span(d['seeds'])} | {law} | {med_s} | "
                             f"{worst_s} | {failed}/{runs} | {compared} |")
    return "\n".join(lines)


def _seed_span(seeds: list[int]) -> str:
    s = sorted(seeds)
    return f"{s[0]}-{s[-1]}" if s == list(range(s[0], s[-1] + 1)) else ",".join(map(str, s))


def heldout_seed_table(doc: dict, exc: str | None = None) -> str:
    """Me (deg) per held-out seed and law for one excitation ('!' = the run failed its verdict), with the
    first law's ratio to the strongest fair baseline: the per-seed table of docs/control_quality.md."""
    exc = exc or doc["excitations"][0]
    cells = sorted((c for c in doc["cells"] if c["excitation"] == exc), key=lambda c: c["seed"])
    laws = list(doc["summary"])
    lines = ["| seed | " + " | ".join(str(c["seed"]) for c in cells) + " |", "|---|" + "---|" * len(cells)]
    for law in laws:
        lines.append(f"| {law} | " + " | ".join(f"{c['Me_deg'][law]:.3f}" + ("" if c["verdict"][law] == "ok" else "!")
                                             for c in cells) + " |")
    first = laws[0]
    lines.append(f"| {first} / strongest fair | " + " | ".join(
        "-" if first not in c["ratio"] else f"{c['ratio'][first]:.2f}" for c in cells) + " |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m host_tools.sim.readme_table", description=__doc__.split("\n")[0])
    ap.add_argument("--run", action="store_true", help="run the make sim comparisons first")
    ap.add_argument("--lab", default="out/lab.json")
    ap.add_argument("--field", default="out/field.json")
    ap.add_argument("--heldout", action="append", default=[], metavar="JSON")
    ap.add_argument("--seeds", action="store_true", help="with --heldout only: the per-seed tables, no make sim table")
    ap.add_argument("--heldout-only", action="store_true", help="the held-out rows only (no make sim table)")
    a = ap.parse_args(argv)
    if a.heldout_only:
        print(heldout_rows([json.load(open(p)) for p in a.heldout]))
        return 0
    if a.seeds:
        for p in a.heldout:
            d = json.load(open(p))
            for exc in d["excitations"]:
                print(f"{d['plant'] or d['scenario']}, {exc}:\n")
                print(heldout_seed_table(d, exc))
                print()
        return 0
    docs = {}
    for sc, path in (("lab", a.lab), ("field", a.field)):
        if a.run:
            doc = cmp.compare(sc, progress=False)
            doc.pop("series", None)
            cmp.write_json(doc, path)
        with open(path) as fh:
            docs[sc] = json.load(fh)
    print(make_sim_table(docs))
    if a.heldout:
        print()
        print(heldout_rows([json.load(open(p)) for p in a.heldout]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
