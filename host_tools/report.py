"""Markdown reports with PNG plots, in the style of the paper's Figures 4, 5 and 8 and Table 4."""

from __future__ import annotations

import math
import os

import matplotlib

from firmware.files import atomic_write_text

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

DEG = 180.0 / math.pi
COLOURS = {"nrcdc": "C3", "flc": "C0", "rfc": "C2", "vfpi": "C1", "rigid": "0.3", "passive": "0.6"}


def _save(fig, path: str) -> None:
    tmp = path + ".tmp.png"
    fig.savefig(tmp, dpi=110, bbox_inches="tight")
    plt.close(fig)
    os.replace(tmp, path)


def plant_differences(scenario: str) -> list[tuple[str, float, float]]:
    """(name, nominal, truth) for every plant parameter where the truth differs from the data sheet."""
    from sim_target.params import load_plant
    ps = load_plant(scenario)
    out = []
    for name in ps.nominal:
        a, b = getattr(ps.nominal, name), getattr(ps.truth, name)
        if a != b:
            out.append((name, a, b))
    return out


def write_compare_report(doc: dict, series: dict, out_dir: str) -> str:
    """Write ``report.md`` and its PNGs into ``out_dir``; return the Markdown path."""
    from host_tools.compare import table
    os.makedirs(out_dir, exist_ok=True)
    sc = doc["scenario"]
    figs: list[tuple[str, str]] = []
    names = [n for n in doc["controllers"] if n in series]
    active = [n for n in names if n not in ("rigid", "passive")]

    if active:  # Figure 4: tracking error of each controller
        fig, axes = plt.subplots(len(active), 1, figsize=(8, 1.9 * len(active)), sharex=True, squeeze=False)
        for ax, n in zip(axes[:, 0], active):
            s = series[n]
            ax.plot(s["t_s"], [e * DEG for e in s["err_true_rad"]], color=COLOURS.get(n, "k"), lw=0.8,
                    label=f"{n.upper()} true")
            ax.plot(s["t_s"], [e * DEG for e in s["err_meas_rad"]], color="k", lw=0.4, alpha=0.5,
                    label="measured")
            ax.set_ylabel("error / deg")
            ax.legend(loc="upper right", fontsize=7)
            ax.grid(alpha=0.3)
        axes[-1, 0].set_xlabel("time / s")
        fig.suptitle(f"{sc}: boom roll tracking error (cf. paper Fig. 4)")
        _save(fig, os.path.join(out_dir, "fig4_errors.png"))
        figs.append(("Tracking error per controller (paper Fig. 4)", "fig4_errors.png"))

    if names:  # Figure 5 / 8: boom angle against reference and chassis roll
        fig, ax = plt.subplots(figsize=(8, 3.2))
        ref = series[names[0]]
        ax.plot(ref["t_s"], [x * DEG for x in ref["phi_rad"]], color="0.5", lw=0.8, ls="--",
                label="chassis / platform roll")
        ax.plot(ref["t_s"], [x * DEG for x in ref["target_rad"]], color="k", lw=1.0, label="target")
        for n in names:
            s = series[n]
            ax.plot(s["t_s"], [x * DEG for x in s["beta_rad"]], color=COLOURS.get(n, None), lw=0.8, label=n)
        ax.set_xlabel("time / s")
        ax.set_ylabel("roll / deg")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, ncol=4)
        title = "boom roll against the reference (cf. paper Fig. 5)" if sc == "lab" else \
            "boom roll against chassis roll (cf. paper Fig. 8)"
        ax.set_title(f"{sc}: {title}")
        fname = "fig5_tracking.png" if sc == "lab" else "fig8_boom_vs_chassis.png"
        _save(fig, os.path.join(out_dir, fname))
        figs.append((title, fname))

    if "spray" in doc:  # Table 4 as a chart
        keys = ("L4", "L3", "L2", "R2", "R3", "R4")
        fig, ax = plt.subplots(figsize=(8, 3.2))
        sp = doc["spray"]
        w = 0.8 / max(1, len(sp))
        for i, (n, s) in enumerate(sp.items()):
            ax.bar([k + i * w for k in range(len(keys))], [s["cv_pct"][k] for k in keys], width=w,
                   color=COLOURS.get(n, None), label=n)
        ax.set_xticks([k + 0.4 - w / 2 for k in range(len(keys))], [f"{k[0]} {k[1]} m" for k in keys])
        ax.set_ylabel("CV of coverage / %")
        ax.axhline(10, color="k", lw=0.6, ls=":")
        ax.legend(fontsize=7)
        ax.set_title("spray deposition CV (cf. paper Table 4); dotted: 10 % inspection limit")
        _save(fig, os.path.join(out_dir, "table4_spray_cv.png"))
        figs.append(("Spray CV per position (paper Table 4)", "table4_spray_cv.png"))

    lines = [f"# boom-sim compare: {sc}", "",
             "Lockstep SIL: the plant and device emulators speak the real CAN frames and sbgECom bytes to the "
             "real drivers and the firmware core, on simulated time. 'True' error comes from the plant; "
             "'measured' is what the sensors saw.", "", "```", table(doc), "```", ""]
    try:
        diffs = plant_differences(sc)
    except Exception as exc:  # the report still has value without this section
        diffs = []
        lines += [f"(plant parameter comparison unavailable: {exc})", ""]
    lines += ["## How the plant differs from the controller's data sheet", "",
              "The controller is given the nominal (data-sheet) set; the plant runs its own truth, which is a "
              "2-DOF pendulum-and-boom model (the controller's model is the paper's 1-DOF eq. 14) and differs "
              "in these values:", "", "| parameter | nominal | truth | change |", "|---|---|---|---|"]
    for name, a, b in diffs:
        ch = f"{100 * (b - a) / a:+.0f} %" if a else "n/a"
        lines.append(f"| {name} | {a:.4g} | {b:.4g} | {ch} |")
    if doc.get("param_error"):
        lines += ["", f"With --param-error {doc['param_error']}: every controller parameter drawn up to "
                  f"+/-{100 * doc['param_error']:.0f} % off the values the plant's truth implies (seed {doc['seed']})."]
    lines.append("")
    for title, fname in figs:
        lines += [f"## {title}", "", f"![{title}]({fname})", ""]
    path = os.path.join(out_dir, "report.md")
    atomic_write_text(path, "\n".join(lines) + "\n")
    return path
