"""Issue 28 item 6: `boom-sim commission`, one rule and one budget for every law, on commissioning seeds only;
the held-out evaluation's ratios to the strongest fair baseline."""

from __future__ import annotations

import pytest

from firmware import calibration
from host_tools.sim import commission as C
from host_tools.sim.cli import main as boom_sim


def test_every_law_gets_the_same_rule_and_the_seeds_are_disjoint():
    assert set(C.GAINS) == {"nrcdc", "flc", "rfc", "flci", "rfci", "vfpi"}
    assert all(len(g) == 2 for g in C.GAINS.values())                 # the same number of knobs each
    assert not set(C.COMMISSION_SEEDS) & set(C.HELD_OUT_SEEDS) and len(C.HELD_OUT_SEEDS) >= 20
    from sim_target.excitation import TERRAIN_CLASSES
    for sc, exc in C.COMMISSION_EXCITATIONS.items():
        # seeded terrains only (held-out seeds draw new ones); the deterministic excitations are never seen
        assert set(exc) <= set(TERRAIN_CLASSES) | {"field", "lab"}
        assert set(C.HELD_OUT_EXCITATIONS[sc]) - set(exc) or sc == "lab"
    with pytest.raises(ValueError, match="held-out seeds"):
        C.commission("field", "flci", seeds=(3,))
    ok = {"Me_deg": 0.1, "sat_pct": 0.0, "verdict": "ok", "modes": {"ACTIVE": 10}}
    assert C.run_cost(ok) == pytest.approx(0.1)
    assert C.run_cost({**ok, "verdict": "oscillating"}) == pytest.approx(1.1)
    assert C.run_cost({**ok, "modes": {"INIT": 10}}) == pytest.approx(1.1)   # refused by the interlock
    assert C.run_cost({**ok, "sat_pct": 10.0}) == pytest.approx(0.6)


def test_commission_cli_writes_a_loadable_calibration_with_the_gains(tmp_path, capsys):
    out = tmp_path / "cal.toml"
    assert boom_sim(["commission", "--plant", "field", "--law", "flci", "--budget", "2", "--duration", "3",
                     "--seeds", "1001", "--excitations", "field", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "flci: k3 = " in text and "2 evaluations" in text
    cal = calibration.load(str(out))
    assert cal["k3"] in (160.0, 320.0) and cal["int_wi_rad_s"] == 1.0   # the start, or its first step


def test_readme_table_is_written_from_the_compare_and_heldout_documents():
    from host_tools.sim import readme_table as R
    ok = {"verdict": "ok"}
    doc = {"seed": 1, "duration_s": 60.0, "controllers": {
        "nrcdc": {"Me_deg": 0.07, **ok}, "flci": {"Me_deg": 0.10, **ok}, "flc": {"Me_deg": 0.05, "verdict": "oscillating"},
        "rigid": {"Me_deg": 5.0, **ok}}}
    text = R.make_sim_table({"field": doc})
    assert "**0.070**" in text and "0.050 (oscillating)" in text and "| flci | 0.70x |" in text
    held = {"plant": "field", "scenario": "field", "excitations": ["field"], "seeds": list(range(1, 21)),
            "summary": {"nrcdc": {"median_ratio": 0.8, "worst_ratio": 1.2, "failed_runs": 0, "runs": 20}}}
    assert "| field | field | 1-20 | nrcdc | 0.80x | 1.20x | 0/20 | - |" in R.heldout_rows([held])


def test_heldout_summary_median_worst_and_failed_runs_and_a_merge_of_split_seeds():
    def cell(seed, nr, fl, verdict="ok"):
        return {"seed": seed, "excitation": "field", "Me_deg": {"nrcdc": nr, "flci": fl},
                "verdict": {"nrcdc": verdict, "flci": "ok"}, "strongest_fair": "flci",
                "ratio": {"nrcdc": nr / fl, "flci": 1.0}}
    a = {"summary": {"nrcdc": {}, "flci": {}}, "cells": [cell(1, 0.1, 0.2), cell(2, 0.3, 0.2, "oscillating")]}
    b = {"summary": {"nrcdc": {}, "flci": {}}, "cells": [cell(11, 0.2, 0.2)]}
    m = C.merge_heldout([a, b])
    s = m["summary"]["nrcdc"]
    assert m["seeds"] == [1, 2, 11] and s["runs"] == 3 and s["failed_runs"] == 1
    assert s["median_ratio"] == pytest.approx(1.0) and s["worst_ratio"] == pytest.approx(1.5)


def test_heldout_rows_per_excitation_and_the_per_seed_table():
    from host_tools.sim import readme_table as R

    def cell(seed, exc, nr, fl, ok=True):
        return {"seed": seed, "excitation": exc, "Me_deg": {"nrcdc": nr, "flci": fl},
                "verdict": {"nrcdc": "ok", "flci": "ok" if ok else "safe"}, "strongest_fair": "flci" if ok else None,
                "ratio": {"nrcdc": nr / fl, "flci": 1.0} if ok else {}}
    cells = [cell(1, "field", 0.1, 0.2), cell(2, "field", 0.3, 0.2), cell(1, "chirp", 0.2, 0.1, ok=False)]
    doc = {"plant": "field24", "scenario": "field", "seeds": [1, 2], "excitations": ["field", "chirp"], "cells": cells,
           "summary": C.summarize(cells, ["nrcdc", "flci"], ["field", "chirp"])}
    rows = R.heldout_rows([doc])
    assert "| field24 | field, chirp | 1-2 | nrcdc | 1.00x | 1.50x | 0/3 | 2 |" in rows     # the chirp cell not compared
    assert "| field24 | field | 1-2 | nrcdc | 1.00x | 1.50x | 0/2 | 2 |" in rows
    table = R.heldout_seed_table(doc, "field")
    assert "| nrcdc | 0.100 | 0.300 |" in table and "| nrcdc / strongest fair | 0.50 | 1.50 |" in table
    assert "| flci | 0.100! |" in R.heldout_seed_table(doc, "chirp")
