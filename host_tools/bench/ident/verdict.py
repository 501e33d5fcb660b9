"""Is an identified calibration usable? ``verdict``: the parameters the law depends on within their target
intervals, no profiled nuisance on the edge of its grid; otherwise which measurement would help.

NRCDC (eq. 27) uses theta4, theta5, theta6 in the pressure loop and I_P in the x3 scaling; theta1..3 and
the observers' bounds only set the disturbance estimate's starting point (the FTDO absorbs their error),
so they are reported, not judged. Each estimate's std is split into parts (``Estimate.parts``): the
regression's own (it shrinks as 1/sqrt(run length): a longer run helps), each profiled nuisance (the dead
volume: more hold positions over the stroke, or measure it and give --dead-volume-cm3; the IMU delay:
check the IMU's timing), and the Coulomb pre-filter spread (more joint motion per friction reversal: a
larger amplitude). The largest part names the advice.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .fit import Z95, Identification

LAW_PARAMS = ("theta4", "theta5", "theta6", "i_p_kgm2")
TARGET_REL_CI95 = 0.05    # the target: +-5 % (95 %) on each law parameter

ADVICE = {
    "regression": "a longer run",
    "dead_volume_add_m3": "more hold positions over the stroke (--steps-deg), or a measured dead volume "
                          "(--dead-volume-cm3)",
    "imu_delay_s": "check the IMU's timing against the CAN channels (its latency is poorly determined)",
    "coulomb_eps_rad_s": "a larger excitation amplitude (friction poorly determined)",
    "coulomb_prefilter": "a larger excitation amplitude (more joint motion between friction reversals)",
}
WHY = {
    "regression": "the fit's own noise",
    "dead_volume_add_m3": "the dead volume",
    "imu_delay_s": "the IMU delay",
    "coulomb_eps_rad_s": "the friction shape",
    "coulomb_prefilter": "the friction model's pre-filter",
}


@dataclass
class Verdict:
    usable: bool
    rel_ci95: dict[str, float]
    weak: dict[str, str] = field(default_factory=dict)      # parameter -> why it is weak
    edges: dict[str, str] = field(default_factory=dict)     # nuisance -> its grid-edge message
    advice: list[str] = field(default_factory=list)
    duration_factor: float = 1.0   # run length that would bring the regression parts to target, x the run's

    def lines(self, target: float = TARGET_REL_CI95) -> list[str]:
        head = ", ".join(f"{k} +-{100 * v:.1f} %" for k, v in self.rel_ci95.items())
        if self.usable:
            return [f"verdict: usable (95 % intervals {head}; target +-{100 * target:.0f} %)"]
        out = [f"verdict: NOT usable (95 % intervals {head}; target +-{100 * target:.0f} %)"]
        out += [f"  weak: {k}: {v}" for k, v in self.weak.items()]
        out += [f"  edge: {v}" for v in self.edges.values()]
        out += [f"  would help: {a}" for a in self.advice]
        return out

    def to_json(self) -> dict:
        return {"usable": self.usable, "rel_ci95": self.rel_ci95, "weak": self.weak, "edges": self.edges,
                "advice": self.advice, "duration_factor": self.duration_factor}


def verdict(res: Identification, target: float = TARGET_REL_CI95, duration_s: float | None = None) -> Verdict:
    """Judge ``res`` (see the module doc). ``duration_s`` (the run's length) turns the advice for a longer
    run into seconds."""
    if not 0 < target < 1:
        raise ValueError(f"target relative interval must be in (0, 1), got {target}")
    rel, weak, advice = {}, {}, []
    factor = 1.0
    for k in LAW_PARAMS:
        e = res.estimates[k]
        r = Z95 * e.std / abs(e.value) if e.value else math.inf
        rel[k] = r
        if r <= target:
            continue
        parts = e.parts or {"regression": e.std}
        main = max(parts, key=parts.get)
        share = parts[main] ** 2 / max(e.std ** 2, 1e-300)
        weak[k] = f"+-{100 * r:.1f} %, {100 * share:.0f} % of its variance from {WHY.get(main, main)}"
        if main == "regression":
            # other parts stay; the regression's shrinks as 1/sqrt(T)
            rest = sum(v * v for n, v in parts.items() if n != "regression")
            room = (target * abs(e.value) / Z95) ** 2 - rest
            factor = max(factor, parts["regression"] ** 2 / room if room > 0 else math.inf)
        if ADVICE.get(main, main) not in advice:
            advice.append(ADVICE.get(main, main))
    edges = dict(res.options.get("grid_edges", {}))
    if edges:
        advice.append("a run that moves the joint over more of the stroke (the profiled nuisances left their "
                      "grids)" if "dead_volume_add_m3" in edges else "check the sensors' timing and the friction")
    if "regression" in [max((res.estimates[k].parts or {"regression": 1}), key=(res.estimates[k].parts or
                                                                                {"regression": 1}).get)
                        for k in weak]:
        i = advice.index(ADVICE["regression"])
        if math.isfinite(factor) and duration_s:
            advice[i] = f"a longer run: about {math.ceil(factor * duration_s / 10) * 10:.0f} s (--duration)"
        elif not math.isfinite(factor):
            advice[i] = "a longer run will not do: the other parts alone exceed the target"
    return Verdict(not weak and not edges, rel, weak, edges, advice, factor)
