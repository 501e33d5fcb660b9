"""Robustness sweep: `compare --param-error F` over several seeds, both scenarios; is NRCDC still best?

    python -m host_tools.sim.robust --param-error 0.3 --seeds 1-5 --json out/robust.json
"""

from __future__ import annotations

import argparse
import sys

from host_tools.sim import compare as cmp


def _seeds(text: str) -> list[int]:
    try:
        if "-" in text:
            a, b = (int(x) for x in text.split("-", 1))
            return list(range(a, b + 1))
        return [int(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"seeds {text!r}: use a range 1-5 or a list 1,2,3") from None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m host_tools.sim.robust", description=__doc__.split("\n")[0])
    ap.add_argument("--param-error", type=float, default=0.3)
    ap.add_argument("--seeds", type=_seeds, default=[1, 2, 3, 4, 5])
    ap.add_argument("--scenarios", default="lab,field")
    ap.add_argument("--controllers", default="nrcdc,flc,rfc,vfpi")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    ctrls = a.controllers.split(",")
    rows, ok_all = [], True
    for sc in a.scenarios.split(","):
        for seed in a.seeds:
            doc = cmp.compare(sc, ctrls, seed=seed, param_error=a.param_error)
            me = {n: m["Me_deg"] for n, m in doc["controllers"].items()}
            best = min(me, key=me.get)
            ok = best == "nrcdc"
            ok_all &= ok
            rows.append({"scenario": sc, "seed": seed, "Me_deg": me, "best": best, "nrcdc_best": ok})
            print(f"{sc:5s} seed {seed}: " + "  ".join(f"{n} {v:.3f}" for n, v in me.items()) +
                  f"  -> best {best}", flush=True)
    if a.json:
        cmp.write_json({"param_error": a.param_error, "runs": rows, "nrcdc_best_everywhere": ok_all}, a.json)
    print("NRCDC has the smallest Me in every run" if ok_all else "NRCDC is NOT best in every run")
    return 0 if ok_all else 1


if __name__ == "__main__":
    sys.exit(main())
