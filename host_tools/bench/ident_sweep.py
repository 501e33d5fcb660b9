"""``make ident-sweep``: bench identification through the real drivers (lockstep SIL) on every machine and
seed, with the verdict, and NRCDC on the identified calibration against NRCDC on the truth (issue 17).

For each (machine, seed): ``boom-bench identify --sil`` (pump-off zero, excite with the machine's plan and
the information check, identify from the log, verdict). For seed 1 of each machine: NRCDC's Me on the
scenario's terrain with the identified calibration and with the true parameters. Prints one table and
writes ``--json``. Runs in two forked workers (the runs are deterministic and independent).

    python -m host_tools.bench.ident_sweep --seeds 1-3 --json out/ident_sweep.json
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import sys
import tempfile

from sim_target.params import DATA_DIR

# machine -> (scenario whose terrain NRCDC is scored on, plant file or None for the shipped set)
MACHINES = {"lab": ("lab", None), "field": ("field", None),
            "field24": ("field", str(DATA_DIR / "field24.toml")), "compact15": ("field", str(DATA_DIR / "compact15.toml"))}
LAW = ("theta4", "theta5", "theta6", "i_p_kgm2")


def identify_one(args) -> dict:
    machine, seed, tmp = args
    from host_tools.bench.identify_cli import main
    scenario, params = MACHINES[machine]
    d = os.path.join(tmp, f"{machine}-{seed}")
    js, cal = os.path.join(d, "identify.json"), os.path.join(d, "identified.toml")
    argv = ["identify", "--sil", "--scenario", scenario, "--seed", str(seed), "--log-dir", d, "--json", js,
            "--out", cal, "--write-unusable"]   # a refused calibration is still scored (NRCDC), marked
    if params:
        argv += ["--params", params]
    import contextlib
    import io
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        rc = main(argv)
    doc = json.load(open(js, encoding="utf-8")) if os.path.exists(js) else {}
    out = {"machine": machine, "seed": seed, "rc": rc, "calibration": cal if os.path.exists(cal) else None}
    if doc:
        p = doc["params"]
        out["err_pct"] = {k: 100 * (p[k]["value"] / p[k]["true"] - 1) for k in LAW}
        out["ci_pct"] = {k: 100 * (p[k]["ci95"][1] - p[k]["value"]) / abs(p[k]["value"]) for k in LAW}
        out["usable"] = doc["verdict"]["usable"]
        out["verdict"] = doc["verdict"]
        out["excited_s"] = doc.get("excite", {}).get("excited_s")
    return out


def nrcdc_me(args) -> float:
    machine, cal_path = args
    from firmware import calibration
    from firmware.params import defaults
    from sim_target import lockstep as L
    from sim_target.params import load_plant, nominal_calibration
    scenario, params = MACHINES[machine]
    if cal_path == "truth":
        cal = {**defaults(), **nominal_calibration(load_plant(params or scenario).nominal),
               **nominal_calibration(load_plant(params or scenario).truth)}
    else:
        cal = calibration.load(cal_path)
    run = L.run(L.RunConfig(scenario, "nrcdc", seed=1, calibration=cal, plant_file=params))
    return float(run.summary()["metrics"]["Me_deg"])


def pool_map(fn, items):
    with mp.get_context("fork").Pool(min(2, len(items))) as pool:
        out = pool.map(fn, items)
        pool.close()
        pool.join()
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="ident-sweep")
    ap.add_argument("--machines", default=",".join(MACHINES))
    ap.add_argument("--seeds", default="1-3", help="e.g. 1-3 or 1,4")
    ap.add_argument("--json", metavar="PATH")
    a = ap.parse_args(argv)
    if "-" in a.seeds:
        lo, hi = (int(x) for x in a.seeds.split("-"))
        seeds = list(range(lo, hi + 1))
    else:
        seeds = [int(x) for x in a.seeds.split(",")]
    machines = [m for m in a.machines.split(",") if m]
    bad = [m for m in machines if m not in MACHINES]
    if bad:
        print(f"ident-sweep: unknown machine(s) {', '.join(bad)} (known: {', '.join(MACHINES)})", file=sys.stderr)
        return 2
    tmp = tempfile.mkdtemp(prefix="ident-sweep-")
    rows = pool_map(identify_one, [(m, s, tmp) for m in machines for s in seeds])
    print(f"{'machine':10s} {'seed':>4s} {'usable':>6s} {'run s':>5s}  " + "  ".join(f"{k:>16s}" for k in LAW))
    for r in rows:
        if "err_pct" not in r:
            print(f"{r['machine']:10s} {r['seed']:4d}  failed (rc {r['rc']})")
            continue
        cells = "  ".join(f"{r['err_pct'][k]:+6.2f} (+-{r['ci_pct'][k]:5.2f})" for k in LAW)
        print(f"{r['machine']:10s} {r['seed']:4d} {str(r['usable']):>6s} {r['excited_s'] or 0:5.0f}  {cells}")
        if not r["usable"]:
            for line in r["verdict"]["weak"].items():
                print(f"{'':17s}weak {line[0]}: {line[1]}")
            for adv in r["verdict"]["advice"]:
                print(f"{'':17s}would help: {adv}")
    sys.stdout.flush()
    me_jobs = []
    for r in rows:
        if r["seed"] == seeds[0] and r["calibration"]:
            me_jobs += [(r["machine"], r["calibration"]), (r["machine"], "truth")]
    mes = pool_map(nrcdc_me, me_jobs) if me_jobs else []
    me = {}
    for (m, which), v in zip(me_jobs, mes):
        me.setdefault(m, {})["identified" if which != "truth" else "truth"] = v
    for m, d in me.items():
        if "identified" in d and "truth" in d:
            print(f"NRCDC Me {m}: identified {d['identified']:.4f} deg, truth {d['truth']:.4f} deg "
                  f"({d['identified'] / d['truth']:.3f}x)")
    if a.json:
        from hal.logdir import write_json_atomic
        os.makedirs(os.path.dirname(os.path.abspath(a.json)), exist_ok=True)
        write_json_atomic(a.json, {"rows": rows, "nrcdc_me_deg": me})
    ok = all(r.get("usable") or r.get("rc") == 5 for r in rows)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
