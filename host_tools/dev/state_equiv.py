"""The C core's internal states against the Python core's, tick by tick, over a recorded seam log (issue 25 item 4).

Three cores replay the same log (``boom-bench replay``'s event and tick handling, as host_tools/dev/core_equiv.py):
``py`` (the reference, double), ``py32`` (``Core(float32=True)``: the same core with its carried states
rounded to binary32 after every tick, fed the inputs and parameters rounded to binary32) and ``c``
(firmware/c through the ctypes binding). After every tick every state of the C core struct
(``firmware.ccore.core_state_type()``, a mirror of ob_core.h: estimator, filters, reference, observers,
adaptation, laws, supervisor timers and counters, nonce) is read and compared with the Python attribute of
the same path (``est.svf_l2.e``, ``obs.e3``, ``adapt.a4``, ``sup.osc_amp``); C states with no Python
counterpart of that name are listed, not compared (``unmatched``).

Every core starts from the binary32 seam (inputs and parameters rounded: the C cannot do better). Per state:
the largest |c - py32| and |c - py|, their tick and mode, in binary32 ulps of the state's range (its largest
|py| over the run: a state near zero is not judged by ulps of zero). Judged against py32, the reference
rounded where binary32 rounds: a state diverges beyond ``TOL_ULPS`` (``SLIDING_ULPS`` for the sliding-mode
observers' sign integrators and the adaptation, module constants); |c - py| is binary32's own effect on the
design, reported. Integer and boolean states: the ticks on which they differ and the first; beyond
``INT_TICKS`` ticks they diverge. Where the cores hold a state in different forms (HELD_BY, WHILE, UNUSED) the
module says how it is compared.

    python -m host_tools.dev.state_equiv LOG [LOG...] [--json PATH] [--top N]
    python -m host_tools.dev.state_equiv --record DIR [--seconds S]   # every law on lab and field, all modes

``--record DIR``: every law of firmware.laws.LAW_NAMES on both scenarios, recorded in the SIL with the Python
controller through STANDBY, the test stroke (TEST), ACTIVE, a pressure loss (DEGRADED) and a lost stroke
sensor (SAFE), then replayed. Exit 1 when a state diverges beyond the tolerance or nothing was compared
(no tick, no ACTIVE tick, or a mode the recording should have visited was not).
"""

from __future__ import annotations

import argparse
import ctypes
import math
import operator
import os
import sys

import numpy as np

from firmware import seamlog
from firmware.ccore import core_state_type
from firmware.fmath import f32
from firmware.records import Mode
from host_tools.bench.replay import apply_event, make_core, seam_path

# not states: the parameter table (constant) and the records (inputs equal by construction; the outputs are
# core_equiv's). Compared: everything else in ob_core_t.
SKIP = ("p", "inputs", "command", "telemetry")
# where the two cores hold one state in different forms: the Python's "not yet" sentinel (-1, NaN, -1e9) is the C's
# flag (ob_core.h: a uint32 or float has no such value). Compared only while the C flag says the value is held,
# and the flag against the sentinel (counted as an integer state "<path>?held").
HELD_BY = {"est.echo_l.count": "est.echo_l.primed", "est.echo_r.count": "est.echo_r.primed",
           "sup.pl_rate_since": "sup.pl_rate_on", "sup.pl_tips_since": "sup.pl_tips_on",
           "sup.spool_since": "sup.spool_on", "sup.dir_since": "sup.dir_on", "sup.fast_since": "sup.fast_on",
           "sup.track_since": "sup.track_tmr_on", "sup.sk_since": "sup.sk_on",
           "sup.press_ok_since": "sup.press_ok_on", "sup.green_since": "sup.green_on",
           "sup.slope_slow": "sup.slope_primed"}
# compared only while the C flag is set, the flag not against the Python (a value outside its use: the test
# stroke's start angle is 0 before the first stroke and -1e9 between the strokes in Python)
WHILE = {"sup.ts_zs": "sup.ts_started"}
# C states that are not states of the law the core runs, kept in one struct for every law (ob_law_t): the
# Python law object has the slot but configures it only for the laws that use it
UNUSED = {"law.integ_max": "only FLC-i/RFC-i/VFPI use it (laws.py configure; the C zeroes it for the others)",
          "fallback.integ_max": "as law.integ_max",
          # compensation terms (Kahan): they hold what the binary32 sum rounded away, ~0 in the double core
          "sup.xt_csc": "the rounding residue of sup.xt_cs", "sup.xt_dsc": "the rounding residue of sup.xt_ds"}
# an integer state (a timer's start, a counter) may part for a few ticks where a float state crosses a threshold a
# tick apart in the two cores (the stuck monitors' "commanded" at stuck_u); beyond this many ticks it diverges
INT_TICKS = 5
# binary32 ulps of a state's range a C state may differ from the float32-mode Python core by (the measured table of
# docs/porting.md "C states against Python states": 2.4e3 worst outside the states below, with headroom)
TOL_ULPS = 4096.0
# the sliding-mode observers' sign integrators and what integrates them: a sign decided a tick apart moves z2 by
# 2 h a3 and z4 by 2 h a5 (0.44 on the field set) for as long as the observer needs to come back, and the
# adaptation integrates D2 (measured: z4 4.6e4 ulps in SAFE on lab NRCDC, a4 1.1e4 on field NRCDC)
SLIDING_ULPS = 65536.0
# the observers reach the command only through the law (ACTIVE, DEGRADED); ENTER_ACTIVE primes every one of their
# states from the measurements (Core._enter_active), so what they hold in INIT, STANDBY, TEST and SAFE is judged
# nowhere else either: reported over every tick, judged over these modes (field NRCDC after the stroke loss, in
# SAFE: z4 7.2e4 ulps apart, while the valve is blocked)
JUDGED_IN = {"obs.": ("ACTIVE", "DEGRADED")}
SLIDING = ("obs.z1", "obs.z2", "obs.z4", "obs.d1", "obs.d1dot", "obs.d2", "adapt.a4", "adapt.a5", "adapt.th4",
           "adapt.th5", "th4", "th5", "law.th4", "law.th5", "fallback.th4", "fallback.th5")
# modes a --record run visits (INIT is the first tick; DEGRADED: the pressure loss, SAFE: the stroke loss)
RECORD_MODES = ("INIT", "STANDBY", "TEST", "ACTIVE", "DEGRADED", "SAFE")

_INT_TYPES = {ctypes.c_bool: (1, False), ctypes.c_uint16: (2, False), ctypes.c_int16: (2, True),
              ctypes.c_uint32: (4, False), ctypes.c_int32: (4, True)}


def c_leaves(t: type = None, prefix: str = "", base: int = 0) -> list[tuple[str, int, type]]:
    """(path, byte offset in ob_core_t, ctypes scalar type) of every scalar in the C core struct, arrays
    expanded (``est.echo_l.buf[3]``); the SKIP parts left out."""
    t = t or core_state_type()
    out: list[tuple[str, int, type]] = []
    for name, ft in t._fields_:
        if not prefix and name in SKIP:
            continue
        off = base + getattr(t, name).offset
        path = prefix + name
        if issubclass(ft, ctypes.Array):
            et = ft._type_
            for i in range(ft._length_):
                out.append((f"{path}[{i}]", off + i * ctypes.sizeof(et), et))
        elif issubclass(ft, ctypes.Structure):
            out.extend(c_leaves(ft, path + ".", off))
        else:
            out.append((path, off, ft))
    return out


def _py_getter(path: str):
    if path.endswith("]"):
        head, idx = path[:-1].split("[")
        g = operator.attrgetter(head)
        i = int(idx)
        return lambda core: g(core)[i]
    return operator.attrgetter(path)


class StateMap:
    """Which C states are compared with which Python attribute, and how both are read fast every tick."""

    def __init__(self, py_core) -> None:
        leaves = c_leaves()
        self.floats: list[str] = []
        self.ints: list[str] = []
        self.unmatched: list[str] = []
        f_off: list[int] = []
        i_spec: list[tuple[int, int, bool]] = []
        py_f: list = []
        py_i: list = []
        self.unused = [p for p, _, _ in leaves if p in UNUSED]
        offsets = {p: (o, ct) for p, o, ct in leaves}
        for path, off, ct in leaves:
            is_f = ct is ctypes.c_float
            if path in UNUSED:
                continue
            g = _py_getter(path)
            try:
                v = g(py_core)
            except (AttributeError, IndexError, TypeError):
                self.unmatched.append(path)
                continue
            if not isinstance(v, (int, float)):
                self.unmatched.append(path)
                continue
            if is_f:
                self.floats.append(path)
                f_off.append(off)
                py_f.append(g)
            else:
                size, signed = _INT_TYPES[ct]
                self.ints.append(path)
                i_spec.append((off, size, signed))
                py_i.append(g)
        # the sentinel states (HELD_BY): (float?, index, offset of the C flag, Python getter); their flags are
        # compared as extra integer states "<path>?held"
        self._held = []
        for path, flag in HELD_BY.items():
            if path in self.floats:
                self._held.append((True, self.floats.index(path), offsets[flag][0], operator.attrgetter(path)))
            elif path in self.ints:
                self._held.append((False, self.ints.index(path), offsets[flag][0], operator.attrgetter(path)))
        self.ints += [f"{p}?held" for p in HELD_BY if p in self.floats or p in self.ints]
        self._while = [(self.floats.index(p), offsets[f][0]) for p, f in WHILE.items() if p in self.floats]
        t = core_state_type()
        self._f_idx = np.array(f_off, dtype=np.int64) // 4
        self._i_spec = i_spec
        self._py_f = py_f
        self._py_i = py_i
        self._size = ctypes.sizeof(t)
        # integer leaves read as little/host-endian numbers of their width
        self._i_idx = {k: np.array([o // k for o, s, _ in i_spec if s == k], dtype=np.int64) for k in (1, 2, 4)}
        self._i_order = {k: [j for j, (_, s, _) in enumerate(i_spec) if s == k] for k in (1, 2, 4)}
        self._i_signed = np.array([sg for _, _, sg in i_spec], dtype=bool)
        self._i_size = np.array([s for _, s, _ in i_spec], dtype=np.int64)

    def read_c(self, c_core) -> tuple[np.ndarray, np.ndarray]:
        raw = ctypes.string_at(c_core._ptr.value, self._size)
        f = np.frombuffer(raw[: self._size // 4 * 4], dtype=np.float32)
        fv = f[self._f_idx].astype(np.float64)
        iv = np.empty(len(self._i_spec), dtype=np.float64)
        for k, dt in ((1, np.uint8), (2, np.int16), (4, np.int32)):
            idx = self._i_idx[k]
            if len(idx):
                iv[self._i_order[k]] = np.frombuffer(raw[: self._size // k * k], dtype=dt)[idx]
        # unsigned as unsigned: int16/int32 views, fixed up for the unsigned leaves
        for k in (2, 4):
            m = (~self._i_signed) & (self._i_size == k)
            iv[m] = np.mod(iv[m], float(1 << (8 * k)))
        held = np.array([float(raw[o] != 0) for _, _, o, _ in self._held])
        self.while_on = [raw[o] != 0 for _, o in self._while]
        for (is_f, j, _, _), h in zip(self._held, held):
            if not h:  # not held in C: its value is no state (compared through the flag)
                (fv if is_f else iv)[j] = math.nan if is_f else -1.0
        return fv, np.concatenate((iv, held))

    def read_py(self, core) -> tuple[np.ndarray, np.ndarray]:
        fv = np.fromiter((float(g(core)) for g in self._py_f), dtype=np.float64, count=len(self._py_f))
        iv = np.fromiter((float(int(g(core))) for g in self._py_i), dtype=np.float64, count=len(self._py_i))
        # Python's ints are unbounded: compare them as the C's width holds them (a uint32 counter, -1 sentinels)
        for k in (2, 4):
            m = (~self._i_signed) & (self._i_size == k)
            iv[m] = np.mod(iv[m], float(1 << (8 * k)))
        held = np.empty(len(self._held))
        for n, (is_f, j, _, g) in enumerate(self._held):
            v = g(core)
            h = (v == v and v > -1e8) if is_f else v >= 0  # NaN, -1e9, -1: the Python's "not yet"
            held[n] = float(h)
            if not h:
                (fv if is_f else iv)[j] = math.nan if is_f else -1.0
        return fv, np.concatenate((iv, held))



def _ulp32(x: np.ndarray) -> np.ndarray:
    """The binary32 spacing at |x| (x = 0: the smallest normal's, so a state of range 0 is judged absolutely)."""
    a = np.maximum(np.abs(x), np.float64(np.finfo(np.float32).tiny)).astype(np.float32)
    return np.spacing(a).astype(np.float64)


class _Diffs:
    """|c - ref| of every float state on every tick (binary32: enough for a report), judged at the end
    against the state's range over the whole run."""

    def __init__(self, n_ticks: int, n: int) -> None:
        self.d = np.zeros((n_ticks, n), dtype=np.float32)

    def put(self, k: int, got: np.ndarray, ref: np.ndarray) -> None:
        d = np.abs(got - ref)
        d[np.isnan(got) & np.isnan(ref)] = 0.0
        d[np.isnan(d)] = np.inf
        self.d[k] = d

    def worst(self, ticks: int, scale: np.ndarray, tol: np.ndarray, judged: np.ndarray | None = None):
        """(tick of the largest, largest, in ulps, first tick beyond tol, largest in ulps over the judged ticks);
        ``judged``: (ticks, states) bool, the ticks each state is judged on (default every one)."""
        n = self.d.shape[1]
        if ticks == 0:
            z = np.zeros(n)
            return z.astype(np.int64), z, z, np.full(n, -1), z
        d = self.d[:ticks]
        k = np.argmax(d, axis=0)
        m = d[k, np.arange(n)].astype(np.float64)
        u = _ulp32(scale)
        dj = d if judged is None else np.where(judged, d, 0.0)
        over = dj > (tol * u)[None, :]
        first = np.where(over.any(axis=0), np.argmax(over, axis=0), -1)
        return k, m, m / u, first, dj.max(axis=0).astype(np.float64) / u


def compare(log: seamlog.SeamLog, tol_ulps: float = TOL_ULPS, keep_values: bool = False,
            int_ticks: int = INT_TICKS) -> dict:
    """Replay ``log`` through py, py32 and c and compare every matched state after every tick (module doc)."""
    h32 = dict(log.header)
    h32["params"] = {k: f32(v) for k, v in log.header["params"].items()}
    cores = {"py": make_core(h32, "py"), "py32": make_core(h32, "py"), "c": make_core(log.header, "c")}
    cores["py"].float32 = False
    cores["py32"].float32 = True
    sm = StateMap(cores["py"])
    nf, ni = len(sm.floats), len(sm.ints)
    n_ticks = sum(1 for kind, _ in log.items if kind != "event")
    diffs = {"py": _Diffs(n_ticks, nf), "py32": _Diffs(n_ticks, nf)}
    vals = {n: np.zeros((n_ticks, nf), dtype=np.float64) for n in ("c", "py")} if keep_values else None
    scale = np.zeros(nf)
    t_us = np.zeros(n_ticks, dtype=np.int64)
    modes_k = np.zeros(n_ticks, dtype=np.int64)
    i_diff = np.zeros(ni, dtype=np.int64)
    i_first = np.full(ni, -1, dtype=np.int64)
    i_vals: list = [None] * ni
    ticks = active = 0
    modes: set[str] = set()
    event_mism = 0
    for kind, v in log.items:
        if kind == "event":
            got = {n: apply_event(c, v) for n, c in cores.items()}
            if v["op"] in ("arm", "reset") and len({bool(g) for g in got.values()}) != 1:
                event_mism += 1
            continue
        for c in cores.values():
            now = seamlog.load_inputs(c.inputs, v)
            for name in seamlog.SAMPLES:  # every core starts from the binary32 seam (the C cannot do better)
                s = getattr(c.inputs, name)
                s.value = f32(s.value)
            c.tick(now)
        k = ticks
        ticks += 1
        mode = int(cores["c"].mode)
        modes.add(Mode(mode).name)
        t_us[k] = now
        modes_k[k] = mode
        if mode in (Mode.ACTIVE, Mode.DEGRADED):
            active += 1
        cf, ci = sm.read_c(cores["c"])
        pf, pi = sm.read_py(cores["py"])
        qf, _ = sm.read_py(cores["py32"])
        for (j, _), on in zip(sm._while, sm.while_on):
            if not on:
                cf[j] = pf[j] = qf[j] = math.nan
        if vals is not None:
            vals["c"][k] = cf
            vals["py"][k] = pf
        np.maximum(scale, np.where(np.isfinite(pf), np.abs(pf), 0.0), out=scale)
        diffs["py"].put(k, cf, pf)
        diffs["py32"].put(k, cf, qf)
        bad = ci != pi
        if bad.any():
            i_diff[bad] += 1
            new = bad & (i_first < 0)
            for j in np.flatnonzero(new):
                i_first[j] = k
                i_vals[j] = (int(ci[j]), int(pi[j]), now, Mode(mode).name)
    tol = np.array([SLIDING_ULPS if p in SLIDING else tol_ulps for p in sm.floats])
    judged = np.ones((ticks, nf), dtype=bool)
    for prefix, in_modes in JUDGED_IN.items():
        cols = [j for j, p in enumerate(sm.floats) if p.startswith(prefix)]
        on = np.isin(modes_k[:ticks], [int(Mode[m]) for m in in_modes])
        judged[:, cols] = on[:, None]
    kp, mp, up, _, _ = diffs["py"].worst(ticks, scale, tol)
    kq, mq, uq, fq, jq = diffs["py32"].worst(ticks, scale, tol, judged)
    states = []
    for j, path in enumerate(sm.floats):
        k = int(kp[j]) if ticks else -1
        states.append({"state": path, "range": float(scale[j]), "abs": float(mp[j]), "ulps": float(up[j]),
                       "tick": k, "t_us": int(t_us[k]) if k >= 0 else 0,
                       "mode": Mode(int(modes_k[k])).name if k >= 0 else "-", "tol_ulps": float(tol[j]),
                       "first_over_tick": int(fq[j]),
                       "abs_py32": float(mq[j]), "ulps_py32": float(uq[j]), "tick_py32": int(kq[j]),
                       "mode_py32": Mode(int(modes_k[int(kq[j])])).name if ticks else "-",
                       "ulps_judged": float(jq[j])})
    ints = [{"state": path, "ticks_differ": int(i_diff[j]), "first_tick": int(i_first[j]),
             "first": i_vals[j]} for j, path in enumerate(sm.ints)]
    worst = max((s["ulps_judged"] / s["tol_ulps"] for s in states), default=math.inf)
    bad_f = [s["state"] for s in states if not s["ulps_judged"] <= s["tol_ulps"]]
    bad_i = [s["state"] for s in ints if s["ticks_differ"] > int_ticks]
    for s in states:  # JSON: a state that became non-finite in one core only
        for key in ("abs", "ulps", "abs_py32", "ulps_py32", "ulps_judged"):
            if not math.isfinite(s[key]):
                s[key] = str(s[key])
    why = []
    if ticks == 0:
        why.append("no tick replayed")
    elif active == 0:
        why.append("no ACTIVE/DEGRADED tick: no law ran")
    if not states:
        why.append("no state compared")
    if event_mism:
        why.append(f"{event_mism} arm/reset results differ")
    if bad_f:
        why.append(f"{len(bad_f)} states beyond their tolerance ({tol_ulps:g} ulps, {SLIDING_ULPS:g} for the sliding "
                   f"observers and the adaptation) from the float32 core: {', '.join(bad_f[:8])}")
    if bad_i:
        why.append(f"{len(bad_i)} integer states differ on more than {int_ticks} ticks: {', '.join(bad_i[:8])}")
    return {"source": log.source, "law": log.header["law"], "ticks": ticks, "active_ticks": active,
            "modes": sorted(modes, key=lambda m: int(Mode[m])), "tol_ulps": tol_ulps,
            "worst_of_tol": worst if math.isfinite(worst) else str(worst),
            "states": states, "ints": ints, "unmatched": sm.unmatched, "unused": sm.unused, "ok": not why, "why": why,
            **({"values": vals, "paths": sm.floats} if vals is not None else {})}


def table(r: dict, top: int = 25) -> str:
    """The largest divergences of one replay, worst first (ulps of the state's range)."""
    lines = [f"{r['source']}: {r['law']} {r['ticks']} ticks ({r['active_ticks']} active), modes "
             f"{'/'.join(r['modes'])}; {len(r['states'])} float states, {len(r['ints'])} integer states, "
             f"{len(r['unmatched'])} C-only; worst {float(r['worst_of_tol']):.3g} of its tolerance: "
             f"{'ok' if r['ok'] else 'FAIL'}",
             f"  {'state':24s} {'range':>9s} | {'|c-py32|':>9s} {'ulps':>8s} {'judged':>8s} {'tol':>6s} {'tick':>6s} "
             f"{'mode':8s} | {'|c-py|':>9s} {'ulps':>8s} {'tick':>6s} {'mode':8s}"]
    for s in sorted(r["states"], key=lambda s: -float(s["ulps_judged"]) / s["tol_ulps"])[:top]:
        lines.append(f"  {s['state']:24s} {s['range']:9.3g} | {float(s['abs_py32']):9.3g} {float(s['ulps_py32']):8.3g} "
                     f"{float(s['ulps_judged']):8.3g} {s['tol_ulps']:6.0f} {s['tick_py32']:6d} {s['mode_py32']:8s} | {float(s['abs']):9.3g} "
                     f"{float(s['ulps']):8.3g} {s['tick']:6d} {s['mode']:8s}")
    for s in r["ints"]:
        if s["ticks_differ"]:
            lines.append(f"  {s['state']:32s} differs on {s['ticks_differ']} ticks, first at tick "
                         f"{s['first_tick']} (c, py, t_us, mode) = {s['first']}")
    for w in r["why"]:
        lines.append(f"  FAIL: {w}")
    return "\n".join(lines)


def record(out_dir: str, seconds: float, scenarios=("lab", "field"), laws=None) -> list[str]:
    """Record every law on each scenario with the Python controller through every mode (module doc); returns
    the log directories."""
    from firmware.laws import LAW_NAMES
    from sim_target import lockstep
    from sim_target.faults import FaultKnob
    dirs = []
    # the test stroke ends 0.77 s in (lab and field); the pressure loss half a second later DEGRADED for ~0.8 s
    # (RFC on both machines trips BOOM_LIMIT or the motion monitor ~1.1 s after the stroke: it goes SAFE before),
    # the stroke loss SAFE
    t_press = 1.3
    t_stroke = max(3.0, 0.8 * seconds)
    for sc in scenarios:
        for law in laws or LAW_NAMES:
            d = os.path.join(out_dir, f"{sc}_{law}")
            faults = {"p_a": FaultKnob("off", start_s=t_press, end_s=t_press + 0.5),
                      "stroke": FaultKnob("off", start_s=t_stroke)}
            lockstep.run(lockstep.RunConfig(sc, law, duration_s=seconds, log_dir=d, faults=faults))
            dirs.append(d)
    return dirs


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("logs", nargs="*", metavar="LOG")
    ap.add_argument("--record", metavar="DIR", help="first record every law on lab and field into DIR/<scenario>_<law>")
    ap.add_argument("--seconds", type=float, default=8.0, help="length of each recorded run (default 8 s)")
    ap.add_argument("--laws", help="comma-separated laws to record (default: every one of firmware.laws.LAW_NAMES)")
    ap.add_argument("--tol-ulps", type=float, default=TOL_ULPS)
    ap.add_argument("--top", type=int, default=20, help="rows of the table per log (default 20)")
    ap.add_argument("--json", metavar="PATH")
    a = ap.parse_args(argv)
    logs = list(a.logs)
    want_modes = ()
    if a.record:
        logs += record(a.record, a.seconds, laws=a.laws.split(",") if a.laws else None)
        want_modes = RECORD_MODES
    if not logs:
        ap.error("nothing to do: give LOG... and/or --record DIR")
    ok = True
    results = []
    for p in logs:
        r = compare(seamlog.read(seam_path(p)), tol_ulps=a.tol_ulps)
        missing = [m for m in want_modes if m not in r["modes"]]
        if missing:
            r["why"].append(f"the recording never visited {', '.join(missing)}")
            r["ok"] = False
        ok &= r["ok"]
        results.append(r)
        print(table(r, a.top), flush=True)
    if a.json:
        from firmware.files import atomic_write_json
        atomic_write_json(a.json, {"logs": results, "ok": ok})
    print(f"{len(results)} replays: {'every state within tolerance' if ok else 'states DIVERGE'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
