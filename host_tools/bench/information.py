"""Information checked while recording: is the run long enough for theta4..6 and I_P?

``InformationCheck`` is called by ``ExciteSession`` when the plan's excitation ends (the hold loop still
holds the boom). It reads the recording so far (the seam log, flushed), identifies from it exactly as
``boom-bench identify`` will (host_tools.bench.identify: the regressors' information matrix, the effective
sample size and the profiled nuisances give each interval) and judges it (host_tools.bench.ident.verdict).
If a law parameter is weak *because of the regression's own noise*, the run is extended by a continuation
plan (same machine-sized plan, a new PRBS seed, no settle): the interval shrinks as 1/sqrt(run length),
so the extension is the verdict's ``duration_factor`` with 20 % margin, up to ``max_total_s``. A parameter
weak for another reason (the dead volume, a nuisance on its grid's edge) is not helped by a longer run:
the check says so and stops. Every check prints one block on the console: what is weak and why.

In the lockstep SIL the world waits for the check. On a real bus the 1 kHz loop cannot wait for a fit of
several seconds, so ``boom-bench excite`` on a bus checks after the run and prints the advice instead.
"""

from __future__ import annotations

import dataclasses
import math
import os
import sys

from host_tools.bench import excite

MAX_EXTENSIONS = 3


class InformationCheck:
    def __init__(self, seam_path: str, target: float = 0.05, max_total_s: float = 180.0, echo=None,
                 calibration: dict | None = None) -> None:
        self.seam_path = seam_path
        self.target = target
        self.max_total_s = max_total_s
        self.echo = echo or (lambda s: print(s, file=sys.stderr))
        self.calibration = calibration
        self.history: list[dict] = []
        self.last = None   # (Identification, Verdict) of the last check

    def __call__(self, plan: excite.Plan, elapsed_s: float, flush) -> excite.Plan | None:
        from host_tools.bench.ident.recording import recording_from_seam
        from host_tools.bench.ident.verdict import verdict
        from host_tools.bench.identify import IdentificationError, identify
        flush()
        try:
            rec, base = recording_from_seam(self.seam_path)
            if self.calibration:
                base = {**base, **self.calibration}
            res = identify(rec, base)
        except IdentificationError as e:
            self.echo(f"information check after {elapsed_s:.0f} s: cannot identify yet ({e})")
            self.history.append({"elapsed_s": elapsed_s, "error": str(e)})
            return None
        v = verdict(res, self.target, rec.duration_s)
        self.last = (res, v, rec.duration_s)
        self.history.append({"elapsed_s": elapsed_s, **v.to_json()})
        self.echo(f"information check after {elapsed_s:.0f} s of excitation:")
        for line in v.lines(self.target):
            self.echo("  " + line)
        if v.usable:
            return None
        only_length = all("the fit's own noise" in why for why in v.weak.values()) and not v.edges
        if not only_length or not math.isfinite(v.duration_factor):
            self.echo("  a longer run would not bring it to target: not extending")
            return None
        if len(self.history) > MAX_EXTENSIONS or elapsed_s >= self.max_total_s - 1.0:
            self.echo(f"  run limit reached ({self.max_total_s:.0f} s, {MAX_EXTENSIONS} extensions): not extending")
            return None
        extra = (1.2 * v.duration_factor - 1.0) * rec.duration_s
        extra = min(max(10.0 * math.ceil(extra / 10.0), 10.0), self.max_total_s - elapsed_s)
        self.echo(f"  extending the run by {extra:.0f} s (limit {self.max_total_s:.0f} s)")
        return dataclasses.replace(plan, duration_s=extra, settle_s=0.0, seed=plan.seed + 101 * len(self.history))


def seam_path(log_dir: str) -> str:
    return os.path.join(log_dir, "seam.bin")


PROBE_S = 10.0
Z99 = 2.576
# the excursion's extreme over a run, in sigmas of the probe's (the SIL's 24 m boom tipped 0.4 m, 4.3 sigma,
# below its level height with 2.6-sigma sizing and hit the tip_min_m limit)
EXCURSION_SIGMAS = 4.5
PROBE_SCALE = (0.25, 4.0)     # the probe rescales the amplitude at most this much either way
PRESSURE_MARGIN = 0.10        # of Ps - Pr at each end: the band the rescaled run's 1..99 % pressures may use


class ProbeThenCheck:
    """The excitation's amplitude from a probe, then the information check (the ``extend`` hook).

    The plan's amplitude comes from a linear 1-DOF prediction (host_tools.bench.design), which knows
    neither the pendulum mount nor the orifice's saturation: in the SIL it put the joint rate 2x high and
    it cannot bound the pressures. So the run starts with a ``PROBE_S`` probe at the hold position with
    that amplitude; from its recording (joint-rate RMS, 1 % and 99 % chamber pressures) the amplitude is
    rescaled to the joint-rate target, within [Pr, Ps] less ``PRESSURE_MARGIN`` (the pressure swing is
    taken to scale with the amplitude: an upper bound, the orifice saturates), within the valve range; then
    the main plan runs (no settle), then the information check (``check``) may extend it."""

    def __init__(self, seam_path: str, main: excite.Plan, calib: dict, rate_target_rad_s: float,
                 check: InformationCheck | None = None, echo=None, usable_rad: float | None = None) -> None:
        self.seam_path = seam_path
        self.main = main
        self.usable_rad = usable_rad   # the design's usable joint range (the staircase is resized with it)
        self.calib = calib
        self.rate_target = rate_target_rad_s
        self.check = check
        self.echo = echo or (lambda s: print(s, file=sys.stderr))
        self.phase = "probe"
        self.probe: dict = {}

    @property
    def first(self) -> excite.Plan:
        return dataclasses.replace(self.main, duration_s=PROBE_S, steps_rad=(0.0,))

    def __call__(self, plan: excite.Plan, elapsed_s: float, flush) -> excite.Plan | None:
        if self.phase != "probe":
            return self.check(plan, elapsed_s, flush) if self.check is not None else None
        self.phase = "main"
        flush()
        self.probe = measure_probe(self.seam_path, self.calib)
        k = rescale(self.probe, self.calib, self.rate_target, plan.amplitude_v, plan.u_limit_v,
                    0.5 * self.usable_rad if self.usable_rad else None)
        amp = round(plan.amplitude_v * k["factor"], 3)
        self.probe.update(k, amplitude_v=amp)
        # the staircase and the abort limit for the rescaled excursion (measured, times the factor)
        sz = self.probe["z_std"] * k["factor"]
        kw = {}
        if self.usable_rad:
            step = max(0.5 * self.usable_rad - EXCURSION_SIGMAS * sz, 0.0)
            steps = (0.0, step, -step, 0.0) if step > 0.005 else (0.0,)
            kw = {"steps_rad": tuple(round(x, 4) for x in steps),
                  "angle_limit_rad": round(min(max(1.3 * step, step + 5.0 * sz + 0.01), 0.2), 4)}
        out = dataclasses.replace(self.main, amplitude_v=amp, settle_s=0.0, **kw)
        self.echo(f"probe ({PROBE_S:g} s at {plan.amplitude_v:.2f} V): joint rate RMS {self.probe['zd_rms']:.3f} "
                  f"rad/s, excursion RMS {math.degrees(self.probe['z_std']):.2f} deg, pressures A "
                  f"{self.probe['pa'][0] / 1e6:.2f}..{self.probe['pa'][2] / 1e6:.2f}, B {self.probe['pb'][0] / 1e6:.2f}.."
                  f"{self.probe['pb'][2] / 1e6:.2f} MPa (1..99 %); amplitude x{k['factor']:.2f} -> {amp:.2f} V (bound "
                  f"by {k['binding']}); hold offsets +-{math.degrees(max(out.steps_rad)):.2f} deg, abort beyond "
                  f"+-{math.degrees(out.angle_limit_rad):.2f} deg")
        return out


def measure_probe(seam: str, calib: dict) -> dict:
    """Joint-rate RMS and the chamber pressures' 1/99 % of the recording so far (the probe)."""
    import numpy as np

    from host_tools import dsp
    from host_tools.bench.ident.fit import geometry, stroke_to_joint
    from host_tools.bench.ident.recording import recording_from_seam
    rec, base = recording_from_seam(seam)
    g = geometry({**base, **calib})
    fs = 1.0 / rec.dt_s
    z = stroke_to_joint(dsp.zero_phase_lowpass(rec.stroke_m, fs, 20.0), g)[0]
    zd = dsp.derivative(z, rec.dt_s)
    sl = slice(int(1.0 * fs), None)      # the first second: the excitation's taper in
    pa = rec.p_a_pa - float(base.get("p_a_offset_pa", 0.0))
    pb = rec.p_b_pa - float(base.get("p_b_offset_pa", 0.0))
    return {"zd_rms": float(np.std(zd[sl])), "z_std": float(np.std(z[sl])), "pa": tuple(float(x) for x in np.percentile(pa[sl], [1, 50, 99])),
            "pb": tuple(float(x) for x in np.percentile(pb[sl], [1, 50, 99])), "ps_pa": g["ps_pa"], "pr_pa": g["pr_pa"]}


def rescale(probe: dict, calib: dict, rate_target: float, amp: float, u_limit: float,
            tilt_max_rad: float | None = None) -> dict:
    """The amplitude factor from a probe (see ProbeThenCheck) and which bound set it; ``tilt_max_rad``: the
    largest joint excursion the stroke and the tips' ground clearance allow (EXCURSION_SIGMAS of it)."""
    ps, pr = probe["ps_pa"], probe["pr_pa"]
    lo, hi = pr + PRESSURE_MARGIN * (ps - pr), ps - PRESSURE_MARGIN * (ps - pr)
    bounds = {"joint-rate target": rate_target / max(probe["zd_rms"], 1e-9),
              "valve range": u_limit / amp}
    if tilt_max_rad is not None and probe.get("z_std", 0.0) > 0:
        bounds["excursion"] = tilt_max_rad / (EXCURSION_SIGMAS * probe["z_std"])
    for name, (p1, p50, p99) in (("pressure A", probe["pa"]), ("pressure B", probe["pb"])):
        down, up = max(p50 - p1, 1.0), max(p99 - p50, 1.0)
        bounds[name] = max(min((p50 - lo) / down, (hi - p50) / up), 0.0)
    binding = min(bounds, key=bounds.get)
    f = min(max(bounds[binding], PROBE_SCALE[0]), PROBE_SCALE[1])
    if f == PROBE_SCALE[1] and bounds[binding] > f:
        binding = f"the probe's limit x{PROBE_SCALE[1]:g}"
    return {"factor": f, "binding": binding, "bounds": bounds}
