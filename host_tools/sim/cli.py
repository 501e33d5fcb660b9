"""`boom-sim`: SIL experiments (compare, faults) and the plant process (serve).

    boom-sim compare --scenario lab --report out/lab --json out/lab.json
    boom-sim faults --json out/faults.json
    boom-sim serve --can interface=remote,channel=ws://127.0.0.1:54701/ --pty-link /tmp/boom-imu
"""

from __future__ import annotations

import argparse
import sys

from host_tools.sim.compare import CONTROLLERS


def _controllers(text: str) -> list[str]:
    names = [c.strip() for c in text.split(",") if c.strip()]
    bad = [c for c in names if c not in CONTROLLERS]
    if bad or not names:
        raise argparse.ArgumentTypeError(
            f"unknown controller(s) {', '.join(bad) or repr(text)}; choose from {','.join(CONTROLLERS)}")
    return names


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
                   help=f"comma-separated subset of {','.join(CONTROLLERS)}")
    c.add_argument("--duration", type=_positive, default=None, help="simulated seconds (default: the scenario's)")
    c.add_argument("--seed", type=int, default=1)
    c.add_argument("--param-error", type=_fraction, default=0.0,
                   help="draw every controller parameter up to +/-F off the plant's truth (seeded)")
    c.add_argument("--json", metavar="PATH")
    c.add_argument("--report", metavar="DIR", help="write a Markdown report with PNG plots into DIR")
    c.add_argument("--jobs", type=int, default=None, help="parallel runs (default: CPU count)")
    f = sub.add_parser("faults", help="the closed-loop fault-injection matrix")
    f.add_argument("--json", metavar="PATH")
    f.add_argument("--only", default=None, help="comma-separated case names")
    f.add_argument("--jobs", type=int, default=None)
    s = sub.add_parser("serve", help="the plant and device emulators in real time on a CAN bus and a pty")
    s.add_argument("--can", required=True, help="python-can config string, e.g. interface=virtual,channel=sil")
    s.add_argument("--scenario", choices=("lab", "field"), default="lab")
    s.add_argument("--seed", type=int, default=1)
    s.add_argument("--duration", type=_positive, default=None)
    s.add_argument("--pty-link", default=None, help="also make this path a symlink to the IMU pty")
    s.add_argument("--imu-tcp", type=int, default=None, metavar="PORT",
                   help="also serve the IMU byte stream on TCP 127.0.0.1:PORT (0: any free port); the "
                        "controller opens socket://127.0.0.1:PORT. Unlike a pty, loopback TCP is delivered in "
                        "the writer's own system call, so a loaded host cannot hold the IMU back in the kernel")
    s.add_argument("--valve-timeout-ms", type=_positive, default=10.0,
                   help="the valve's own command timeout (default 10 ms, the safety concept's valve-side layer)")
    s.add_argument("--spin-us", type=int, default=150,
                   help="busy-wait this long before each deadline (0: sleep only, less CPU, more jitter)")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from hal.cliutil import run_cli
    return run_cli("boom-sim", lambda: _dispatch(args))


def _dispatch(args) -> int:
    if args.cmd == "compare":
        from host_tools.sim import compare as cmp
        keep = args.report is not None
        doc = cmp.compare(args.scenario, args.controllers, args.duration, args.seed, args.param_error,
                          jobs=args.jobs, keep_series=keep)
        series = doc.pop("series", None)
        print(cmp.table(doc))
        if args.json:
            cmp.write_json(doc, args.json)
            print(f"wrote {args.json}")
        if args.report:
            from host_tools import report
            path = report.write_compare_report(doc, series or {}, args.report)
            print(f"wrote {path}")
        return 0
    if args.cmd == "faults":
        from host_tools.sim import faults
        return faults.main(args)
    if args.cmd == "serve":
        from sim_target import serve
        return serve.main(args)
    return 2


if __name__ == "__main__":
    sys.exit(main())
