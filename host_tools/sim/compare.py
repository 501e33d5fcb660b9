"""`boom-sim compare`: the paper's controller comparison (Tables 2-4) in lockstep SIL through the real drivers.

Each controller is one lockstep run (``sim_target.lockstep.run``): plant, device emulators, HAL drivers and
the firmware core on simulated time. Runs are independent, so with ``jobs`` > 1 they go to a LocalCluster
(the campaign runner's ``dask_unordered``); the same seed gives byte-identical JSON whatever the number of
workers (results are sorted by the requested order). A campaign spec of kind ``compare`` is the way to
cross seeds, machines and errors, keep the table and resume.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Sequence

from firmware.files import atomic_write_json
from sim_target import lockstep
from sim_target.excitation import PAPER_TABLES
from sim_target.scenarios import SCENARIOS

# the default list: the fair baselines (same f32 fix and estimation as NRCDC; VFPI with the pendulum
# feed-forward) and the two references. The paper's forms are named variants, selectable by name.
CONTROLLERS = ("nrcdc", "flc", "flci", "rfc", "rfci", "vfpi", "rigid", "passive")
# the fair baselines NRCDC is ranked against (the strongest of them on each run: ``strongest_fair``)
FAIR_BASELINES = ("flc", "flci", "rfc", "rfci", "vfpi")
PAPER_VARIANTS = lockstep.VARIANTS  # flc-paper, rfc-paper, vfpi-paper
ALL_CONTROLLERS = CONTROLLERS + PAPER_VARIANTS
KIND = {"nrcdc": "NRCDC (observers, f32 fix)", "flc": "fair: f32 fix, own gains if commissioned", "rfc": "fair: own gains if commissioned",
        "vfpi": "fair: pendulum feed-forward", "flci": "fair: FLC + integral of z1, anti-windup",
        "rfci": "fair: RFC + integral of z1, anti-windup", "flc-paper": "paper: f32 with beta_dot",
        "rfc-paper": "paper: the shared gains", "vfpi-paper": "paper: kf x1d' only",
        "rigid": "reference: no suspension", "passive": "reference: valve blocked"}


def _worker(args: tuple) -> tuple[str, dict, dict]:
    cfg, also_s = args
    res = lockstep.run(cfg, also_s=also_s)
    return cfg.controller, res.summary(), {d: r.summary() for d, r in res.also.items()}


class _Bar:
    """A one-line progress bar on stderr (only when stderr is a terminal or forced)."""

    def __init__(self, names: Sequence[str], label: str, enabled: bool) -> None:
        self.frac = dict.fromkeys(names, 0.0)
        self.label = label
        self.enabled = enabled
        self.t0 = time.monotonic()
        self._last = 0.0

    def update(self, name: str, frac: float, force: bool = False) -> None:
        self.frac[name] = frac
        now = time.monotonic()
        if not self.enabled or (not force and now - self._last < 0.25):
            return
        self._last = now
        total = sum(self.frac.values()) / len(self.frac)
        n = int(total * 30)
        done = sum(1 for f in self.frac.values() if f >= 1.0)
        sys.stderr.write(f"\r{self.label} [{'#' * n}{'.' * (30 - n)}] {100 * total:5.1f} % "
                         f"{done}/{len(self.frac)} runs, {now - self.t0:5.1f} s")
        sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


def compare(scenario: str, controllers: Sequence[str] = CONTROLLERS, duration_s: float | None = None,
            seed: int = 1, param_error: float = 0.0, jobs: int | None = None,
            progress: bool | None = None, keep_series: bool = False, truth_error: float = 0.0,
            plant: str | None = None, excitation: str | None = None, plant_options: dict | None = None,
            core: str = "py", also_s: tuple[float, ...] = (), calibration: dict[str, float] | None = None,
            calibration_file: str | None = None, gains: dict[str, dict] | None = None) -> dict:
    """Run every controller on ``scenario``; return the design.md JSON document (plus series if asked).
    ``also_s``: shorter durations, each one's document in ``doc["also"][d]`` (from the same runs:
    ``lockstep.run``'s ``also_s``)."""
    if scenario not in SCENARIOS:
        raise ValueError(f"unknown scenario {scenario!r}; choose one of {', '.join(SCENARIOS)}")
    bad = [c for c in controllers if c not in ALL_CONTROLLERS]
    if bad:
        raise ValueError(f"unknown controller(s) {', '.join(bad)}; choose from {', '.join(ALL_CONTROLLERS)}")
    for flag, v in (("--param-error", param_error), ("--truth-error", truth_error)):
        if not 0.0 <= v < 1.0:
            raise ValueError(f"{flag} {v} must be in [0, 1) (a fraction: 0.3 = +/-30 %)")
    if param_error and truth_error:
        raise ValueError("--param-error (around the data sheet) and --truth-error (around the truth) exclude "
                         "each other")
    if duration_s is not None and not duration_s > 0:
        raise ValueError(f"--duration {duration_s} must be positive (seconds)")
    sc = SCENARIOS[scenario]
    duration = sc.duration_s if duration_s is None else duration_s
    if calibration is not None and (param_error or truth_error):
        raise ValueError("--calibration (the user's file) and --param-error/--truth-error (drawn ones) exclude "
                         "each other")
    cfgs = [lockstep.RunConfig(scenario=scenario, controller=c, seed=seed, duration_s=duration,
                               param_error=param_error, truth_error=truth_error, keep_series=keep_series,
                               plant_file=plant, excitation=excitation, plant_options=dict(plant_options or {}),
                               core=core, calibration=_user_calibration(calibration, c, plant or sc.plant),
                               gains=dict((gains or {}).get(c, {})))
            for c in controllers]
    if progress is None:
        progress = sys.stderr.isatty()
    bar = _Bar(list(controllers), f"{scenario:5s}", progress)
    jobs = jobs or min(len(cfgs), os.cpu_count() or 1)
    results: dict[str, dict] = {}
    also: dict[str, dict] = {}
    if jobs <= 1:
        for cfg in cfgs:
            res = lockstep.run(cfg, progress=lambda f, c=cfg.controller: bar.update(c, f), also_s=also_s)
            results[cfg.controller] = res.summary()
            also[cfg.controller] = {d: r.summary() for d, r in res.also.items()}
            bar.update(cfg.controller, 1.0, force=True)
    else:
        from host_tools.sim.campaign import dask_unordered
        # one profile for every controller: computed once here, inherited by the forked workers
        lockstep.memoize_excitation(cfgs[0])
        for _, (name, summary, al) in dask_unordered(_worker, [(c, also_s) for c in cfgs], workers=jobs):
            results[name] = summary
            also[name] = al
            bar.update(name, 1.0, force=True)
    bar.close()
    doc = assemble(scenario, seed, duration, param_error, [(c, results[c]) for c in controllers],
                   truth_error=truth_error)
    doc["plant"] = plant or sc.plant
    doc["core"] = core
    if calibration is not None:
        doc["calibration"] = calibration_file or "given"
    if also_s:
        doc["also"] = {}
        for d in also_s:
            sub = assemble(scenario, seed, d, param_error, [(c, also[c][d]) for c in controllers],
                           truth_error=truth_error)
            doc["also"][d] = {**sub, "plant": doc["plant"], "core": core}
    return doc


def _user_calibration(cal: dict[str, float] | None, controller: str, plant: str) -> dict[str, float] | None:
    """A user's calibration for one controller: a baseline keeps its commissioned [controller.<law>] gains
    (its own, as without --calibration); lockstep adds a -paper variant's overrides."""
    if cal is None:
        return None
    from firmware.laws import INTEGRAL_LAWS
    from sim_target.params import load_plant
    tables = load_plant(plant).controller_law
    base = tables.get(INTEGRAL_LAWS.get(controller, ""), {})  # flci/rfci start from flc's/rfc's gains
    return {**cal, **base, **tables.get(controller, {})}


def assemble(scenario: str, seed: int, duration: float, param_error: float,
             runs: Sequence[tuple[str, dict]], truth_error: float = 0.0) -> dict:
    """Build the design.md JSON document from per-run summaries (order preserved)."""
    doc: dict = {"scenario": scenario, "seed": seed, "duration_s": duration, "param_error": param_error,
                 "truth_error": truth_error, "excitation": {}, "controllers": {}}
    spray: dict = {}
    for name, s in runs:
        doc["excitation"] = s["excitation"]
        if "window" in s:  # every figure's window; a short run's note says why it is not the standard one
            doc["window"] = {**s["window"], "standard": not s["window"]["note"]}
        doc["controllers"][name] = {**s["metrics"], "kind": KIND.get(name, "")}
        if s.get("spray") is not None:
            spray[name] = s["spray"]
        if "series" in s:
            doc.setdefault("series", {})[name] = s["series"]
    if spray:
        doc["spray"] = spray
    doc["ranking"] = ranking(doc["controllers"])
    if scenario in PAPER_TABLES:
        doc["paper"] = PAPER_TABLES[scenario]  # the paper's measured figures, to set beside (not comparable 1:1)
    return doc


def strongest_fair(controllers: dict) -> str | None:
    """The fair baseline with the smallest Me among those whose run passes the quality verdict (an oscillating,
    limit-cycling or SAFE run is no baseline to beat); None when none ran or none passed."""
    ok = [n for n in FAIR_BASELINES if n in controllers and controllers[n].get("verdict", "ok") == "ok"]
    return min(ok, key=lambda n: controllers[n]["Me_deg"]) if ok else None


def ranking(controllers: dict) -> dict:
    """Best passing run, the strongest fair baseline and every law's Me against it."""
    ranked = [n for n in controllers if n not in ("rigid", "passive") and controllers[n].get("verdict", "ok") == "ok"]
    out: dict = {"best": min(ranked, key=lambda n: controllers[n]["Me_deg"]) if ranked else None,
                 "strongest_fair": strongest_fair(controllers), "ratio_to_strongest_fair": {}}
    sf = out["strongest_fair"]
    if sf is not None:
        ref = controllers[sf]["Me_deg"]
        out["ratio_to_strongest_fair"] = {n: m["Me_deg"] / ref for n, m in controllers.items()
                                          if n not in ("rigid", "passive")}
    return out


def table(doc: dict) -> str:
    """The paper-style table (Tables 2 and 3) as text, true and measured error, saturation and its kind."""
    err = (f"param error +/-{100 * doc['param_error']:.0f} % about the data sheet" if doc.get("param_error") else
           f"truth error +/-{100 * doc['truth_error']:.0f} % about the truth" if doc.get("truth_error") else
           f"calibration {doc['calibration']}" if doc.get("calibration") else "data-sheet calibration")
    head = f"scenario {doc['scenario']}"
    if doc.get("plant"):
        head += f"  plant {doc['plant']}"
    if doc.get("excitation", {}).get("name"):
        head += f"  excitation {doc['excitation']['name']}"
    lines = [f"{head}  seed {doc['seed']}  duration {doc['duration_s']:.1f} s  {err}  roll max "
             f"{doc['excitation'].get('roll_max_deg', float('nan')):.2f} deg",
             f"{'controller':10s} {'Me/deg':>8s} {'mu/deg':>8s} {'sigma/deg':>9s} {'rms/deg':>8s} {'sat/%':>6s}"
             f" {'>50ms':>5s} {'LC':>3s} {'u Hz':>5s} {'osc Hz':>6s} {'verdict':>11s}   measured: {'Me':>7s} "
             f"{'mu':>7s} {'sigma':>7s}   kind"]
    for name, m in doc["controllers"].items():
        ms = m["measured"]
        lc = "yes" if m.get("limit_cycle") else "no"
        osc = f"{m['osc_hz']:6.2f}" if m.get("oscillating") else f"{'-':>6s}"
        lines.append(f"{name:10s} {m['Me_deg']:8.3f} {m['mu_deg']:8.3f} {m['sigma_deg']:9.3f} {m['rms_deg']:8.3f} "
                     f"{m['sat_pct']:6.1f} {m.get('sat_episodes', 0):5d} {lc:>3s} {m.get('u_dom_hz', 0.0):5.2f} {osc} "
                     f"{m.get('verdict', ''):>11s}   {'':9s} {ms['Me_deg']:7.3f} {ms['mu_deg']:7.3f} "
                     f"{ms['sigma_deg']:7.3f}   {m.get('kind', '')}")
    w = doc.get("window")
    if w:
        lines.insert(1, f"window {w['start_s']:.1f}-{w['end_s']:.1f} s (every figure)"
                     + (f"  SHORT RUN: {w['note']}" if w["note"] else ""))
    rk = doc.get("ranking") or ranking(doc["controllers"])
    if rk["best"] is not None:
        sf = rk["strongest_fair"]
        ratios = ", ".join(f"{n} {r:.2f}x" for n, r in rk["ratio_to_strongest_fair"].items())
        lines.append(f"best passing run (smallest Me, verdict ok): {rk['best']}; strongest fair baseline: {sf}"
                     + (f" (Me ratio to it: {ratios})" if sf else ""))
        lines.append("LC = limit cycle (saturated, command dominated above 2 Hz); >50ms = saturation episodes longer "
                     "than 50 ms; osc Hz = a persistent spectral line in the command or the roll error "
                     "(docs/control_quality.md): an oscillating run fails whatever its Me")
    tipped = [(n, m["tips"]) for n, m in doc["controllers"].items() if m.get("tips")]
    if tipped:
        lines.append(f"field yardsticks (tip height vs target, per tip L/R): {'RMS/cm':>13s} {'f10/%':>11s} "
                     f"{'f25/%':>11s} {'hockley':>11s}")
        for n, tp in tipped:
            lt, rt = tp["left"], tp["right"]
            lines.append(f"{n:10s} {'':38s} {lt['rms_cm']:6.2f} {rt['rms_cm']:6.2f} {100 * lt['f10']:5.1f} "
                         f"{100 * rt['f10']:5.1f} {100 * lt['f25']:5.1f} {100 * rt['f25']:5.1f} "
                         f"{lt['hockley']:5.1f} {rt['hockley']:5.1f}")
    if doc.get("paper"):
        pp = doc["paper"]
        lines.append(f"paper, {pp['table']} (measured on its machine, beside these): Me/deg "
                     + ", ".join(f"{n} {v}" for n, v in pp["Me_deg"].items()))
    if "spray" in doc:
        keys = ("L4", "L3", "L2", "R2", "R3", "R4")
        lines.append("spray CV/% " + " ".join(f"{k:>6s}" for k in keys))
        for name, s in doc["spray"].items():
            lines.append(f"{name:10s} " + " ".join(f"{s['cv_pct'][k]:6.1f}" for k in keys))
        cv = (doc.get("paper") or {}).get("table4_cv_pct")
        for name, row in (cv or {}).items():
            lines.append(f"{'paper ' + name:10s} " + " ".join(f"{row[k]:6.1f}" for k in keys))
    return "\n".join(lines)


def write_json(doc: dict, path: str) -> None:
    """Atomic (``firmware.files``): a reader never sees half a result."""
    atomic_write_json(path, doc, indent=1)
