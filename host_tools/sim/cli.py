"""`boom-sim`: SIL experiments (compare, faults, robust, soak, campaign) and the plant process (serve).

    boom-sim compare --scenario lab --report out/lab --json out/lab.json
    boom-sim faults --json out/faults.json
    boom-sim serve --can interface=remote,channel=ws://127.0.0.1:54701/ --pty-link /tmp/boom-imu
"""

from __future__ import annotations

import argparse
import sys

from hal.cliutil import add_common, calibration_file, emit_json, plant_arg, progress_enabled
from host_tools.sim.compare import ALL_CONTROLLERS, CONTROLLERS


def _controllers(text: str) -> list[str]:
    names = [c.strip() for c in text.split(",") if c.strip()]
    bad = [c for c in names if c not in ALL_CONTROLLERS]
    if bad or not names:
        raise argparse.ArgumentTypeError(
            f"unknown controller(s) {', '.join(bad) or repr(text)}; choose from {','.join(ALL_CONTROLLERS)}")
    return names


_plant = plant_arg


def _excitation(text: str) -> str:
    """A shipped profile, a terrain class or a roll-record file (loaded now, so its errors come first)."""
    from sim_target.excitation import excitation_names, load_roll_record
    if text in excitation_names() or text == "none":  # none: the chassis still (make_excitation)
        return text
    try:
        load_roll_record(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{exc} (names: {', '.join(excitation_names())})") from None
    return text


def _add_machine(c: argparse.ArgumentParser) -> None:
    c.add_argument("--plant", type=_plant, default=None, metavar="FILE",
                   help="the machine: a plant TOML (schema of sim_target/data/*.toml, docs/own_machine.md) or "
                        "a shipped set (lab, field, field24); default: the scenario's")
    c.add_argument("--excitation", type=_excitation, default=None, metavar="NAME|FILE",
                   help="chassis roll: lab, field (the shipped profiles), rough, smooth, headland, slope "
                        "(seeded terrain classes), or a roll record (CSV t_s,roll_deg|roll_rad, or an SBG log)")


def _sensor_options(args) -> dict:
    import math
    opt: dict = {}
    if getattr(args, "imu_offset", None) is not None:
        opt["imu_mount_offset_rad"] = math.radians(args.imu_offset)
    if getattr(args, "gyro_bias", None) is not None:
        opt["gyro_bias_rad_s"] = math.radians(args.gyro_bias)
    if getattr(args, "canopy", None) is not None:
        h, _, share = args.canopy.partition(",")
        try:
            opt["canopy_m"] = float(h)
            opt["canopy_share"] = float(share) if share else 0.5
        except ValueError:
            raise SystemExit(f"boom-sim: --canopy {args.canopy!r}: give HEIGHT_M[,SHARE], e.g. 0.3,0.5") from None
        if not (0.0 <= opt["canopy_m"] < 3.0 and 0.0 <= opt["canopy_share"] <= 1.0):
            raise SystemExit(f"boom-sim: --canopy {args.canopy!r}: height in [0, 3) m, share in [0, 1]")
    return opt


def _fraction(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number (a fraction: 0.3 = +/-30 %)") from None
    if not 0.0 <= v < 1.0:
        raise argparse.ArgumentTypeError(f"{v} is out of range: a fraction in [0, 1), e.g. 0.3 = +/-30 %")
    return v


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of seconds") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"{v} must be positive (seconds)")
    return v


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="boom-sim", description=__doc__.split("\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("compare", help="lockstep SIL comparison of the controllers (paper Tables 2-4)")
    c.add_argument("--scenario", choices=("lab", "field"), required=True)
    c.add_argument("--controllers", type=_controllers, default=list(CONTROLLERS),
                   help=f"comma-separated subset of {','.join(ALL_CONTROLLERS)} (default: the fair baselines "
                        f"{','.join(CONTROLLERS)}; the -paper variants are the paper's forms)")
    c.add_argument("--duration", type=_positive, default=None, help="simulated seconds (default: the scenario's)")
    c.add_argument("--seed", type=int, default=1)
    c.add_argument("--param-error", type=_fraction, default=0.0,
                   help="draw the model parameters up to +/-F off the data sheet (the nominal calibration a "
                        "user has before identify; seeded)")
    c.add_argument("--truth-error", type=_fraction, default=0.0,
                   help="draw them up to +/-F off the plant's truth instead (an identified calibration's error)")
    _add_machine(c)
    c.add_argument("--imu-offset", type=float, default=None, metavar="DEG",
                   help="IMU mounting roll offset the calibration does not know (default 0: `zero` was run)")
    c.add_argument("--gyro-bias", type=float, default=None, metavar="DEG_S",
                   help="initial gyro bias (default: seeded within +/-0.1 deg/s); it drifts as a random walk")
    c.add_argument("--canopy", default=None, metavar="H[,SHARE]",
                   help="tip sensors see a crop canopy H m high on SHARE of the readings (default share 0.5)")
    c.add_argument("--calibration", type=calibration_file, default=None, metavar="FILE",
                   help="run the controllers on this calibration TOML (yours: from `boom-bench calibration "
                        "from-plant`, `zero` or `identify`) instead of the plant's data sheet; a baseline keeps "
                        "its commissioned [controller.<law>] gains")
    c.add_argument("--json", metavar="PATH")
    c.add_argument("--report", metavar="DIR", help="write a Markdown report with PNG plots into DIR")
    c.add_argument("--jobs", type=int, default=None, help="parallel runs (default: CPU count)")
    c.add_argument("--core", choices=("py", "c"), default="py",
                   help="controller core: py (firmware.core) or c (the C99 core, firmware/c)")
    f = sub.add_parser("faults", help="the closed-loop fault-injection matrix")
    f.add_argument("--json", metavar="PATH")
    f.add_argument("--only", default=None, help="comma-separated case names")
    f.add_argument("--jobs", type=int, default=None)
    f.add_argument("--core", choices=("py", "c"), default="py", help="controller core: py or c (firmware/c)")
    f.add_argument("--calibration", type=calibration_file, default=None, metavar="FILE",
                   help="run every case on this calibration (a case's drawn parameter error is about it; the "
                        "ground-clearance cases keep their tip_min_m)")
    _add_machine(f)
    from host_tools.sim import commission
    commission.register(sub)
    s = sub.add_parser("serve", help="the plant and device emulators in real time on a CAN bus and a pty")
    s.add_argument("--can", required=True, help="python-can config string, e.g. interface=virtual,channel=sil")
    s.add_argument("--scenario", choices=("lab", "field"), default="lab")
    s.add_argument("--seed", type=int, default=1)
    s.add_argument("--duration", type=_positive, default=None)
    _add_machine(s)
    s.add_argument("--pty-link", default=None, help="also make this path a symlink to the IMU pty")
    s.add_argument("--imu-tcp", type=int, default=None, metavar="PORT",
                   help="also serve the IMU byte stream on TCP 127.0.0.1:PORT (0: any free port); the "
                        "controller opens socket://127.0.0.1:PORT. Unlike a pty, loopback TCP is delivered in "
                        "the writer's own system call, so a loaded host cannot hold the IMU back in the kernel")
    s.add_argument("--valve-timeout-ms", type=_positive, default=10.0,
                   help="the valve's own command timeout (default 10 ms, the safety concept's valve-side layer)")
    s.add_argument("--spin-us", type=int, default=150,
                   help="busy-wait this long before each deadline (0: sleep only, less CPU, more jitter)")
    s.add_argument("--rt-priority", type=int, default=0, metavar="N",
                   help="run the plant loop under SCHED_FIFO at priority N (1-99; needs root or CAP_SYS_NICE): "
                        "where the plant and the controller share one CPU, the plant is physics and the "
                        "devices' own hardware, which nothing on the controller's side can hold up")
    from host_tools.sim import robust, soak
    r = sub.add_parser("robust", help="compare --param-error over seeds: the best controller per seed, the targets")
    robust.add_arguments(r)
    k = sub.add_parser("soak", help="a long two-process real-time run (plant, relay, controller) with RSS sampling")
    soak.add_arguments(k)
    from host_tools.sim import campaign
    g = sub.add_parser("campaign", help="a validation campaign (spec TOML) on Dask, results in Parquet; "
                                        "`campaign report DIR` for its report (docs/campaigns.md)")
    campaign.add_arguments(g)
    add_common(p, "boom-sim")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from hal.cliutil import run_cli, setup_logging
    setup_logging(args)
    return run_cli("boom-sim", lambda: _dispatch(args), json_path=getattr(args, "json", None))


def _dispatch(args) -> int:
    if args.cmd == "compare":
        from host_tools.sim import compare as cmp
        keep = args.report is not None
        if args.param_error and args.truth_error:
            print("boom-sim compare: --param-error (about the data sheet) and --truth-error (about the truth) "
                  "exclude each other", file=sys.stderr)
            return 2
        cal = None
        if args.calibration:
            from firmware.calibration import load
            cal = load(args.calibration)
        doc = cmp.compare(args.scenario, args.controllers, args.duration, args.seed, args.param_error,
                          jobs=args.jobs, keep_series=keep, truth_error=args.truth_error, plant=args.plant,
                          excitation=args.excitation, plant_options=_sensor_options(args), core=args.core,
                          calibration=cal, calibration_file=args.calibration, progress=progress_enabled(args))
        series = doc.pop("series", None)
        from host_tools import verdict
        doc["verdict"] = verdict.compare_verdict(doc)
        print(verdict.text(doc["verdict"], f"compare {args.scenario}"))
        print(cmp.table(doc))
        if args.json:
            emit_json(doc, args.json)
            if args.json != "-":
                print(f"wrote {args.json}")
        if args.report:
            from host_tools import report
            path = report.write_compare_report(doc, series or {}, args.report)
            print(f"wrote {path}")
        return 0 if doc["verdict"]["passed"] else 1
    if args.cmd == "faults":
        from host_tools.sim import faults
        return faults.main(args)
    if args.cmd == "robust":
        from host_tools.sim import robust
        return robust.run(args)
    if args.cmd == "campaign":
        from host_tools.sim import campaign
        return campaign.main(args)
    if args.cmd == "soak":
        from host_tools.sim import soak
        return soak.run(args)
    if args.cmd == "serve":
        from sim_target import serve
        return serve.main(args)
    if args.cmd == "commission":
        from host_tools.sim import commission
        return commission.main(args)
    return 2


if __name__ == "__main__":
    sys.exit(main())
