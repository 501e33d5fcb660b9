"""``boom-bench replay LOG``: run a fresh ``firmware.core.Core`` over a seam log and check every command.

LOG is a ``seam.bin`` or a LogDir holding one. The core is built from the header (law, params, float32,
reference); each event record is re-applied between the same ticks (arm, reset, disarm, set_reference,
note_overrun, checking that arm/reset give the recorded answer); each tick record is written into
``core.inputs`` and ticked at its ``now_us``. A valve command matches when ``u_v`` is bit-identical
(packed float64, so -0.0 != 0.0) and ``enable``, ``mode`` and ``faults`` are equal.

JSON (``--json``): {"source", "ticks", "events", "truncated", "mismatches", "first_mismatches": [...],
"exact"}. Exit status 0 when exact, 1 on any mismatch, 2 on an unreadable log.
"""

from __future__ import annotations

import argparse
import os
import struct
import sys

from firmware import seamlog

_D = struct.Struct("<d")


def seam_path(path: str) -> str:
    if os.path.isdir(path):
        p = os.path.join(path, "seam.bin")
        if not os.path.exists(p):
            raise seamlog.SeamLogError(f"{path}: directory holds no seam.bin")
        return p
    return path


def make_core(header: dict, core: str = "py"):
    from firmware.ccore import make_core as make
    core = make(header["params"], law=header["law"], core=core, float32=bool(header.get("float32", False)))
    ref = header["reference"]
    core.set_reference(ref["kind"], **ref.get("args", {}))
    if header.get("nonce_seed") is not None:  # the operator nonces the recorded run published and accepted
        core.seed_nonce(int(header["nonce_seed"]))
    if header.get("machine_id") is not None:  # the recorded run's machine binding (ARM/RESET refusals)
        core.set_machine(int(header["machine_id"]))
    return core


def apply_event(core, ev: dict):
    op, args = ev["op"], ev.get("args") or {}
    if op == "arm":
        return core.arm()
    if op == "reset":
        return core.reset()
    if op == "disarm":
        core.disarm()
    elif op == "set_reference":
        core.set_reference(args["kind"], **args.get("args", {}))
    elif op == "set_excitation":
        core.law.set_plan(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in args.items()})
    elif op == "note_overrun":
        core.note_overrun(int(args.get("missed_cycles", 1)))
    elif op == "note_lateness":
        core.note_lateness(int(args.get("late_us", 0)))
    elif op == "waive_test_stroke":
        core.waive_test_stroke()
    return None


def replay(log: seamlog.SeamLog, keep: int = 10, progress=None, core: str = "py", tolerance_v: float = 0.0,
           params: dict[str, float] | None = None) -> dict:
    """Re-run a core over the log. ``tolerance_v`` 0: u_v bit-identical; > 0: |u_v - recorded| <= it
    (a log recorded with the other core: the C core is binary32). ``params``: another calibration on the
    same inputs (a what-if: the differences are the finding, not a failure; ``max_du_v`` says how far)."""
    kind = core
    header = log.header if params is None else {**log.header, "params": dict(params)}
    core = make_core(header, kind)
    max_du = 0.0
    inputs = core.inputs
    mism = 0
    first: list[dict] = []
    ticks = events = 0
    n_items = len(log.items)
    every = max(1, n_items // 50)
    iu, ie, im, ifl = (seamlog.TICK_FIELDS.index(f) for f in ("u_v", "enable", "mode", "faults"))
    for i, (rec, v) in enumerate(log.items):
        if rec == "event":
            events += 1
            got = apply_event(core, v)
            if v["op"] in ("arm", "reset") and bool(got) != bool(v.get("result")):
                mism += 1
                if len(first) < keep:
                    first.append({"event": v["op"], "index": events, "recorded": v.get("result"), "replayed": got})
            continue
        ticks += 1
        now = seamlog.load_inputs(inputs, v)
        cmd = core.tick(now)
        tm = core.telemetry
        du = abs(cmd.u_v - v[iu])
        if du > max_du:
            max_du = du
        u_bad = (_D.pack(cmd.u_v) != _D.pack(v[iu])) if tolerance_v <= 0.0 else not abs(cmd.u_v - v[iu]) <= tolerance_v
        if (u_bad or bool(cmd.enable) != bool(v[ie]) or int(tm.mode) != v[im]
                or (int(tm.faults) & 0xFFFFFFFFFFFFFFFF) != v[ifl]):
            mism += 1
            if len(first) < keep:
                first.append({"tick": ticks, "now_us": now, "recorded": {"u_v": v[iu], "enable": bool(v[ie]),
                              "mode": v[im], "faults": v[ifl]},
                              "replayed": {"u_v": cmd.u_v, "enable": bool(cmd.enable), "mode": int(tm.mode),
                                           "faults": int(tm.faults)}})
        if progress is not None and i % every == 0:
            progress(i / n_items)
    return {"source": log.source, "ticks": ticks, "events": events, "truncated": log.truncated,
            "mismatches": mism, "first_mismatches": first, "exact": mism == 0 and ticks > 0,
            "core": kind, "tolerance_v": tolerance_v, "max_du_v": max_du, "what_if": params is not None}


def cmd_replay(args: argparse.Namespace) -> int:
    if getattr(args, "whole", False):
        from host_tools.bench.replay_whole import cmd_replay_whole
        return cmd_replay_whole(args)
    from host_tools.bench.progress import Progress
    try:
        log = seamlog.read(seam_path(args.log))
    except seamlog.SeamLogError as e:
        print(f"boom-bench replay: {e}", file=sys.stderr)
        return 2
    params = None
    if args.calibration:
        from firmware.calibration import load
        params = load(args.calibration)
    with Progress("replay") as bar:
        res = replay(log, progress=bar, core=args.core, tolerance_v=args.tolerance_v, params=params)
    if params is not None:
        res["calibration"] = args.calibration
        print(f"what-if: {args.calibration} on the inputs of {res['source']} ({res['ticks']} ticks): "
              f"{res['mismatches']} commands differ from the recorded run, largest valve difference "
              f"{res['max_du_v']:.4g} V")
        if args.json:
            from host_tools.bench.cli import write_json
            write_json(res, args.json)
        return 0 if res["ticks"] > 0 else 1
    note = " (last record truncated, ignored)" if res["truncated"] else ""
    print(f"replayed {res['ticks']} ticks, {res['events']} operator events from {res['source']}{note}: "
          + (("every valve command identical (bit-for-bit)" if args.tolerance_v <= 0.0 else
              f"every mode, enable and fault word identical, valve commands within {args.tolerance_v} V")
             if res["exact"] else f"{res['mismatches']} mismatches"))
    for m in res["first_mismatches"]:
        print(f"  mismatch: {m}")
    if args.json:
        from host_tools.bench.cli import write_json
        write_json(res, args.json)
    return 0 if res["exact"] else 1


def register(subparsers) -> None:
    from hal.cliutil import calibration_file
    p = subparsers.add_parser("replay", help="re-run the firmware core over a seam log; check every command")
    p.add_argument("log", metavar="LOG", help="seam.bin, or a log directory holding one")
    p.add_argument("--json", metavar="PATH")
    p.add_argument("--core", choices=("py", "c"), default="py", help="core to replay with: py or c (firmware/c)")
    p.add_argument("--whole", action="store_true",
                   help="LOG is a log directory: feed the frames and serial bytes the run received into the whole "
                        "controller (py: the Python HAL and core; c: the C application) at their recorded times "
                        "and check every frame it sends against the recorded ones (host_tools/bench/replay_whole.py)")
    p.add_argument("--lsb", type=int, default=1, metavar="N",
                   help="with --whole: a command signal (the spool setpoint) may differ by N LSB (default 1: "
                        "float32 rounding at a boundary), counted")
    p.add_argument("--tolerance-v", type=float, default=0.0, metavar="V",
                   help="accept valve commands within V of the recorded ones (default 0: bit-identical); "
                        "for a log recorded with the other core")
    p.add_argument("--calibration", type=calibration_file, default=None, metavar="FILE",
                   help="a what-if: run this calibration instead of the log's on the same inputs and report how "
                        "far its commands differ (exit 0; no bit-for-bit verdict)")
    p.set_defaults(func=cmd_replay)
