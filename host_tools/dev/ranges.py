"""``make ranges``: docs/ranges.md, every tick-path state and intermediate with its designed bound and the
extremes observed over recorded runs (for a fixed-point / Q-format port's scaling).

    python -m host_tools.dev.ranges [--seconds 20] [--faults DIR] [--out docs/ranges.md]

The runs: lockstep lab and field with each controller, the same with ``--param-error 0.3``, and (with
``--faults DIR``) every fault-matrix log under DIR (``make equiv`` records them in out/equiv). Each seam
log is replayed through the Python core (the same names as the C core's structs) and the extremes of
every variable in ``VARS`` are taken over the ticks; non-finite values are counted, not folded in.
The designed bound is what the core guarantees (a clamp: ``clamp``) or what the supervisor enforces by
tripping (``trip``) or what the physics and the parameter table give (``phys``), computed from the
default (lab) parameters.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile

from firmware import seamlog
from firmware.params import defaults
from host_tools.bench.replay import apply_event, make_core


def designed(p: dict[str, float]) -> list[tuple[str, str, float, str]]:
    """(path on the core, unit, |bound|, basis) for every tracked variable."""
    zm, bm = p["zeta_max_rad"], p["beta_max_rad"]
    ps = p["ps_pa"]
    ip = p["i_p_kgm2"]
    a1, a2 = p["a1_m2"], p["a2_m2"]
    x3m = (a1 + a2) * 2.0 * ps / ip
    v1min = p["v01_m3"] - a1 * p["stroke_at_l20_m"]
    v2min = p["v02_m3"] - a2 * (p["stroke_max_m"] - p["stroke_at_l20_m"])
    rv = a1 / max(v1min, 1e-7) + a2 / max(v2min, 1e-7)
    w = p["ref_prefilter_rad_s"]
    rmax = p["ref_max_rad"]
    zdm = p["zeta_dot_max_rad_s"]
    return [
        ("est.x_l", "m", max(p["stroke_at_l20_m"], p["stroke_max_m"] - p["stroke_at_l20_m"]), "phys: stroke range"),
        ("est.l2", "m", p["l20_m"] + p["stroke_max_m"], "phys: l20 + stroke"),
        ("est.zeta", "rad", zm, "trip: zeta_max_rad (SAFE)"),
        ("est.zeta_dot", "rad/s", zdm, "trip: zeta_dot_max_rad_s (SAFE)"),
        ("est.g1", "m", p["l_pq_m"] * p["l_pr_m"] / max(p["l20_m"] - p["stroke_at_l20_m"], 0.05), "phys: eq. 5"),
        ("est.dg1", "m", p["l_pq_m"] * p["l_pr_m"] / max(p["l20_m"] - p["stroke_at_l20_m"], 0.05), "phys: eq. 5'"),
        ("est.vartheta", "rad", math.pi, "phys: IMU roll range"),
        ("est.vartheta_dot", "rad/s", 2.0, "phys: pendulum rate (SBG gyro range 7 rad/s)"),
        ("est.beta", "rad", bm, "trip: beta_max_rad (SAFE)"),
        ("est.beta_dot", "rad/s", zdm + 2.0, "trip + phys: zeta_dot_max + pendulum rate"),
        ("est.p1", "Pa", 2.0 * ps, "trip: 2 ps (RANGE)"),
        ("est.p2", "Pa", 2.0 * ps, "trip: 2 ps (RANGE)"),
        ("est.x3", "1/(m s^2)", x3m, "trip: (A1 + A2) 2 ps / I_P"),
        ("est.f31_pos", "1/(m s) sqrt(Pa)^-1", rv * math.sqrt(2.0 * ps), "clamp: >= fmin; phys: r_v sqrt(2 ps)"),
        ("est.f31_neg", "1/(m s) sqrt(Pa)^-1", rv * math.sqrt(2.0 * ps), "clamp: >= fmin; phys: r_v sqrt(2 ps)"),
        ("est.c32", "m/m^3", (a1 + a2) * rv, "clamp: V >= 1e-7 m^3; phys: A r_v"),
        ("est.f33", "Pa/m", rv * 2.0 * ps, "phys: r_v 2 ps"),
        ("est.ground_angle", "rad", math.pi / 2, "phys: atan range"),
        ("est.ground_slope", "rad", bm + math.pi / 2, "trip + phys"),
        ("est.roll_rate_diff", "rad/s", 4.0, "phys: 2 x rate range"),
        ("ref.r0", "rad", rmax, "clamp: ref_max_rad (prefilter input)"),
        ("ref.r1", "rad/s", w * rmax, "phys: prefilter, w r_max"),
        ("ref.r2", "rad/s^2", w * w * rmax, "phys: prefilter, w^2 r_max"),
        ("ref.r3", "rad/s^3", w ** 3 * 2 * rmax, "phys: prefilter, w^3 (r - x) with abs(r - x) <= 2 r_max"),
        ("ref.slope_lpf", "rad", bm + math.pi / 2, "phys: low-pass of ground_slope"),
        ("obs.z0", "rad/s", zdm + 2.0, "phys: tracks beta_dot"),
        ("obs.z1", "rad/s^2", p["d1_max"], "clamp: d1_max"),
        ("obs.z2", "rad/s^3", 1.1 * p["ftdo_l1"] * 10.0, "phys: slew abs(z2') <= a3, about 10 a3"),
        ("obs.z3", "1/(m s^2)", x3m, "phys: tracks x3"),
        ("obs.z4", "1/(m s^3)", p["d2_max"], "clamp: d2_max"),
        ("obs.m2", "rad/s^2", 10.0, "phys: model part of x2'"),
        ("obs.m3", "1/(m s^3)", 1e3, "phys: model part of x3'"),
        ("u_prev", "V", p["u_max_v"], "clamp: u_max_v"),
        ("command.u_v", "V", p["u_max_v"], "clamp: u_max_v"),
    ]


def _get(core, path: str):
    o = core
    for part in path.split("."):
        o = getattr(o, part)
    return float(o)


def observe(log: seamlog.SeamLog, paths: list[str], ext: dict[str, list]) -> None:
    core = make_core(log.header, "py")
    for kind, v in log.items:
        if kind == "event":
            apply_event(core, v)
            continue
        core.tick(seamlog.load_inputs(core.inputs, v))
        for p in paths:
            try:
                x = _get(core, p)
            except AttributeError:
                continue
            e = ext[p]
            if not math.isfinite(x):
                e[2] += 1
                continue
            if x < e[0]:
                e[0] = x
            if x > e[1]:
                e[1] = x


def record(work: str, seconds: float) -> list[str]:
    from sim_target import lockstep
    out = []
    for sc in ("lab", "field"):
        for law in ("nrcdc", "flc", "rfc", "vfpi"):
            for pe in (0.0, 0.3):
                d = os.path.join(work, f"{sc}_{law}_{pe}")
                lockstep.run(lockstep.RunConfig(sc, law, duration_s=seconds, param_error=pe, log_dir=d))
                out.append(d)
                print(f"ranges: recorded {d}", file=sys.stderr, flush=True)
    return out


def _cells(e: list, bound: float) -> tuple[str, str, str]:
    lo, hi, nonfinite = e
    if lo > hi:
        return "-", "-", "-"
    inside = "yes" if max(abs(lo), abs(hi)) <= bound else "**no**"
    return f"{lo:.4g}", f"{hi:.4g}", inside + (f" ({nonfinite} non-finite)" if nonfinite else "")


def write(out: str, rows: list, ext: dict, ext_f: dict, sources: list[str], fault_sources: list[str]) -> None:
    from firmware.files import atomic_write_text
    lines = ["# Designed ranges and observed extremes of the tick's states (generated)", "",
             "Generated by `make ranges` (`python -m host_tools.dev.ranges`); do not edit. Names are the Python",
             "core's attributes, which are the C core's struct fields (`firmware/c/ob_core.h`). Bounds from",
             "the default (lab) parameters; basis: `clamp` the core clamps to it, `trip` the supervisor goes",
             "SAFE beyond it, `phys` the physics and the parameter table. Observed: every tick of the runs",
             f"listed below: {len(sources)} nominal seam logs (lab and field, each controller, with and without",
             f"--param-error 0.3) and {len(fault_sources)} fault-matrix logs. In a fault run the bad value reaches",
             "the estimates in the tick that detects it (the supervisor trips SAFE, the valve goes neutral): a",
             "fixed-point port must saturate its inputs to the designed range first; the float core carries",
             "them without overflow.", "",
             "| variable | unit | designed abs bound | basis | nominal min | nominal max | inside | "
             "faults min | faults max | inside |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for path, unit, bound, basis in rows:
        a = _cells(ext[path], bound)
        b = _cells(ext_f[path], bound)
        lines.append(f"| `{path}` | {unit} | {bound:.4g} | {basis} | {a[0]} | {a[1]} | {a[2]} | {b[0]} | {b[1]} | "
                     f"{b[2]} |")
    lines += ["", "Runs:", ""] + [f"- `{os.path.basename(os.path.dirname(s)) or s}`"
                                 for s in sources + fault_sources] + [""]
    atomic_write_text(out, "\n".join(lines))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--faults", metavar="DIR", help="also every seam log under DIR (make equiv: out/equiv)")
    ap.add_argument("--out", default="docs/ranges.md")
    a = ap.parse_args(argv)
    rows = designed(defaults())
    ext = {r[0]: [math.inf, -math.inf, 0] for r in rows}
    ext_f = {r[0]: [math.inf, -math.inf, 0] for r in rows}
    names = [r[0] for r in rows]
    with tempfile.TemporaryDirectory(prefix="obranges-") as tmp:
        sources = []
        for d in record(tmp, a.seconds):
            observe(seamlog.read(os.path.join(d, "seam.bin")), names, ext)
            sources.append(os.path.join(d, "seam.bin"))
        fault_sources = []
        if a.faults and os.path.isdir(a.faults):
            for d in sorted(os.listdir(a.faults)):
                p = os.path.join(a.faults, d, "seam.bin")
                if os.path.exists(p):
                    observe(seamlog.read(p), names, ext_f)
                    fault_sources.append(p)
    write(a.out, rows, ext, ext_f, sources, fault_sources)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
