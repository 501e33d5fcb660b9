"""The cross-checks' measured tables for docs/safety.md 4.9 (issue 23 items 8, 9).

    boom-sim faults --only <the cross-check cases> --plant field --core py --json out/faults_xchk_field_py.json
    python -m host_tools.sim.xcheck_report --nominal --write docs/safety.md out/faults_xchk_*.json

Each file is one machine and core, named ``faults_xchk_<machine>_<core>[.<rerun>].json`` (a rerun's cases replace
the same cases of the plain file); a row per cross-check case
(``XCHECK_CASES``): the matrix's reaction (SAFE after the fault became detectable, host_tools/sim/fault_cases.py
XT_LIE_MIN_M for the tips, the injection for the IMU) and the lowest true tip after the injection. With
``--nominal`` (about 6 min) the false-trip margins too: fault-free lockstep runs (``NOMINAL``: every shipped
machine on its matrix terrain, other seeds, the other terrain classes and excitations), the largest residual of
each cross-check (``sup.peak_xt_lie``, ``sup.peak_xi``) against its bound.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys

XCHECK_CASES = ("tip_left_slow_lie", "tip_right_slow_lie", "tip_right_slow_lie_short", "tip_left_fast_lie",
                "imu_roll_frozen_valid", "imu_rate_frozen_valid", "imu_rate_scale", "imu_rate_scale_half",
                "imu_rate_bias_5mrad", "imu_rate_bias_neg_5mrad", "imu_rate_drift", "imu_roll_drift",
                "imu_roll_drift_neg")
BEGIN = ("<!-- BEGIN XCHECK (python -m host_tools.sim.xcheck_report --nominal --write docs/safety.md "
         "out/faults_xchk_*.json) -->")
END = "<!-- END XCHECK -->"
# (machine, excitation or None for the matrix's, seed, seconds): the nominal runs of the margins table
NOMINAL = (("field", None, 1, 20.0), ("field", None, 2, 20.0), ("field", None, 3, 20.0), ("lab", None, 1, 20.0),
           ("lab", None, 2, 20.0), ("field24", "smooth", 1, 20.0), ("field24", "smooth", 2, 20.0),
           ("compact15", None, 1, 20.0), ("compact15", None, 2, 20.0), ("field", "slope", 1, 30.0),
           ("field24", "headland", 1, 30.0), ("field", "bench", 1, 30.0), ("field", "turn", 1, 20.0),
           ("field", "iso-rough-16", 1, 20.0), ("lab", "lab", 1, 20.0))
MARGINS = "\nFalse-trip margins (fault-free runs, the field scenario's terrain following, NRCDC):\n\n"
_MIN_TIP = re.compile(r"\(([-0-9.]+) m after the injection")


def _label(path: str) -> str:
    b = os.path.basename(path)
    m = re.match(r"faults_xchk_(.+?)_(py|c)(\.[^.]+)?\.json$", b)
    return f"{m.group(1)} {m.group(2)}" if m else b


def _pending(name: str, label: str) -> bool:
    """The case is pending on this machine in host_tools/sim/fault_cases.py now (its reason there)."""
    from host_tools.sim.fault_cases import CASES
    c = CASES.get(name)
    return c is not None and bool(c.pending or dict(c.pending_on).get(label.split()[0]))


def table(paths: list[str]) -> str:
    by: dict[str, dict] = {}  # files of one label merge, later ones win (a case rerun on its own)
    for p in sorted(paths, key=lambda q: (len(q), q)):
        with open(p, encoding="utf-8") as fh:
            by.setdefault(_label(p), {}).update({c["name"]: c for c in json.load(fh)["cases"]})
    order = {"field": 0, "field24": 1, "lab": 2, "compact15": 3}
    cols = sorted(by.items(), key=lambda kv: (order.get(kv[0].split()[0], 9), not kv[0].endswith(" py"), kv[0]))
    out = ["| case | " + " | ".join(lab for lab, _ in cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for n in XCHECK_CASES:
        cells = []
        for lab, cases in cols:
            c = cases.get(n)
            if c is None:
                cells.append("-")
                continue
            m = _MIN_TIP.search(c.get("detail", ""))
            pend = _pending(n, lab)
            r = c.get("reaction_ms")
            cells.append(f"{'pass' if c['passed'] else ('pending' if pend else 'FAIL')} {c['mode']} "
                         f"{'-' if r is None else f'{r:.0f} ms'}" + (f", tip {float(m.group(1)):.2f} m" if m else ""))
        out.append(f"| `{n}` | " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def nominal_table(runs=NOMINAL) -> str:
    """Fault-free runs (the field scenario, NRCDC, the Python core): each cross-check's peak against its bound."""
    from firmware.params import PARAM_TABLE
    from host_tools.sim.fault_kit import MACHINE_TERRAIN
    from sim_target import lockstep as L
    tt, ti = PARAM_TABLE["xchk_tip_tol_m"].default, PARAM_TABLE["xchk_imu_tol_rad"].default
    out = [f"| machine | excitation | seed | s | tip lie peak / {tt} m | IMU residual peak / {ti} rad | modes |",
           "|---|---|---|---|---|---|---|"]
    for machine, exc, seed, dur in runs:
        ex = exc or MACHINE_TERRAIN.get(machine)
        cfg = L.RunConfig("field", "nrcdc", seed=seed, duration_s=dur, plant_file=machine, excitation=ex)
        modes: dict[str, int] = {}
        with L.Rig(cfg) as rig:
            for _ in range(int(dur * 1000)):
                rig.step()
                m = rig.core.mode.name
                modes[m] = modes.get(m, 0) + 1
            sup = rig.core.sup
            lie, xi = sup.peak_xt_lie, sup.peak_xi
        md = ", ".join(f"{k} {v}" for k, v in modes.items())
        out.append(f"| {machine} | {ex or 'paddy (field)'} | {seed} | {dur:g} | {lie:.3f} ({tt / max(lie, 1e-9):.1f}x) "
                   f"| {xi:.4f} ({ti / max(xi, 1e-9):.1f}x) | {md} |")
    return "\n".join(out) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="the cross-checks' measured table (docs/safety.md 4.9)")
    ap.add_argument("json", nargs="+", help="boom-sim faults --json files, faults_xchk_<machine>_<core>.json")
    ap.add_argument("--write", metavar="MD", help="rewrite MD between its BEGIN/END XCHECK markers")
    ap.add_argument("--nominal", action="store_true", help="add the false-trip margins of the nominal runs (~6 min)")
    a = ap.parse_args(argv)
    t = table(a.json)
    if a.nominal:
        t += MARGINS + nominal_table()
    if not a.write:
        sys.stdout.write(t)
        return 0
    with open(a.write, encoding="utf-8") as fh:
        text = fh.read()
    from firmware.files import atomic_write_text, marked_span
    try:
        i, j = marked_span(text, BEGIN, END, a.write)
    except ValueError as e:
        print(e, file=sys.stderr)
        return 1
    k = text.find(MARGINS, i, j)
    if not a.nominal and k >= 0:  # the margins table kept as it was measured (--nominal re-measures it)
        t += text[k:j]
    atomic_write_text(a.write, text[:i] + "\n" + t + text[j:])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
