"""The verdict table every report opens with: each check, its figure beside its limit, pass or fail, and
what to do about a failure. One shape for compare, faults and identification (text, Markdown, JSON).

A row: {"check", "figure", "limit", "passed", "window", "action"}; ``passed`` None is a note (says
something about the figures, e.g. a short window, but fails nothing).
"""

from __future__ import annotations

# issue 13's targets (host_tools.sim.robust uses the same): NRCDC Me against the best fair baseline
RATIO_TARGET = {"field": 0.7, "lab": 1.0}
SAT_PCT_MAX = 5.0
REFERENCES = ("rigid", "passive")


def row(check: str, figure: str, limit: str, passed: bool | None, action: str = "", window: str = "") -> dict:
    return {"check": check, "figure": figure, "limit": limit, "passed": passed, "window": window,
            "action": "" if passed else action}


def compare_verdict(doc: dict) -> dict:
    """Rows for a ``boom-sim compare`` document."""
    w = doc.get("window") or {}
    win = f"{w['start_s']:.1f}-{w['end_s']:.1f} s" if w else f"0-{doc.get('duration_s', 0):.1f} s"
    rows = []
    if w.get("note"):
        rows.append(row("standard metric window", win, "the scenario's standard window", None,
                        f"{w['note']}; run the default --duration for figures comparable with the README's", win))
    rerun = f"boom-sim compare --scenario {doc['scenario']} --seed {doc['seed']} --report DIR"
    for name, m in doc["controllers"].items():
        if name in REFERENCES:
            continue
        # the paper's forms are shown to fail where they do (docs/control_quality.md): notes, not failures
        judge = (lambda ok: ok) if not name.endswith("-paper") else (lambda ok: None if not ok else True)
        safe_ms = (m.get("modes") or {}).get("SAFE", 0)
        rows.append(row(f"{name}: no SAFE", f"{safe_ms} ms SAFE", "0 ms", judge(safe_ms == 0),
                        f"the supervisor latched SAFE: the faults are in the JSON (controllers.{name}.modes, monitor); "
                        f"check the calibration with `boom-bench calibration check FILE` and rerun `{rerun}`", win))
        rows.append(row(f"{name}: valve saturation", f"{m['sat_pct']:.1f} %", f"<= {SAT_PCT_MAX:g} %",
                        judge(m["sat_pct"] <= SAT_PCT_MAX),
                        "the law asks for more than the valve gives: lower k3 (docs/control_quality.md) or "
                        "check u_max_v and theta4 (identify the valve gain: boom-bench identify)", win))
        rows.append(row(f"{name}: no limit cycle", "yes" if m.get("limit_cycle") else "no", "no",
                        judge(not m.get("limit_cycle")),
                        "saturated and dominated above 2 Hz: lower k3 or f32_comp (an over-estimated theta5 "
                        "over-compensates f32: docs/control_quality.md), then compare again", win))
    c = doc["controllers"]
    base = [n for n in c if n not in REFERENCES and n != "nrcdc" and not n.endswith("-paper")]
    if "nrcdc" in c and base:
        best = min(base, key=lambda n: c[n]["Me_deg"])
        ratio = c["nrcdc"]["Me_deg"] / c[best]["Me_deg"] if c[best]["Me_deg"] > 0 else float("inf")
        target = RATIO_TARGET.get(doc["scenario"], 1.0)
        rows.append(row(f"NRCDC Me against the best fair baseline ({best})",
                        f"{c['nrcdc']['Me_deg']:.3f} / {c[best]['Me_deg']:.3f} deg = {ratio:.2f}x",
                        f"<= {target:g}x", ratio <= target,
                        "the model is off: identify the machine (`boom-bench identify`), then compare with "
                        "`--calibration FILE`; `make robust` shows whether it is this seed's draw", win))
    return {"passed": all(r["passed"] is not False for r in rows), "rows": rows}


def faults_verdict(cases: list[dict]) -> dict:
    # a pending case (issue 23: judged, its fix not yet merged) that fails is a note, not a failure
    rows = [row(c["name"], f"{c.get('mode', '-')}, reaction {c.get('reaction_ms')} ms", "the case's expected "
                "mode and reaction", None if c.get("pending") and not c["passed"] else bool(c["passed"]),
                f"{c.get('detail', '')}: rerun it alone with `boom-sim faults --only {c['name']} --json -`")
            for c in cases]
    return {"passed": all(r["passed"] is not False for r in rows), "rows": rows}


def identify_verdict(v, target: float, next_lines: list[str] = ()) -> dict:
    """Rows for ``boom-bench identify``: each law parameter's 95 % interval beside the target; a failure's
    action is the next command (identify_cli.next_commands) or the verdict's advice."""
    advice = "; ".join(next_lines) or "; ".join(getattr(v, "advice", []) or [])
    rows = [row(f"{k}: 95 % interval", f"+-{100 * r:.1f} %", f"<= +-{100 * target:g} %", r <= target,
                (v.weak.get(k, "") + (": " if v.weak.get(k) else "") + advice), "the excitation record")
            for k, r in v.rel_ci95.items()]
    for k, msg in v.edges.items():
        rows.append(row(f"{k}: inside its profiling grid", "on the edge", "inside", False, f"{msg}; {advice}"))
    return {"passed": bool(v.usable), "rows": rows}


def text(verdict: dict, title: str = "verdict") -> str:
    rows = verdict["rows"]
    if not rows:
        return f"{title}: nothing to judge"
    w = max(len(r["check"]) for r in rows)
    fw = max(len(r["figure"]) for r in rows)
    lines = [f"{title}: {'PASS' if verdict['passed'] else 'FAIL'}"]
    for r in rows:
        mark = "note" if r["passed"] is None else "pass" if r["passed"] else "FAIL"
        lines.append(f"  {mark:4s}  {r['check']:<{w}s}  {r['figure']:>{fw}s}  (limit {r['limit']})"
                     + (f"  [{r['window']}]" if r["window"] else ""))
        if r["action"]:
            lines.append(f"        -> {r['action']}")
    return "\n".join(lines)


def markdown(verdict: dict) -> str:
    out = [f"**Verdict: {'PASS' if verdict['passed'] else 'FAIL'}**", "",
           "| | check | figure | limit | window | what to do |", "|---|---|---|---|---|---|"]
    for r in verdict["rows"]:
        mark = "note" if r["passed"] is None else "pass" if r["passed"] else "**FAIL**"
        out.append(f"| {mark} | {r['check']} | {r['figure']} | {r['limit']} | {r['window']} | {r['action']} |")
    return "\n".join(out)
