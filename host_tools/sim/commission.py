"""`boom-sim commission --plant P --law L`: one commissioning rule for every law, and the held-out evaluation.

The rule (docs/control_quality.md "Commissioning"), the same for every law and the same budget:

- what it tunes: two gains per law (``GAINS``): the pressure-loop gain k3 and each law's second knob (NRCDC the
  D2 observer's bound ftdo_l2, FLC/RFC k1, FLC-i/RFC-i the integral corner int_wi_rad_s, VFPI kp and ki); NRCDC
  gets no other tuning.
- what it runs on: the commissioning seeds ``COMMISSION_SEEDS`` (disjoint from the held-out seeds
  ``HELD_OUT_SEEDS``) and the commissioning excitations (``COMMISSION_EXCITATIONS``: the machine's seeded
  terrains only; the chirp, turns, trains, ISO courses, bench and paddy-paper are never seen), at
  ``--param-error 0.3`` about the data sheet (what a user has before identify).
- the objective (smaller is better), per run: Me in deg + 0.05 deg per % of the time saturated + 1 deg if the run
  fails the quality verdict (limit cycle, oscillation, SAFE) or never goes ACTIVE (the interlock refused the
  gains); J = the mean over the runs.
- the search: coordinate search from the machine's gains, multiplicative steps (x2, /2, then x sqrt 2, ...), each
  candidate one evaluation of every commissioning run, ``--budget`` evaluations in all (default 9).

It writes the calibration (``--out``, firmware.calibration's format: the data sheet with the commissioned gains)
and prints the gains. ``heldout(...)`` then runs every law with its commissioned gains on held-out seeds and
excitations and reports, per law, the median and the worst ratio of Me to the strongest fair baseline of each
run (the fair baseline with the smallest Me among those whose verdict is ok).
"""

from __future__ import annotations

import json
import math
import statistics
import sys
import time
from collections.abc import Sequence

from firmware import calibration
from host_tools.sim import compare as cmp
from sim_target import lockstep as L
from sim_target.params import load_plant

COMMISSION_SEEDS = (1001, 1002)
HELD_OUT_SEEDS = tuple(range(1, 21))
COMMISSION_EXCITATIONS = {"field": ("field", "smooth"), "lab": ("lab",)}
HELD_OUT_EXCITATIONS = {"field": ("field", "paddy-paper", "chirp", "turn", "iso-rough-16", "ruts", "bench"),
                        "lab": ("lab",)}
GAINS: dict[str, tuple[str, ...]] = {
    "nrcdc": ("k3", "ftdo_l2"),
    "flc": ("k3", "k1"),
    "rfc": ("k3", "k1"),
    "flci": ("k3", "int_wi_rad_s"),
    "rfci": ("k3", "int_wi_rad_s"),
    "vfpi": ("vfpi_kp", "vfpi_ki"),
}
PARAM_ERROR = 0.3
SAT_PENALTY_DEG_PER_PCT = 0.05
FAIL_PENALTY_DEG = 1.0
DEFAULT_BUDGET = 9
DEFAULT_DURATION_S = 20.0


def run_cost(m: dict) -> float:
    """The objective's term of one run (module doc)."""
    active = m["modes"].get("ACTIVE", 0) + m["modes"].get("DEGRADED", 0)
    failed = m.get("verdict", "ok") != "ok" or active == 0
    me = m["Me_deg"] if math.isfinite(m["Me_deg"]) else 90.0
    return me + SAT_PENALTY_DEG_PER_PCT * m["sat_pct"] + (FAIL_PENALTY_DEG if failed else 0.0)


def _runs(scenario: str, law: str, gains: dict, seeds: Sequence[int], excitations: Sequence[str],
          duration_s: float, plant: str | None, jobs: int) -> list[dict]:
    cells = [(seed, exc) for seed in seeds for exc in excitations]
    out = []
    for seed, exc in cells:
        doc = cmp.compare(scenario, (law,), duration_s, seed=seed, param_error=PARAM_ERROR, jobs=1, progress=False,
                          plant=plant, excitation=None if exc == scenario else exc, gains={law: gains})
        out.append({**doc["controllers"][law], "seed": seed, "excitation": exc})
    del jobs
    return out


def machine_gains(scenario: str, law: str, plant: str | None) -> dict[str, float]:
    """The gains a law starts from on this machine (its plant file's [controller] and law tables)."""
    from firmware.params import defaults
    ps = load_plant(plant or cmp.SCENARIOS[scenario].plant)
    base = {**defaults(), **L.controller_params(ps, L.RunConfig(scenario, law))}
    return {k: float(base[k]) for k in GAINS[law]}


def commission(scenario: str, law: str, plant: str | None = None, budget: int = DEFAULT_BUDGET,
               seeds: Sequence[int] = COMMISSION_SEEDS, excitations: Sequence[str] | None = None,
               duration_s: float = DEFAULT_DURATION_S, log=None) -> dict:
    """The rule of the module doc: returns {gains, J, start, evaluations: [(gains, J)], ...}."""
    if law not in GAINS:
        raise ValueError(f"unknown law {law!r}; commission one of {', '.join(GAINS)}")
    if budget < 1:
        raise ValueError(f"--budget {budget} must be at least 1 evaluation")
    bad = set(seeds) & set(HELD_OUT_SEEDS)
    if bad:
        raise ValueError(f"commissioning seeds {sorted(bad)} are held-out seeds: use seeds outside "
                         f"{HELD_OUT_SEEDS[0]}-{HELD_OUT_SEEDS[-1]}")
    excitations = tuple(excitations or COMMISSION_EXCITATIONS[scenario])
    cache: dict[tuple, float] = {}
    history: list[tuple[dict, float]] = []
    details: list[list[dict]] = []

    def evaluate(g: dict) -> float:
        key = tuple(round(g[k], 9) for k in GAINS[law])
        if key not in cache:
            runs = _runs(scenario, law, g, seeds, excitations, duration_s, plant, 1)
            cache[key] = statistics.fmean(run_cost(m) for m in runs)
            history.append((dict(g), cache[key]))
            details.append([{k: m[k] for k in ("seed", "excitation", "Me_deg", "sat_pct", "verdict", "osc_hz")}
                            for m in runs])
            if log:
                log(f"  {law} eval {len(history)}/{budget}: " + ", ".join(f"{k}={v:.4g}" for k, v in g.items())
                    + f"  J={cache[key]:.4f}")
        return cache[key]

    start = machine_gains(scenario, law, plant)
    best, jbest = dict(start), evaluate(start)
    step = 2.0
    while len(history) < budget:
        improved = False
        for k in GAINS[law]:
            for f in (step, 1.0 / step):
                if len(history) >= budget:
                    break
                cand = dict(best)
                cand[k] = best[k] * f
                before = len(history)
                j = evaluate(cand)
                if len(history) == before:       # a repeat: free, but do not loop on it forever
                    continue
                if j < jbest:
                    best, jbest, improved = cand, j, True
                    break
        if not improved:
            step = math.sqrt(step)
            if step < 1.05:
                break
    return {"scenario": scenario, "law": law, "plant": plant, "gains": best, "J": jbest, "start": start,
            "J_start": history[0][1], "evaluations": [{"gains": g, "J": j, "runs": d} for (g, j), d in zip(history, details)], "budget": budget,
            "seeds": list(seeds), "excitations": list(excitations), "duration_s": duration_s,
            "param_error": PARAM_ERROR}


def write_calibration(res: dict, path: str) -> None:
    """The data-sheet calibration of the machine with the commissioned gains (firmware.calibration format)."""
    scenario, law, plant = res["scenario"], res["law"], res["plant"]
    ps = load_plant(plant or cmp.SCENARIOS[scenario].plant)
    params = {**L.controller_params(ps, L.RunConfig(scenario, law)), **res["gains"]}
    comment = (f"boom-sim commission --plant {plant or ps.name} --law {law}: J {res['J']:.4f} (start "
               f"{res['J_start']:.4f}) over seeds {res['seeds']} x excitations {res['excitations']}, "
               f"{res['duration_s']:.0f} s, --param-error {PARAM_ERROR}, {len(res['evaluations'])} evaluations\n"
               "commissioned: " + ", ".join(f"{k} = {v:.6g}" for k, v in res["gains"].items()))
    calibration.save(path, params, comment)


def heldout(scenario: str, laws: Sequence[str], gains: dict[str, dict], seeds: Sequence[int] = HELD_OUT_SEEDS,
            excitations: Sequence[str] | None = None, duration_s: float = DEFAULT_DURATION_S,
            plant: str | None = None, jobs: int | None = None, log=None) -> dict:
    """Every law on every (held-out seed, excitation) cell with its commissioned gains; per law the median and
    worst ratio to the strongest fair baseline of each cell, and the verdicts."""
    excitations = tuple(excitations or HELD_OUT_EXCITATIONS[scenario])
    seen = set(seeds) & set(COMMISSION_SEEDS)
    if seen:
        raise ValueError(f"held-out seeds {sorted(seen)} were commissioning seeds")
    cells = []
    for exc in excitations:
        for seed in seeds:
            doc = cmp.compare(scenario, tuple(laws), duration_s, seed=seed, param_error=PARAM_ERROR, jobs=jobs,
                              progress=False, plant=plant, excitation=None if exc == scenario else exc,
                              gains=gains)
            c = doc["controllers"]
            cell = {"seed": seed, "excitation": exc,
                    "Me_deg": {n: m["Me_deg"] for n, m in c.items()}, "verdict": {n: m["verdict"] for n, m in c.items()},
                    "strongest_fair": doc["ranking"]["strongest_fair"],
                    "ratio": doc["ranking"]["ratio_to_strongest_fair"],
                    # what the study of a lost cell needs (saturation, a ringing line, the field's yardsticks)
                    "detail": {n: _cell_detail(m) for n, m in c.items()}}
            cells.append(cell)
            if log:
                log(f"  {exc:13s} seed {seed:3d}: " + "  ".join(f"{n} {m['Me_deg']:.3f}{'' if m['verdict'] == 'ok' else '!'}"
                                                              for n, m in c.items())
                    + f"  (strongest fair: {cell['strongest_fair']})")
    return {"scenario": scenario, "plant": plant, "seeds": list(seeds), "excitations": list(excitations),
            "duration_s": duration_s, "param_error": PARAM_ERROR, "gains": gains, "cells": cells,
            "summary": summarize(cells, laws, excitations), "commission_seeds": list(COMMISSION_SEEDS)}


def _cell_detail(m: dict) -> dict:
    out = {k: m.get(k) for k in ("sat_pct", "osc_hz", "u_dom_hz", "mu_deg", "sigma_deg")}
    modes = m.get("modes") or {}
    out["active_ticks"] = int(modes.get("ACTIVE", 0) + modes.get("DEGRADED", 0))
    tips = m.get("tips") or {}
    for side in ("left", "right"):
        if side in tips:
            out[f"{side}_rms_cm"] = tips[side]["rms_cm"]
            out[f"{side}_hockley"] = tips[side]["hockley"]
    return out


def merge_heldout(docs: Sequence[dict]) -> dict:
    """One held-out document from several (e.g. the seeds split over processes): cells joined, summary anew."""
    d0 = docs[0]
    cells = [c for d in docs for c in d["cells"]]
    seeds = sorted({c["seed"] for c in cells})
    excitations = list(dict.fromkeys(c["excitation"] for c in cells))
    laws = list(d0["summary"])
    return {**d0, "seeds": seeds, "excitations": excitations, "cells": cells,
            "summary": summarize(cells, laws, excitations)}


def summarize(cells: Sequence[dict], laws: Sequence[str], excitations: Sequence[str]) -> dict:
    """Per law: median and worst ratio to each cell's strongest fair baseline, overall and per excitation."""
    summary: dict = {}
    for law in laws:
        r = [c["ratio"][law] for c in cells if c["strongest_fair"] and law in c["ratio"]]
        per_exc = {}
        for exc in excitations:
            re = [c["ratio"][law] for c in cells if c["excitation"] == exc and c["strongest_fair"] and law in c["ratio"]]
            if re:
                per_exc[exc] = {"median": statistics.median(re), "worst": max(re), "compared": len(re)}
        # a cell where no fair baseline passed has no ratio (e.g. the supervised test stroke refused to arm,
        # the same for every law): counted as not compared, and still as a failed run of each law
        summary[law] = {"median_ratio": statistics.median(r) if r else None, "worst_ratio": max(r) if r else None,
                        "failed_runs": sum(1 for c in cells if c["verdict"][law] != "ok"), "runs": len(cells),
                        "compared": len(r), "per_excitation": per_exc}
    return summary


def heldout_table(doc: dict) -> str:
    lines = [f"held-out: {doc['scenario']} plant {doc['plant'] or 'default'}, seeds {doc['seeds'][0]}-"
             f"{doc['seeds'][-1]} ({len(doc['seeds'])}), excitations {', '.join(doc['excitations'])}, "
             f"{doc['duration_s']:.0f} s, --param-error {doc['param_error']} (commissioned on seeds "
             f"{doc['commission_seeds']})",
             f"{'law':8s} {'median':>7s} {'worst':>7s} {'failed':>7s} {'compared':>8s}   Me / strongest fair baseline "
             "per run"]
    for law, s in doc["summary"].items():
        med = "-" if s["median_ratio"] is None else f"{s['median_ratio']:.2f}"
        worst = "-" if s["worst_ratio"] is None else f"{s['worst_ratio']:.2f}"
        per = ", ".join(f"{e} {v['median']:.2f}/{v['worst']:.2f}" for e, v in s["per_excitation"].items())
        lines.append(f"{law:8s} {med:>7s} {worst:>7s} {s['failed_runs']:>3d}/{s['runs']:<3d} "
                     f"{s.get('compared', '-'):>8}   {per}")
    return "\n".join(lines)


def register(sub) -> None:
    c = sub.add_parser("commission", help="commission a law's gains by the one rule for every law (docs/"
                                         "control_quality.md), or evaluate commissioned laws on held-out seeds")
    c.add_argument("--plant", default=None, help="plant set or TOML (default: the scenario's)")
    c.add_argument("--scenario", choices=("lab", "field"), default="field")
    c.add_argument("--law", required=True, help=f"one of {','.join(GAINS)}, or a comma list with --heldout")
    c.add_argument("--budget", type=int, default=DEFAULT_BUDGET, help="evaluations (the same for every law)")
    c.add_argument("--duration", type=float, default=DEFAULT_DURATION_S, help="seconds per run")
    c.add_argument("--seeds", default=None, help="commissioning (or with --heldout, held-out) seeds, e.g. 1001,1002 or 1-20")
    c.add_argument("--excitations", default=None, help="comma list (default: the rule's)")
    c.add_argument("--out", metavar="CAL.toml", help="write the calibration with the commissioned gains")
    c.add_argument("--json", metavar="PATH")
    c.add_argument("--heldout", action="store_true",
                   help="evaluate the laws (--law a,b,c) with the gains of --gains files on the held-out seeds")
    c.add_argument("--gains", default=None, metavar="LAW=CAL.toml,...",
                   help="with --heldout: each law's commissioned calibration (its GAINS keys are used)")
    c.add_argument("--jobs", type=int, default=None)


def _seeds(text: str | None, default: Sequence[int]) -> list[int]:
    if not text:
        return list(default)
    if "-" in text:
        a, b = (int(x) for x in text.split("-", 1))
        return list(range(a, b + 1))
    return [int(x) for x in text.split(",")]


def main(args) -> int:
    def log(msg: str) -> None:
        print(msg, file=sys.stderr, flush=True)
    exc = args.excitations.split(",") if args.excitations else None
    t0 = time.monotonic()
    if args.heldout:
        laws = args.law.split(",")
        gains: dict[str, dict] = {}
        for item in (args.gains.split(",") if args.gains else []):
            law, _, path = item.partition("=")
            cal = calibration.load(path)
            gains[law] = {k: cal[k] for k in GAINS[law]}
        doc = heldout(args.scenario, laws, gains, _seeds(args.seeds, HELD_OUT_SEEDS), exc, args.duration, args.plant,
                      args.jobs, log)
        print(heldout_table(doc))
    else:
        doc = commission(args.scenario, args.law, args.plant, args.budget, _seeds(args.seeds, COMMISSION_SEEDS), exc,
                         args.duration, log)
        print(f"{args.law}: " + ", ".join(f"{k} = {v:.6g}" for k, v in doc["gains"].items())
              + f"  (J {doc['J']:.4f}, from {doc['J_start']:.4f}; {len(doc['evaluations'])} evaluations, "
              f"{time.monotonic() - t0:.0f} s)")
        if args.out:
            write_calibration(doc, args.out)
            print(f"wrote {args.out}")
    if args.json:
        from firmware.files import atomic_write_text
        atomic_write_text(args.json, json.dumps(doc, indent=1))
    return 0
