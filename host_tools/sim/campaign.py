"""`boom-sim campaign SPEC --out DIR`: validation campaigns on Dask distributed (issue 27, docs/campaigns.md).

A spec (TOML) names a kind of cell (``compare``: one law's lockstep run; ``faults``: one fault-matrix case;
``identify``: one bench identification and its NRCDC score), the axes to cross and the fixed settings. Every
cell's inputs, its seed included, come from the spec alone, so the same spec gives the same table on a
laptop's LocalCluster or on a cluster's scheduler. Results go to DIR as Parquet part files, each written
atomically and then listed in ``manifest.json`` (also atomic): a SIGKILL loses only the cells in flight, and
``--resume`` runs only the cells the manifest does not list. ``results.parquet`` is the whole table, rewritten
at the end of a run.

    boom-sim campaign host_tools/sim/campaigns/smoke.toml --out out/smoke --workers 2
    boom-sim campaign report out/smoke
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import sys
import time
import tomllib
import traceback
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

SPEC_DIR = Path(__file__).with_name("campaigns")  # the shipped specs
MANIFEST = "manifest.json"
RESULTS = "results.parquet"
FORMAT = 1
WALL_CLOCK = ("wall_s", "worker")  # columns that differ between two runs of one spec (nothing else may)


class SpecError(ValueError):
    """A spec the runner refuses; the message names the file and the key."""


# ---- kinds: the axes a cell takes, its figures, the function that runs it ----------------------------------

@dataclass(frozen=True)
class Param:
    type: type
    default: object = None
    check: Callable[[object], str | None] | None = None  # -> why the value is refused (None: accepted)
    path: bool = False  # a file path: resolved against the spec's folder
    choices: Callable[[], Iterable[str]] | None = None  # a closed set: the axis value "*" is all of it


@dataclass(frozen=True)
class Kind:
    name: str
    params: dict[str, Param]
    figures: dict[str, str]  # name -> "float" | "int" | "bool" | "str"
    default_figures: tuple[str, ...]
    run: Callable[[dict], dict]
    doc: str = ""
    # what its cells import: loaded by the runner before a LocalCluster forks its workers, so no worker
    # imports them again (_client)
    modules: tuple[str, ...] = ()


def _one_of(names: Callable[[], Iterable[str]]) -> Callable[[object], str | None]:
    def check(v: object) -> str | None:
        known = tuple(names())
        return None if v in known else f"unknown; choose from {', '.join(known)}"
    return check


def _fraction(v: object) -> str | None:
    return None if 0.0 <= float(v) < 1.0 else "a fraction in [0, 1) (0.3 = +/-30 %)"


def _positive(v: object) -> str | None:
    return None if float(v) > 0 else "must be positive"


def _plant(v: object) -> str | None:
    import argparse

    from hal.cliutil import plant_arg
    try:
        plant_arg(str(v))
    except argparse.ArgumentTypeError as exc:
        return str(exc)
    return None


def _calibration(v: object) -> str | None:
    import argparse

    from hal.cliutil import calibration_file
    if v == "":
        return None  # the data sheet's
    try:
        calibration_file(str(v))
    except argparse.ArgumentTypeError as exc:
        return str(exc)
    return None


def _excitation(v: object) -> str | None:
    if v == "":
        return None  # the scenario's
    from sim_target.excitation import excitation_names, load_roll_record
    if v in excitation_names():
        return None
    try:
        load_roll_record(str(v))
    except (ValueError, OSError) as exc:
        return f"{exc} (names: {', '.join(excitation_names())})"
    return None


def _laws() -> tuple[str, ...]:
    from host_tools.sim.compare import ALL_CONTROLLERS
    return ALL_CONTROLLERS


def _cases() -> tuple[str, ...]:
    from host_tools.sim.fault_cases import CASES
    return tuple(CASES)


def _machines() -> tuple[str, ...]:
    from host_tools.bench.ident_sweep import MACHINES
    return tuple(MACHINES)


_SEED = Param(int, 1)
_CORE = Param(str, "py", _one_of(lambda: ("py", "c")), choices=lambda: ("py", "c"))

COMPARE_FIGURES = {"Me_deg": "float", "mu_deg": "float", "sigma_deg": "float", "rms_deg": "float",
                   "sat_pct": "float", "sat_episodes": "int", "limit_cycle": "bool", "oscillating": "bool",
                   "osc_hz": "float", "u_dom_hz": "float", "verdict": "str", "measured_Me_deg": "float",
                   "roll_max_deg": "float", "active_ticks": "int", "safe_ticks": "int", "arm_refusals": "int"}


def run_compare(p: dict) -> dict:
    """One law's lockstep run (``sim_target.lockstep.run``, the cell of ``boom-sim compare``)."""
    from host_tools.sim.compare import _user_calibration
    from sim_target import lockstep
    from sim_target.scenarios import SCENARIOS
    cal = None
    if p["calibration"]:
        from firmware.calibration import load
        cal = _user_calibration(load(p["calibration"]), p["law"], p["plant"] or SCENARIOS[p["scenario"]].plant)
    cfg = lockstep.RunConfig(scenario=p["scenario"], controller=p["law"], seed=p["seed"],
                             duration_s=p["duration_s"] or None, param_error=p["param_error"],
                             truth_error=p["truth_error"], plant_file=p["plant"] or None,
                             excitation=p["excitation"] or None, core=p["core"], calibration=cal)
    s = lockstep.run(cfg).summary()
    m = s["metrics"]
    out = {k: m[k] for k in COMPARE_FIGURES if k in m}
    out["measured_Me_deg"] = m["measured"]["Me_deg"]
    out["roll_max_deg"] = s["excitation"]["roll_max_deg"]
    out["active_ticks"] = int(m["modes"].get("ACTIVE", 0))
    out["safe_ticks"] = int(m["modes"].get("SAFE", 0))
    return out


def run_fault(p: dict) -> dict:
    """One fault-matrix case (``host_tools.sim.faults.run_case``, the cell of ``boom-sim faults``)."""
    from host_tools.sim import faults
    cal = None
    if p["calibration"]:
        from firmware.calibration import load
        cal = load(p["calibration"])
    r = faults.run_case(p["case"], seed=p["seed"], core=p["core"], plant_file=p["plant"] or None,
                        excitation=p["excitation"] or None, calibration=cal)
    mt = r.get("min_tip_m")
    return {"passed": bool(r["passed"]), "mode": str(r["mode"]), "reaction_ms": r["reaction_ms"],
            "expect": str(r.get("expect", "")), "device": str(r.get("device", "")),
            "min_tip_m": None if mt is None or not math.isfinite(mt) else float(mt), "detail": str(r["detail"])}


def run_identify(p: dict) -> dict:
    """One machine and seed of the identification sweep (``host_tools.bench.ident_sweep``): identify, then
    NRCDC on the identified calibration against NRCDC on the truth; ``misses`` is issue 17's judgement."""
    import tempfile

    from host_tools.bench import ident_sweep as ids
    with tempfile.TemporaryDirectory(prefix="campaign-ident-") as tmp:
        r = ids.identify_one((p["machine"], p["seed"], tmp))
        out: dict = {"rc": int(r["rc"]), "usable": bool(r.get("usable", False)),
                     "excited_s": r.get("excited_s")}
        for k in ids.LAW:
            out[f"err_pct_{k}"] = r.get("err_pct", {}).get(k)
            out[f"ci_pct_{k}"] = r.get("ci_pct", {}).get(k)
        extra: list[str] = []
        if r["calibration"]:
            ident = ids.nrcdc_me_or_reason((p["machine"], r["calibration"]))
            true = ids.nrcdc_me_or_reason((p["machine"], r["calibration"], "truth"))
            if isinstance(ident, float) and isinstance(true, float):
                r["me_ratio"] = ident / true
                out.update(me_identified_deg=ident, me_truth_deg=true)
            extra = [x for x in (ident, true) if isinstance(x, str)]
        out["me_ratio"] = r.get("me_ratio")
        misses = ids.judge(r) + extra
        out["passed"] = not misses
        out["misses"] = "; ".join(misses)
    return out


def _ident_figures() -> dict[str, str]:
    f = {"rc": "int", "usable": "bool", "excited_s": "float", "me_identified_deg": "float",
         "me_truth_deg": "float", "me_ratio": "float", "passed": "bool", "misses": "str"}
    for k in ("theta4", "theta5", "theta6", "i_p_kgm2"):
        f[f"err_pct_{k}"] = "float"
        f[f"ci_pct_{k}"] = "float"
    return f


_MACHINE_PARAMS = {"plant": Param(str, "", _plant, path=True), "excitation": Param(str, "", _excitation, path=True),
                   "calibration": Param(str, "", _calibration, path=True), "core": _CORE, "seed": _SEED}
KINDS: dict[str, Kind] = {
    "compare": Kind("compare", {
        "scenario": Param(str, "lab", _one_of(lambda: ("lab", "field")), choices=lambda: ("lab", "field")),
        "law": Param(str, "nrcdc", _one_of(_laws), choices=_laws),
        "param_error": Param(float, 0.0, _fraction), "truth_error": Param(float, 0.0, _fraction),
        "duration_s": Param(float, 0.0, lambda v: None if float(v) >= 0 else "seconds >= 0 (0: the scenario's)"),
        **_MACHINE_PARAMS}, COMPARE_FIGURES,
        ("Me_deg", "sat_pct", "limit_cycle", "oscillating", "verdict", "active_ticks", "safe_ticks"), run_compare,
        "one law's lockstep SIL run (boom-sim compare)", ("host_tools.sim.compare", "sim_target.lockstep")),
    "faults": Kind("faults", {"case": Param(str, "", _one_of(_cases), choices=_cases), **_MACHINE_PARAMS},
                   {"passed": "bool", "mode": "str", "reaction_ms": "float", "expect": "str", "device": "str",
                    "min_tip_m": "float", "detail": "str"},
                   ("passed", "mode", "reaction_ms", "expect", "min_tip_m", "detail"), run_fault,
                   "one closed-loop fault-matrix case (boom-sim faults)", ("host_tools.sim.faults",)),
    "identify": Kind("identify", {"machine": Param(str, "lab", _one_of(_machines), choices=_machines),
                                  "seed": _SEED},
                     _ident_figures(), tuple(_ident_figures()), run_identify,
                     "bench identification of one machine and seed, and NRCDC on its result (make ident-sweep)",
                     ("host_tools.bench.ident_sweep",)),
}
# the spec's axis names for the user's words: ``laws`` is ``law``, ``cases`` and ``fault`` are ``case``, ...
ALIASES = {"laws": "law", "controller": "law", "controllers": "law", "seeds": "seed", "cases": "case",
           "fault": "case", "fault_case": "case", "plants": "plant", "machines": "machine",
           "excitations": "excitation", "cores": "core", "calibrations": "calibration",
           "scenarios": "scenario", "duration": "duration_s"}


# ---- the spec ------------------------------------------------------------------------------------------------

@dataclass
class Spec:
    path: str
    kind: Kind
    name: str
    axes: dict[str, list]  # in the spec's order: the table's cell order is their product
    fixed: dict[str, object]
    figures: tuple[str, ...]
    batch: int = 8
    flush_s: float = 10.0
    description: str = ""
    raw: dict = field(default_factory=dict)
    overrides: tuple[str, ...] = ()  # the --axis options it was loaded with

    def cells(self) -> list[dict]:
        """Every cell's axis values, in a fixed order (the spec's), whatever runs them."""
        names = list(self.axes)
        return [dict(zip(names, vals)) for vals in itertools.product(*(self.axes[n] for n in names))]

    def params(self, cell: dict) -> dict:
        """A cell's whole input: the kind's defaults, the fixed settings, then the cell's axis values; paths
        resolved against the spec's folder."""
        p = {k: prm.default for k, prm in self.kind.params.items()}
        p.update(self.fixed)
        p.update(cell)
        for k, prm in self.kind.params.items():
            if prm.path and p[k]:
                p[k] = _resolve(str(p[k]), self.path)
        return p

    def digest(self) -> str:
        """What the table depends on: kind, axes, fixed settings, figures (not batch sizes or names)."""
        key = {"kind": self.kind.name, "axes": self.axes, "fixed": self.fixed, "figures": list(self.figures)}
        return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]


def _resolve(value: str, spec_path: str) -> str:
    """A relative path in a spec is relative to the spec's folder when it exists there (a shipped plant name
    such as ``field24`` is not a path and stays as it is)."""
    if os.path.isabs(value):
        return value
    near = os.path.join(os.path.dirname(os.path.abspath(spec_path)), value)
    return near if os.path.exists(near) else value


def _coerce(kind: Kind, key: str, v: object, where: str) -> object:
    prm = kind.params[key]
    t = prm.type
    if t is float and isinstance(v, int) and not isinstance(v, bool):
        v = float(v)
    if not isinstance(v, t) or isinstance(v, bool):
        raise SpecError(f"{where}: {v!r} is not a {t.__name__}")
    return v


def _check(kind: Kind, key: str, v: object, where: str, spec_path: str) -> None:
    prm = kind.params[key]
    if prm.check is None:
        return
    why = prm.check(_resolve(str(v), spec_path) if prm.path and v else v)
    if why:
        raise SpecError(f"{where}: {v!r}: {why}")


def _seed_list(v: object, where: str) -> list:
    """``seeds = "1-10"`` or ``[1, 2, 3]``."""
    if isinstance(v, str):
        try:
            a, b = (int(x) for x in v.split("-", 1))
        except ValueError:
            raise SpecError(f"{where}: {v!r}: give a range \"1-10\" or a list [1, 2, 3]") from None
        if b < a:
            raise SpecError(f"{where}: {v!r}: an empty range")
        return list(range(a, b + 1))
    return v if isinstance(v, list) else [v]


def _axis_override(text: str) -> tuple[str, object]:
    """``--axis seed=1-5`` or ``--axis law=nrcdc,flc``: an axis's values from the command line."""
    key, eq, vals = text.partition("=")
    if not eq or not key.strip() or not vals.strip():
        raise SpecError(f"--axis {text!r}: give NAME=VALUE[,VALUE...], e.g. seed=1-5 or law=nrcdc,flc")

    def num(v: str) -> object:
        for t in (int, float):
            try:
                return t(v)
            except ValueError:
                pass
        return v
    items = [v.strip() for v in vals.split(",") if v.strip()]
    if len(items) == 1 and items[0] != "*" and "-" in items[0][1:] and key.strip() in ("seed", "seeds"):
        return key.strip(), items[0]  # a seed range
    return key.strip(), (items[0] if items == ["*"] else [num(v) for v in items])


def load_spec(path: str | os.PathLike, axes: Iterable[str] = ()) -> Spec:
    """Read and check a spec: every key known, every axis value valid, before anything runs. ``axes``:
    ``NAME=VALUES`` overrides (``--axis``) of the spec's axes (or new ones)."""
    path = os.fspath(path)
    if not os.path.exists(path) and os.path.exists(SPEC_DIR / f"{path}.toml"):
        path = str(SPEC_DIR / f"{path}.toml")  # a shipped spec by name
    try:
        with open(path, "rb") as fh:
            raw = tomllib.load(fh)
    except FileNotFoundError:
        shipped = ", ".join(sorted(p.stem for p in SPEC_DIR.glob("*.toml")))
        raise SpecError(f"{path}: no such spec (a TOML file, or a shipped spec: {shipped})") from None
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: not TOML: {exc}") from None
    known_top = {"kind", "name", "description", "axes", "fixed", "figures", "run"}
    for k in raw:
        if k not in known_top:
            raise SpecError(f"{path}: unknown key {k!r} (known: {', '.join(sorted(known_top))})")
    axes_given = list(axes)
    for text in axes_given:
        k, v = _axis_override(text)
        raw.setdefault("axes", {})
        if not isinstance(raw["axes"], dict):
            break  # refused below
        for other in [a for a in raw["axes"] if ALIASES.get(a, a) == ALIASES.get(k, k)]:
            del raw["axes"][other]
        for other in [a for a in raw.get("fixed", {}) if ALIASES.get(a, a) == ALIASES.get(k, k)]:
            del raw["fixed"][other]
        raw["axes"][k] = v
    kname = raw.get("kind")
    if kname not in KINDS:
        raise SpecError(f"{path}: kind = {kname!r}: choose one of {', '.join(KINDS)}")
    kind = KINDS[kname]

    def table(key: str) -> dict:
        t = raw.get(key, {})
        if not isinstance(t, dict):
            raise SpecError(f"{path}: [{key}] must be a table")
        return t

    def canon(key: str, section: str) -> str:
        k = ALIASES.get(key, key)
        if k not in kind.params:
            raise SpecError(f"{path}: [{section}] {key}: not an axis of kind {kname!r} (known: "
                            f"{', '.join(kind.params)})")
        return k

    axes: dict[str, list] = {}
    for key, vals in table("axes").items():
        k = canon(key, "axes")
        where = f"{path}: [axes] {key}"
        if k in axes:
            raise SpecError(f"{where}: given twice")
        vals = _seed_list(vals, where) if k == "seed" else vals
        if vals == "*" and kind.params[k].choices is not None:
            vals = list(kind.params[k].choices())  # every known value, in their own order
        if not isinstance(vals, list) or not vals:
            raise SpecError(f"{where}: give a non-empty list of values")
        vals = [_coerce(kind, k, v, where) for v in vals]
        if len(set(vals)) != len(vals):
            raise SpecError(f"{where}: a value is listed twice")
        for v in vals:
            _check(kind, k, v, where, path)
        axes[k] = vals
    if not axes:
        raise SpecError(f"{path}: [axes] is empty: give at least one axis to cross")
    fixed: dict[str, object] = {}
    for key, v in table("fixed").items():
        k = canon(key, "fixed")
        where = f"{path}: [fixed] {key}"
        if k in axes:
            raise SpecError(f"{where}: also an axis")
        v = _coerce(kind, k, v, where)
        _check(kind, k, v, where, path)
        fixed[k] = v
    if kname == "compare":
        pe = [fixed.get("param_error", 0.0)] + axes.get("param_error", [])
        te = [fixed.get("truth_error", 0.0)] + axes.get("truth_error", [])
        if any(pe) and any(te):
            raise SpecError(f"{path}: param_error (about the data sheet) and truth_error (about the truth) "
                            "exclude each other")
        cal = [fixed.get("calibration", "")] + axes.get("calibration", [])
        if any(cal) and (any(pe) or any(te)):
            raise SpecError(f"{path}: calibration (the user's file) and param_error/truth_error exclude each other")
    figs = table("figures")
    for k in figs:
        if k != "keep":
            raise SpecError(f"{path}: [figures] unknown key {k!r} (known: keep)")
    keep = figs.get("keep", list(kind.default_figures))
    if not isinstance(keep, list) or not keep:
        raise SpecError(f"{path}: [figures] keep: give a non-empty list of figure names")
    for f in keep:
        if f not in kind.figures:
            raise SpecError(f"{path}: [figures] keep: {f!r} is not a figure of kind {kname!r} (known: "
                            f"{', '.join(kind.figures)})")
    run = table("run")
    opts = {"batch": (int, 8), "flush_s": (float, 10.0)}
    got: dict = {}
    for k, v in run.items():
        if k not in opts:
            raise SpecError(f"{path}: [run] unknown key {k!r} (known: {', '.join(opts)})")
        t, _ = opts[k]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or (t is int and not isinstance(v, int)) or v < 0:
            raise SpecError(f"{path}: [run] {k} = {v!r}: a non-negative {t.__name__}")
        got[k] = t(v)
    if got.get("batch", 8) < 1:
        raise SpecError(f"{path}: [run] batch must be >= 1")
    name = raw.get("name", Path(path).stem)
    if not isinstance(name, str):
        raise SpecError(f"{path}: name must be a string")
    return Spec(path, kind, name, axes, fixed, tuple(keep), description=str(raw.get("description", "")),
                raw=raw, overrides=tuple(axes_given), **got)


def cell_id(spec: Spec, cell: dict) -> str:
    """A cell's identity: its axis values and the spec's digest (stable across machines and orders)."""
    key = json.dumps({"spec": spec.digest(), "cell": cell}, sort_keys=True)
    return hashlib.sha256(key.encode()).hexdigest()[:16]


# ---- one cell on a worker --------------------------------------------------------------------------------------

def run_cell(kind_name: str, params: dict, figures: tuple[str, ...]) -> dict:
    """Run one cell (on a Dask worker): its figures, or the error it raised: never raises itself."""
    import socket
    t0 = time.monotonic()
    out: dict = {"status": "ok", "error": ""}
    try:
        got = KINDS[kind_name].run(params)
        for f in figures:
            out[f] = got.get(f)
    except Exception as exc:  # a cell that raises is a row with the error, not the end of the campaign
        tb = traceback.extract_tb(exc.__traceback__)
        where = f" at {os.path.basename(tb[-1].filename)}:{tb[-1].lineno}" if tb else ""
        out.update(status="error", error=f"{type(exc).__name__}: {exc}{where}")
        for f in figures:
            out[f] = None
    out["wall_s"] = time.monotonic() - t0
    out["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    return out


# ---- the results directory -------------------------------------------------------------------------------------

_PA_TYPES = {"float": "float64", "int": "int64", "bool": "bool_", "str": "string"}


def schema(spec: Spec):
    import pyarrow as pa
    cols = [("cell", pa.int64()), ("cell_id", pa.string())]
    for k in spec.axes:
        t = spec.kind.params[k].type
        cols.append((k, {int: pa.int64(), float: pa.float64(), str: pa.string()}[t]))
    cols += [("status", pa.string()), ("error", pa.string())]
    for f in spec.figures:
        cols.append((f, getattr(pa, _PA_TYPES[spec.kind.figures[f]])()))
    cols += [("wall_s", pa.float64()), ("worker", pa.string())]
    return pa.schema(cols)


class Store:
    """DIR/parts/part-NNNNNN.parquet (each written whole, then renamed) + DIR/manifest.json (rewritten
    atomically after each part). A part that the manifest does not list (killed between the two) is
    ignored and its cells run again."""

    def __init__(self, out_dir: str, spec: Spec) -> None:
        self.dir = Path(out_dir)
        self.spec = spec
        self.schema = schema(spec)
        self.manifest: dict = {"format": FORMAT, "spec": spec.name, "kind": spec.kind.name,
                               "digest": spec.digest(), "cells": len(spec.cells()),
                               "axis_overrides": list(spec.overrides), "parts": []}

    @property
    def manifest_path(self) -> Path:
        return self.dir / MANIFEST

    def exists(self) -> bool:
        return self.manifest_path.exists()

    def open(self, resume: bool) -> set[str]:
        """Start or resume; return the ids of the cells already in the table."""
        from firmware.files import atomic_write_json, atomic_write_text
        if self.exists():
            if not resume:
                raise SpecError(f"{self.dir} already holds a campaign ({MANIFEST}): --resume to finish it, or "
                                "choose another --out")
            m = json.loads(self.manifest_path.read_text(encoding="utf-8"))
            if m.get("digest") != self.spec.digest():
                given = " ".join(f"--axis {a}" for a in m.get("axis_overrides", []))
                raise SpecError(f"{self.dir} holds another spec's cells (digest {m.get('digest')} != "
                                f"{self.spec.digest()} of {self.spec.path}): resume with the spec it ran"
                                + (f" and {given}" if given else ""))
            self.manifest = m
            listed = {p["file"] for p in m["parts"]}
            for orphan in (self.dir / "parts").glob("part-*.parquet"):
                if orphan.name not in listed:
                    orphan.unlink()  # written, never listed: its cells run again
            return {c for p in m["parts"] for c in p["cell_ids"]}
        (self.dir / "parts").mkdir(parents=True, exist_ok=True)
        with open(self.spec.path, encoding="utf-8") as fh:
            atomic_write_text(self.dir / "spec.toml", fh.read())
        atomic_write_json(self.manifest_path, self.manifest, indent=1)
        return set()

    def write_part(self, rows: list[dict]) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        from firmware.files import atomic_write_bytes, atomic_write_json
        if not rows:
            return
        rows = sorted(rows, key=lambda r: r["cell"])
        tbl = pa.Table.from_pylist(rows, schema=self.schema)
        buf = pa.BufferOutputStream()
        pq.write_table(tbl, buf)
        seq = 1 + max((int(p["file"][5:11]) for p in self.manifest["parts"]), default=0)
        name = f"part-{seq:06d}.parquet"
        atomic_write_bytes(self.dir / "parts" / name, buf.getvalue().to_pybytes())
        self.manifest["parts"].append({"file": name, "cell_ids": [r["cell_id"] for r in rows]})
        atomic_write_json(self.manifest_path, self.manifest, indent=1)

    def finish(self) -> None:
        import pyarrow as pa
        import pyarrow.parquet as pq

        from firmware.files import atomic_write_bytes
        tbl = load_table(self.dir)
        buf = pa.BufferOutputStream()
        pq.write_table(tbl, buf)
        atomic_write_bytes(self.dir / RESULTS, buf.getvalue().to_pybytes())


def load_table(out_dir: str | os.PathLike):
    """The campaign's table (pyarrow.Table), from the manifest's parts, in cell order."""
    import pyarrow as pa
    import pyarrow.parquet as pq
    d = Path(out_dir)
    mp = d / MANIFEST
    if not mp.exists():
        raise FileNotFoundError(f"{d}: no {MANIFEST}: not a campaign directory")
    m = json.loads(mp.read_text(encoding="utf-8"))
    parts = [pq.read_table(d / "parts" / p["file"]) for p in m["parts"]]
    if not parts:
        return None
    tbl = pa.concat_tables(parts)
    return tbl.sort_by("cell")


def clear(out_dir: str) -> None:
    """Remove a campaign's own files from DIR (nothing else: DIR may hold the user's files too)."""
    import shutil
    d = Path(out_dir)
    if not d.exists():
        return
    if (d / MANIFEST).exists() or (d / "parts").is_dir():
        shutil.rmtree(d / "parts", ignore_errors=True)
        for name in (MANIFEST, RESULTS, "spec.toml", "report.md", "report.html"):
            (d / name).unlink(missing_ok=True)
        for png in d.glob("*.png"):
            png.unlink()


# ---- the runner --------------------------------------------------------------------------------------------------

class Progress:
    """Cells done, failed and an ETA on stderr (one line every ``every_s``, and at the end)."""

    def __init__(self, name: str, total: int, already: int, enabled: bool, every_s: float = 2.0) -> None:
        self.name, self.total, self.done, self.failed = name, total, already, 0
        self.already = already
        self.enabled, self.every_s = enabled, every_s
        self.t0 = time.monotonic()
        self.last = 0.0

    def line(self) -> str:
        el = time.monotonic() - self.t0
        ran = self.done - self.already
        left = self.total - self.done
        eta = f"ETA {el / ran * left:.0f} s" if ran and left else ("done" if not left else "ETA -")
        return (f"campaign {self.name}: {self.done}/{self.total} cells, {self.failed} failed, "
                f"{el:.0f} s, {eta}")

    def update(self, failed: bool, force: bool = False) -> None:
        self.done += 1
        self.failed += failed
        now = time.monotonic()
        if self.enabled and (force or now - self.last >= self.every_s or self.done == self.total):
            self.last = now
            print(self.line(), file=sys.stderr, flush=True)

    def say(self, text: str) -> None:
        if self.enabled:
            print(f"campaign {self.name}: {text}", file=sys.stderr, flush=True)


def _start_method() -> str | None:
    """How a LocalCluster starts its workers: fork where the platform has it. A forked worker starts in
    well under a second with every module the runner loaded (the cells' own, the excitation profiles it
    memoised); spawn (Dask's default) starts a fresh interpreter per worker that imports distributed and
    then the cells' modules again: about 4 s of start and 1.5 s of close per campaign on this 2-core box,
    and a resource-tracker process that outlives the cluster. The workers open their own buses and pty."""
    import multiprocessing as mp
    return "fork" if "fork" in mp.get_all_start_methods() else None


# A LocalCluster's housekeeping for cells that are minutes of single-threaded CPU and keep no data on the
# workers: no statistical profiler sampling the cell's stack every 10 ms, no work stealing, the event-loop,
# memory and system monitors at 1-5 s instead of 20-500 ms, no memory target, spill, pause or terminate
# (nothing is stored).
# Measured on boom-sim compare (4 field runs of 8 s, 2 workers, this box at load 12): 9.7 CPU s with Dask's
# defaults, 9.3 with these but memory pause/terminate on, 8.0-8.3 with these, 8.4-8.8 with the multiprocessing
# pool they replace, 6.7 in one process (one run each, so +/- about 0.5 s).
_LOCAL_QUIET = {"distributed.worker.profile.enabled": False, "distributed.admin.tick.interval": "1s",
                "distributed.worker.memory.monitor-interval": "1s", "distributed.scheduler.work-stealing": False,
                "distributed.admin.system-monitor.interval": "5s", "distributed.admin.system-monitor.gil.enabled": False,
                "distributed.worker.memory.target": False, "distributed.worker.memory.spill": False,
                "distributed.worker.memory.pause": False, "distributed.worker.memory.terminate": False}


def _has_dashboard() -> bool:
    try:
        import bokeh  # noqa: F401  (Dask's dashboard needs it)
    except ImportError:
        return False
    return True


def _client(scheduler: str | None, workers: int | None, modules: tuple[str, ...] = ()):
    import importlib
    import logging

    import dask
    from distributed import Client, LocalCluster
    for name in ("distributed", "bokeh", "tornado"):  # their INFO chatter drowns the progress lines
        if logging.getLogger(name).getEffectiveLevel() < logging.WARNING:
            logging.getLogger(name).setLevel(logging.WARNING)
    if scheduler:
        try:
            return Client(scheduler, timeout="30s"), None
        except (OSError, TimeoutError) as exc:
            raise SpecError(f"--scheduler {scheduler}: cannot reach it ({exc}); start `dask scheduler` there, "
                            "or leave --scheduler out for a LocalCluster") from None
    for m in modules:  # before the fork: the workers inherit them
        importlib.import_module(m)
    cfg = dict(_LOCAL_QUIET)
    method = _start_method()
    if method:
        cfg["distributed.worker.multiprocessing-method"] = method
    with dask.config.set(cfg):
        cluster = LocalCluster(n_workers=workers or min(2, os.cpu_count() or 1), threads_per_worker=1,
                               # the scheduler's HTTP server (and the dashboard, with bokeh) on a free port:
                               # None would take 8787, warn and move when another cluster holds it
                               processes=True, dashboard_address=":0",
                               silence_logs=logging.CRITICAL)  # shutdown races log ERRORs; a cell's error is its row
    return Client(cluster), cluster


def dask_unordered(fn: Callable, items: list, workers: int = 2):
    """Yield ``(index, fn(item))`` as each finishes, on a LocalCluster of ``workers`` processes: for a tool's
    own fan-out that keeps no table (``boom-sim compare``, ``boom-sim faults``, ``python -m
    host_tools.bench.ident_sweep``); a campaign is the way for anything to keep or resume. ``fn``'s module is
    loaded before the workers start (``_client``)."""
    if not items:
        return
    from distributed import as_completed
    client, cluster = _client(None, max(1, min(workers, len(items))), (fn.__module__,))
    try:
        futs = client.map(fn, items, pure=False)
        index = {f.key: i for i, f in enumerate(futs)}
        for f in as_completed(futs):
            yield index[f.key], f.result()
    finally:
        client.close()
        cluster.close()


def dask_map(fn: Callable, items: list, workers: int = 2) -> list:
    """``fn`` over ``items`` on a LocalCluster, results in the items' order (``dask_unordered``)."""
    out: list = [None] * len(items)
    for i, r in dask_unordered(fn, items, workers):
        out[i] = r
    return out


def run(spec: Spec, out_dir: str, scheduler: str | None = None, workers: int | None = None,
        resume: bool = False, progress: bool = True) -> dict:
    """Run the spec's missing cells on Dask; return a summary (cells, ran, failed, seconds)."""
    store = Store(out_dir, spec)
    have = store.open(resume)
    cells = spec.cells()
    todo = [(i, c, cell_id(spec, c)) for i, c in enumerate(cells)]
    todo = [t for t in todo if t[2] not in have]
    bar = Progress(spec.name, len(cells), len(cells) - len(todo), progress)
    t0 = time.monotonic()
    if have:
        bar.say(f"resuming: {len(cells) - len(todo)} cells in {out_dir}, {len(todo)} to run")
    failed = 0
    if todo:
        from distributed import as_completed
        client, cluster = _client(scheduler, workers, spec.kind.modules)
        try:
            if client.dashboard_link and (cluster is None or _has_dashboard()):
                bar.say(f"dashboard {client.dashboard_link}")
            nw = len(client.scheduler_info().get("workers", {}))
            bar.say(f"{len(todo)} cells on {nw} worker(s) ({scheduler or 'LocalCluster'})")
            futs = {}
            for i, c, cid in todo:
                f = client.submit(run_cell, spec.kind.name, spec.params(c), spec.figures,
                                  key=f"cell-{spec.digest()}-{cid}", pure=False)
                futs[f] = (i, c, cid)
            buf: list[dict] = []
            try:
                failed = _collect(spec, store, futs, buf, bar, as_completed)
            finally:  # Ctrl-C or an error of the runner's own: what finished is kept
                store.write_part(buf)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    store.finish()
    return {"cells": len(cells), "ran": len(todo), "failed": failed, "seconds": time.monotonic() - t0,
            "results": str(Path(out_dir) / RESULTS)}


def _collect(spec: Spec, store: Store, futs: dict, buf: list[dict], bar: Progress, as_completed) -> int:
    """Rows as the cells finish, a part file every ``batch`` rows or ``flush_s`` seconds; returns the failed
    count. ``buf`` holds the rows not yet written (the caller writes them, whatever happens)."""
    failed = 0
    last = time.monotonic()
    for fut in as_completed(futs):
        i, c, cid = futs.pop(fut)
        try:
            res = fut.result()
        except Exception as exc:  # the worker died under it (KilledWorker) or the task was lost
            res = {"status": "error", "error": f"{type(exc).__name__}: {exc}", "wall_s": None,
                   "worker": ""}
        row = {"cell": i, "cell_id": cid, **c, **{f: res.get(f) for f in spec.figures},
               "status": res["status"], "error": res["error"], "wall_s": res["wall_s"],
               "worker": res["worker"]}
        failed += res["status"] != "ok"
        buf.append(row)
        bar.update(res["status"] != "ok")
        if len(buf) >= spec.batch or time.monotonic() - last >= spec.flush_s:
            store.write_part(buf)
            buf.clear()
            last = time.monotonic()
    return failed


# ---- the CLI ----------------------------------------------------------------------------------------------------

def add_arguments(ap) -> None:
    """``boom-sim campaign SPEC --out DIR`` and ``boom-sim campaign report DIR``."""
    ap.add_argument("spec", metavar="SPEC|report",
                    help="a campaign spec (TOML, docs/campaigns.md; a shipped one by name), or `report`")
    ap.add_argument("dir", nargs="?", default=None, metavar="DIR", help="with `report`: the campaign's --out")
    ap.add_argument("--out", metavar="DIR", help="the results directory (Parquet parts, manifest, results.parquet)")
    ap.add_argument("--resume", action="store_true", help="run only the cells missing from DIR")
    ap.add_argument("--fresh", action="store_true",
                    help="delete DIR's earlier campaign (its manifest, parts, table and report) first")
    ap.add_argument("--scheduler", metavar="tcp://HOST:PORT", default=None,
                    help="a running Dask scheduler (`dask scheduler`, `dask worker` started the usual way); "
                         "default: a LocalCluster on this machine")
    ap.add_argument("--workers", type=int, default=None, metavar="N",
                    help="the LocalCluster's worker processes (default: min(2, CPUs))")
    ap.add_argument("--axis", action="append", default=[], metavar="NAME=V[,V...]",
                    help="replace (or add) an axis of the spec, e.g. --axis seed=1-5 --axis law=nrcdc,flc")
    ap.add_argument("--check", action="store_true", help="check the spec, print its cells' count, run nothing")
    ap.add_argument("--strict", action="store_true", help="with `report`: exit 1 when a verdict is missed")


def main(args) -> int:
    if args.spec == "report":
        if not args.dir:
            print("boom-sim campaign report: give the campaign's directory", file=sys.stderr)
            return 2
        from host_tools.sim import campaign_report
        try:
            paths, met = campaign_report.write(args.dir)
        except FileNotFoundError as exc:
            print(f"boom-sim campaign report: {exc}", file=sys.stderr)
            return 2
        for p in paths:
            print(f"wrote {p}")
        print(f"verdicts: {'all met' if met else 'MISSED (see the report)'}")
        return 1 if args.strict and not met else 0
    try:
        spec = load_spec(args.spec, args.axis)
    except SpecError as exc:
        print(f"boom-sim campaign: {exc}", file=sys.stderr)
        return 2
    if args.check:
        print(f"{spec.path}: kind {spec.kind.name}, {len(spec.cells())} cells "
              f"({' x '.join(f'{k} {len(v)}' for k, v in spec.axes.items())})")
        return 0
    if not args.out:
        print("boom-sim campaign: --out DIR is required", file=sys.stderr)
        return 2
    if args.fresh and args.resume:
        print("boom-sim campaign: --fresh and --resume exclude each other", file=sys.stderr)
        return 2
    if args.fresh:
        clear(args.out)
    if args.workers is not None and (args.workers < 1 or args.scheduler):
        print("boom-sim campaign: --workers N (>= 1) is for the LocalCluster, not with --scheduler",
              file=sys.stderr)
        return 2
    try:  # progress lines on stderr unless -q (a campaign's log is worth keeping, terminal or not)
        s = run(spec, args.out, args.scheduler, args.workers, args.resume, progress=not getattr(args, "quiet", 0))
    except SpecError as exc:
        print(f"boom-sim campaign: {exc}", file=sys.stderr)
        return 2
    print(f"campaign {spec.name}: {s['cells']} cells ({s['ran']} run now, {s['failed']} failed) in "
          f"{s['seconds']:.1f} s: {s['results']}")
    return 0
