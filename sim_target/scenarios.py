"""The SIL scenarios of ``boom-sim compare``: plant set, excitation, reference and the metric window."""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass(frozen=True)
class Scenario:
    name: str
    plant: str  # parameter set in sim_target/data
    duration_s: float
    reference: str  # core.set_reference kind
    reference_args: dict = field(default_factory=dict)
    settle_s: float = 0.0  # metrics start here (field) ...
    last_periods: int = 0  # ... or over the last N reference periods (lab, as the paper's Table 2)
    spray: bool = False

    def window(self, duration_s: float) -> tuple[float, float]:
        """Metric window (start_s, end_s) for a run of ``duration_s``."""
        if self.last_periods:
            period = 2 * math.pi / self.reference_args["freq_rad_s"]
            return max(0.0, duration_s - self.last_periods * period), duration_s
        return min(self.settle_s, 0.5 * duration_s), duration_s


SCENARIOS: dict[str, Scenario] = {
    # The paper's bench test: x1d = 0.05 sin(t) rad on the 28 m boom, platform roll from the 6-DOF table;
    # indices over the last three periods after the system settles (Table 2). 8 periods as in model_notes.
    "lab": Scenario("lab", "lab", duration_s=8 * 2 * math.pi, reference="sine",
                    reference_args={"amplitude_rad": 0.05, "freq_rad_s": 1.0}, last_periods=3),
    # The paper's field test: 12 m sprayer at 4 km/h in a paddy field, terrain following (Table 3, Table 4).
    "field": Scenario("field", "field", duration_s=60.0, reference="terrain", settle_s=10.0, spray=True),
}
