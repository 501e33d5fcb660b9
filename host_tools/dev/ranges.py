"""``make ranges``: docs/ranges.md, every tick-path state and intermediate with its designed bound and the
extremes observed over recorded runs (for a fixed-point / Q-format port's scaling).

    python -m host_tools.dev.ranges [--seconds 20] [--faults DIR] [--out docs/ranges.md]

The runs: lockstep lab and field with each controller, the same with ``--param-error 0.3``, and (with
``--faults DIR``) every fault-matrix log under DIR (``make equiv`` records them in out/equiv). Each seam
log is replayed through the Python core (the same names as the C core's structs) and the extremes of
every variable in ``VARS`` are taken over the ticks; non-finite values are counted, not folded in.
The designed bound is what the core guarantees (a clamp: ``clamp``) or what follows from the clamps and
the parameter table (``phys``), computed from the default (lab) parameters. Exit status 1 when an
observed extreme lies outside its bound (each is named on stderr with its run, tick and mode).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile

from firmware import seamlog
from firmware.estimation import SVF2, Estimator, Limits
from firmware.linkage import Linkage
from firmware.observers import Observers
from firmware.params import defaults
from firmware.records import H_S
from firmware.reference import Prefilter3
from host_tools.bench.replay import apply_event, make_core


def _l1(step, n: int = 20000) -> list[float]:
    """l1 norms of a linear filter's outputs over its impulse response: ``step(u)`` advances the filter one
    tick and returns its outputs. For an input inside [-A, A] (and a start at rest inside it) each output
    stays inside A times its norm: the exact worst case of a linear filter."""
    out = None
    for k in range(n):
        y = step(1.0 if k == 0 else 0.0)
        out = [abs(v) for v in y] if out is None else [o + abs(v) for o, v in zip(out, y)]
    return out


def _svf_l1(w: float) -> tuple[float, float]:
    """(y, y') norms of estimation.SVF2 at w (the C core's form is the same filter)."""
    f = SVF2(w)

    def step(u: float) -> tuple[float, float]:
        f.step(u)
        return f.y, f.yd
    n = _l1(step, max(2000, int(40.0 / (w * H_S))))
    return n[0], n[1]


def _prefilter_l1(w: float) -> tuple[float, float, float, float]:
    """Norms of reference.Prefilter3 at w: x and its first three derivatives."""
    f = Prefilter3(w)

    def step(u: float) -> tuple[float, float, float, float]:
        f.step(u)
        return f.x, f.v, f.a, f.j
    return tuple(_l1(step, max(2000, int(60.0 / (w * H_S)))))  # type: ignore[return-value]


def designed(p: dict[str, float]) -> list[tuple[str, str, float, str]]:
    """(path on the core, unit, |bound|, basis) for every tracked variable.

    ``clamp``: the core saturates the value (an input at the estimator's entry, estimation.Limits) or the
    state where it is updated; ``phys``: the bound follows from the clamps through the equation named
    (a linear filter: the input's range times the filter's l1 gain, _l1). Default (lab) parameters."""
    lim = Limits(p)
    lk = Linkage.from_params(p)
    s20, smax = p["stroke_at_l20_m"], p["stroke_max_m"]
    est = Estimator(p)
    g1s, dg1s = [], []
    for i in range(201):  # eq. 5 and its derivative over the clamped stroke
        est.kinematics(smax * i / 200)
        g1s.append(abs(est.g1))
        dg1s.append(abs(est.dg1))
    zeta_lim = max(abs(lk.zeta_rad(0.0)), abs(lk.zeta_rad(smax)))  # eq. 1 is monotone in the stroke
    beta_lim = zeta_lim + lim.th
    _, l1_svf = _svf_l1(p["svf_rad_s"])
    y40, yd40 = _svf_l1(40.0)
    wf = p["ref_prefilter_rad_s"]
    rmax = p["ref_max_rad"]
    x0 = max(rmax, beta_lim)  # the prefilter starts at beta (reset_to), then follows r within +-r_max
    _, nv, na, nj = _prefilter_l1(wf)
    ga_lim = math.atan(2.0 * lim.tip * 0.5 / p["half_span_m"])  # |hr - hl| <= 2 tip
    g1m = max(g1s)
    m2 = g1m * lim.x3 + p["theta1"] * beta_lim + p["theta2"] * lim.bd + p["theta3"]  # |Sf| <= 1
    obs = Observers(p)
    return [
        ("est.x_l", "m", max(s20, smax - s20), "clamp: stroke 0 .. stroke_max_m, x_L = stroke - stroke_at_l20"),
        ("est.l2", "m", p["l20_m"] + smax - s20, "clamp: l20 + x_L"),
        ("est.zeta", "rad", zeta_lim, "clamp: eq. 1 at the stroke ends (trip zeta_max_rad)"),
        ("est.zeta_dot", "rad/s", lim.zd, "clamp: 2 zeta_dot_max_rad_s (SAFE beyond 1x)"),
        ("est.svf_l2.yd", "m/s", 0.5 * smax * l1_svf, "phys: SVF at svf_rad_s, l1 gain x stroke/2"),
        ("est.g1", "m", g1m, "phys: eq. 5 over the clamped stroke"),
        ("est.dg1", "m", max(dg1s), "phys: eq. 5' over the clamped stroke"),
        ("est.vartheta", "rad", lim.th, "clamp: 2 beta_max + zeta_max (abs(beta) > beta_max beyond)"),
        ("est.vartheta_dot", "rad/s", lim.rate + lim.bias, "clamp: gyro 2 pi x roll range, minus the bias"),
        ("est.gyro_bias", "rad/s", lim.bias, "clamp: plaus_rate_tol_rad_s (PL_RATE beyond)"),
        ("est.vartheta_ddot", "rad/s^2", lim.rate * yd40, "phys: 40 rad/s SVF of the gyro, l1 gain"),
        ("est.roll_rate_diff", "rad/s", lim.rate * y40 + lim.th * yd40, "phys: the two 40 rad/s SVFs, l1 gains"),
        ("est.beta", "rad", beta_lim, "clamp: zeta + vartheta (eq. 3; trip beta_max_rad)"),
        ("est.beta_dot", "rad/s", lim.bd, "clamp: zeta_dot + gyro + tracked bias"),
        ("est.p1", "Pa", lim.p, "clamp: 2 ps (the RANGE trip)"),
        ("est.p2", "Pa", lim.p, "clamp: 2 ps (the RANGE trip)"),
        ("est.x3", "1/(m s^2)", lim.x3, "clamp: eq. 12 at the pressure clamps"),
        ("est.f31_pos", "1/(m s) sqrt(Pa)^-1", lim.f31, "phys: eq. 9, r_v sqrt(ps + 2 ps)"),
        ("est.f31_neg", "1/(m s) sqrt(Pa)^-1", lim.f31, "phys: eq. 9, r_v sqrt(ps + 2 ps)"),
        ("est.c32", "m/m^3", lim.c32, "phys: eq. 13, A^2 / V at the stroke ends"),
        ("est.f33", "Pa/m", lim.f33, "phys: eq. 13, r_v 2 P"),
        ("est.tip_l", "m", lim.tip, "clamp: 2 half_span_m"),
        ("est.tip_r", "m", lim.tip, "clamp: 2 half_span_m"),
        ("est.ground_angle", "rad", ga_lim, "phys: atan at the tip clamps"),
        ("est.ground_slope", "rad", beta_lim + ga_lim, "phys: beta - ground angle"),
        ("ref.r0", "rad", x0, "phys: prefilter between its start (beta) and r_max; sine: r_max"),
        ("ref.r1", "rad/s", max(x0 * nv, rmax * wf), "phys: prefilter l1 gain; sine w <= w_f"),
        ("ref.r2", "rad/s^2", max(x0 * na, rmax * wf ** 2), "phys: prefilter l1 gain; sine w <= w_f"),
        ("ref.r3", "rad/s^3", max(x0 * nj, rmax * wf ** 3), "phys: prefilter l1 gain; sine w <= w_f"),
        ("ref.slope_lpf", "rad", beta_lim + ga_lim, "phys: low-pass of ground_slope"),
        ("obs.z0", "rad/s", obs.y2_lim, "clamp: the range of beta_dot"),
        ("obs.z1", "rad/s^2", p["d1_max"], "clamp: d1_max"),
        ("obs.z2", "rad/s^3", obs.z2_lim, "clamp: 10 a3 (ten seconds of full slew)"),
        ("obs.z3", "1/(m s^2)", obs.y3_lim, "clamp: x3 range + (2 (m3 + d2_max) / a4)^2 (the FTDO's error)"),
        ("obs.z4", "1/(m s^3)", p["d2_max"], "clamp: d2_max"),
        ("obs.m2", "rad/s^2", m2, "phys: eq. 16 at the clamps, abs(Sf) <= 1"),
        ("obs.m3", "1/(m s^3)", lim.m3, "phys: eq. 16 at the clamps, u_max and adapt_max"),
        ("law.integ", "rad s", p["u_max_v"] / max(p["vfpi_ki"], 1e-3), "clamp: u_max / ki (VFPI)"),
        ("fallback.integ", "rad s", p["u_max_v"] / max(p["vfpi_ki"], 1e-3), "clamp: u_max / ki (DEGRADED VFPI)"),
        ("u_prev", "V", p["u_max_v"], "clamp: u_max_v"),
        ("command.u_v", "V", p["u_max_v"], "clamp: u_max_v"),
    ]


def _get(core, path: str):
    o = core
    for part in path.split("."):
        o = getattr(o, part)
    return float(o)


TOL = 1e-6  # relative: a value at its clamp, rounded (x_L = stroke - stroke_at_l20 in double), is inside


def new_extremes() -> list:
    """[min, max, non-finite count, where min, where max, peak |x| / bound, where peak]."""
    return [math.inf, -math.inf, 0, None, None, 0.0, None]


def observe(log: seamlog.SeamLog, ext: dict[str, list]) -> None:
    """Fold every tick's values into ext[path]; each run against the bounds of its own parameters (the
    field machine's pressures and areas give it larger ones than the lab's defaults in the table)."""
    core = make_core(log.header, "py")
    rows = [(path, bound) for path, _, bound, _ in designed({**defaults(), **log.header["params"]})]
    name = os.path.basename(os.path.dirname(log.source)) or log.source
    k = 0
    for kind, v in log.items:
        if kind == "event":
            apply_event(core, v)
            continue
        core.tick(seamlog.load_inputs(core.inputs, v))
        k += 1
        for p, bound in rows:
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
                e[3] = (name, k, core.mode.name)
            if x > e[1]:
                e[1] = x
                e[4] = (name, k, core.mode.name)
            r = abs(x) / bound if bound > 0.0 else math.inf
            if r > e[5]:
                e[5] = r
                e[6] = (name, k, core.mode.name)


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


def _cells(e: list) -> tuple[str, str, str, str]:
    lo, hi, nonfinite = e[:3]
    if lo > hi:
        return "-", "-", "-", "-"
    inside = "yes" if e[5] <= 1.0 + TOL and not nonfinite else "**no**"
    return f"{lo:.4g}", f"{hi:.4g}", f"{100.0 * e[5]:.3g} %", inside + (f" ({nonfinite} non-finite)" if nonfinite else "")


def write(out: str, rows: list, ext: dict, ext_f: dict, sources: list[str], fault_sources: list[str]) -> None:
    from firmware.files import atomic_write_text
    lines = ["# Designed ranges and observed extremes of the tick's states (generated)", "",
             "Generated by `make ranges` (`python -m host_tools.dev.ranges`); do not edit. Names are the Python",
             "core's attributes, which are the C core's struct fields (`firmware/c/ob_core.h`). Bounds from",
             "the default (lab) parameters; basis: `clamp` the core clamps to it, `phys` it follows from the",
             "clamps and the parameter table by the equation named. Observed: every tick of the runs",
             f"listed below: {len(sources)} nominal seam logs (lab and field, each controller, with and without",
             f"--param-error 0.3) and {len(fault_sources)} fault-matrix logs. Both cores saturate every input",
             "to its range at the estimator's entry (`firmware/estimation.py` Limits, where each range's reason",
             "is given; each lies beyond the supervisor's trip on that signal, so a fault value is detected as",
             "before but never carried into a state) and clamp the states marked `clamp` where they are",
             "updated; the `phys` bounds follow from those clamps (linear filters: the input range times",
             "the filter's l1 gain). A fixed-point port scales each variable to its bound. `use`: the largest",
             "abs(value) / bound over the runs, each run against the bound of its own parameters (the field",
             "machine's are larger than the lab's listed here).", "",
             "| variable | unit | designed abs bound (lab) | basis | nominal min | nominal max | use | inside | "
             "faults min | faults max | use | inside |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for path, unit, bound, basis in rows:
        a = _cells(ext[path])
        b = _cells(ext_f[path])
        lines.append(f"| `{path}` | {unit} | {bound:.4g} | {basis} | {' | '.join(a)} | {' | '.join(b)} |")
    lines += ["", "Runs:", ""] + [f"- `{os.path.basename(os.path.dirname(s)) or s}`"
                                 for s in sources + fault_sources] + [""]
    atomic_write_text(out, "\n".join(lines))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--faults", metavar="DIR", help="also every seam log under DIR (make equiv: out/equiv)")
    ap.add_argument("--nominal", metavar="DIR", help="the nominal seam logs under DIR instead of recording them")
    ap.add_argument("--out", default="docs/ranges.md")
    a = ap.parse_args(argv)
    rows = designed(defaults())
    ext = {r[0]: new_extremes() for r in rows}
    ext_f = {r[0]: new_extremes() for r in rows}
    with tempfile.TemporaryDirectory(prefix="obranges-") as tmp:
        sources = []
        nominal = ([os.path.join(a.nominal, d) for d in sorted(os.listdir(a.nominal))] if a.nominal
                   else record(tmp, a.seconds))
        for d in nominal:
            observe(seamlog.read(os.path.join(d, "seam.bin")), ext)
            sources.append(os.path.join(d, "seam.bin"))
        fault_sources = []
        if a.faults and os.path.isdir(a.faults):
            for d in sorted(os.listdir(a.faults)):
                p = os.path.join(a.faults, d, "seam.bin")
                if os.path.exists(p):
                    observe(seamlog.read(p), ext_f)
                    fault_sources.append(p)
    write(a.out, rows, ext, ext_f, sources, fault_sources)
    outside = 0
    for path, _, _, _ in rows:
        for e in (ext[path], ext_f[path]):
            if e[5] > 1.0 + TOL or e[2]:
                outside += 1
                print(f"ranges: {path} at {100.0 * e[5]:.4g} % of its bound at {e[6]} (min {e[0]:.4g} at {e[3]}, "
                      f"max {e[1]:.4g} at {e[4]}; {e[2]} non-finite)", file=sys.stderr)
    print(f"wrote {a.out}: {len(rows)} variables, {outside} extremes outside their designed bound")
    return 1 if outside else 0


if __name__ == "__main__":
    sys.exit(main())
