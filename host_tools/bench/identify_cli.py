"""``boom-bench identify``: identification from a recording or a SIL run; writes a calibration file.

``register(subparsers)`` adds the subcommand to the boom-bench argparse tree (host_tools/bench/cli.py);
``python -m host_tools.bench.identify_cli identify ...`` runs it standalone.

``--log DIR`` reads the recording of ``boom-bench excite``: ``DIR/seam.bin`` (preferred: the core-seam
log already holds every input exactly as the firmware decoded it from can.log and imu.sbg through the
hal drivers, on the controller's 1 ms grid, plus the applied valve command), restricted to the span in
which the valve was enabled; the controller parameters in its header are the starting calibration
(geometry). A directory with only ``signals.npz`` (uniform-time arrays t_s, stroke_m, p_a_pa, p_b_pa,
imu_roll_rad, imu_rate_rad_s, u_v and optionally spool, ``--save-signals``) is read as well.
``--sil`` runs ``boom-bench excite`` on the lockstep SIL (real drivers, virtual CAN + pty, the plant's
own sensor models) into ``--log-dir`` and then identifies from that log alone.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile

import numpy as np

from host_tools.bench import identify as ident
from host_tools.bench.ident.recording import recording_from_seam
from host_tools.bench.ident.verdict import verdict


def calibration_from(base: dict[str, float], res: ident.Identification, levant_safety: float = 2.0) -> tuple[dict, dict]:
    """Controller parameters with the identified theta, I_P and observer bounds; plus a report dict."""
    from firmware.params import PARAM_TABLE
    out = {k: v for k, v in base.items() if k in PARAM_TABLE}
    notes = {}
    for k in (*ident.THETA_NAMES, "i_p_kgm2"):
        v = res.estimates[k].value
        spec = PARAM_TABLE[k]
        if not spec.lo <= v <= spec.hi:
            notes[k] = f"identified {v:.4g} outside {spec.lo}..{spec.hi}; clamped"
            v = min(max(v, spec.lo), spec.hi)
        out[k] = v
    # the chamber volumes theta4..6 were identified with (eq. 6-7: the law uses beta_e / V, so theta5 with
    # the data-sheet volume would put the dead-volume error back into the controller)
    dv = float(res.options.get("dead_volume_add_m3") or 0.0)
    if dv:
        for k in ("v01_m3", "v02_m3"):
            out[k] = float(base[k]) + dv
        notes["dead_volume"] = f"v01_m3/v02_m3 corrected by {dv * 1e6:+.2f} cm^3 (identified)"
    # Levant bounds from the residual disturbance (still platform: a floor keeps field disturbances in view)
    l1 = max(levant_safety * res.disturbance["d1_ddot_max_rad_s4"], PARAM_TABLE["ftdo_l1"].default)
    l2 = max(levant_safety * res.disturbance["d2_dot_max_per_m_s4"], PARAM_TABLE["ftdo_l2"].default)
    out["ftdo_l1"], out["ftdo_l2"] = l1, l2
    k3 = out.get("k3", PARAM_TABLE["k3"].default)

    def interlock(k3_try: float) -> float:
        """The core's own gain interlock (Core.gain_check: implemented error dynamics over the stroke)."""
        from firmware.core import Core
        return Core({**out, "k3": k3_try}).gain_min_eig

    lam = interlock(k3)
    if lam <= 0:
        lo, hi = k3, 1e4
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            if interlock(mid) > 0:
                hi = mid
            else:
                lo = mid
        notes["k3"] = (f"raised from {k3:.4g} to {hi * 1.05:.4g} so that the gain interlock's Lambda is positive "
                       "definite over the stroke")
        out["k3"] = hi * 1.05
        lam = interlock(out["k3"])
    report = {"ftdo_l1": l1, "ftdo_l2": l2, "eq29_lambda_min": lam, "notes": notes}
    return out, report


def _load_signals(d: str) -> ident.Recording:
    path = os.path.join(d, "signals.npz")
    if not os.path.isdir(d):
        raise NotADirectoryError(f"--log {d}: not a directory")  # bad input: exit 2, not 3
    if not os.path.exists(path):
        raise ident.IdentificationError(f"--log {d}: neither seam.bin nor signals.npz in it")
    try:
        z = np.load(path)
    except Exception as e:  # noqa: BLE001 - any unreadable file is reported the same way
        raise ident.IdentificationError(f"{path}: not a readable .npz ({e})") from e
    missing = [k for k in ("t_s", *ident.CHANNELS) if k not in z.files]
    if missing:
        raise ident.IdentificationError(f"{path}: missing array(s) {', '.join(missing)}")
    kw = {k: z[k] for k in ("t_s", *ident.CHANNELS)}
    return ident.Recording(spool=z["spool"] if "spool" in z.files else None, source=path, **kw)


def sil_zero_pressures(scenario: str, seed: int, log_dir: str, params_path: str | None = None) -> dict[str, float]:
    """``boom-bench zero --sil --pump-off``: the pressure-transducer offsets of this rig (vented, pinned)."""
    from firmware import seamlog
    from host_tools.bench import zero as bench_zero
    bench_zero.record_hold_sil(log_dir, scenario, seed=seed, duration_s=3.0, pump_off=True, plant_file=params_path)
    res = bench_zero.zero(seamlog.read(os.path.join(log_dir, "seam.bin")), pump_off=True)
    return {it["param"]: float(it["value"]) for it in res["items"].values()
            if it.get("status") == "measured" and it.get("param") in ("p_a_offset_pa", "p_b_offset_pa")}


def sil_excite(scenario: str, seed: int, log_dir: str, params_path: str | None = None,
               duration_s: float = 60.0, progress: bool = True, zero_pressures: bool = True,
               check_s: float = 0.0, target_ci: float = 0.05) -> dict:
    """The bench sequence on the lockstep SIL (still platform, real drivers): ``boom-bench zero --pump-off``
    (pressure offsets into the calibration, as one does before identifying: a 0.2 MPa offset is 2 % on
    theta4 through sqrt(Ps - P)), then ``boom-bench excite`` with the identification plan into ``log_dir``
    (the machine's plan: ``excite_cli.machine_plan``). ``check_s`` > 0: the information check extends the run
    up to that many seconds of excitation (host_tools.bench.information)."""
    from firmware.params import defaults
    from host_tools.bench import excite_cli as bench_excite
    from host_tools.bench.progress import Progress
    from sim_target.params import load_plant, nominal_calibration
    plan, des = bench_excite.machine_plan(scenario, seed, duration_s, params_path)
    if des is not None and progress:
        print(des.describe(), file=sys.stderr)
    cal = None
    offsets: dict[str, float] = {}
    if zero_pressures:
        offsets = sil_zero_pressures(scenario, seed, os.path.join(log_dir, "zero"), params_path)
        ps = load_plant(params_path or scenario)
        # the user's starting calibration: the data sheet and the machine's commissioned gains ([controller])
        cal = {**defaults(), **nominal_calibration(ps.nominal), **ps.controller, **offsets}
    check = bench_excite.sil_checks(log_dir, plan, des, cal, check_s, target_ci,
                                    echo=None if progress else (lambda s: None))
    with Progress("sil excite", enabled=None if progress else False) as bar:
        out = bench_excite.run_sil(scenario, plan, log_dir, seed=seed, params_path=params_path, calibration=cal,
                                   progress=bar, check=check)
    out["pressure_offsets_pa"] = offsets
    out["plan"] = plan
    inner = getattr(check, "check", check)
    out["last_check"] = inner.last if inner is not None else None   # (Identification, Verdict, duration_s)
    return out


def cmd_identify(args: argparse.Namespace) -> int:
    from firmware import calibration
    from hal.cliutil import progress_enabled
    from host_tools.bench import sil_ident
    truth = None
    from firmware.params import defaults
    if args.sil:
        from sim_target.params import load_plant
        log_dir = args.log_dir or tempfile.mkdtemp(prefix="boom-identify-")
        summary = sil_excite(args.scenario, args.seed, log_dir, args.params, args.duration,
                             check_s=args.max_duration, target_ci=args.target_ci)
        if not summary["completed"]:
            raise ident.IdentificationError(f"SIL excitation aborted: {summary['reason']} (log in {log_dir})")
        rec, base = recording_from_seam(os.path.join(log_dir, "seam.bin"))
        truth = sil_ident.true_params(load_plant(args.params or args.scenario).truth)
    elif os.path.exists(os.path.join(args.log, "seam.bin")):
        rec, base = recording_from_seam(os.path.join(args.log, "seam.bin"))
        base = {**defaults(), **base}
    else:
        rec = _load_signals(args.log)
        base = defaults()
    if not args.sil and args.calibration:
        base = calibration.load(args.calibration)
    if args.save_signals:
        os.makedirs(args.save_signals, exist_ok=True)
        np.savez(os.path.join(args.save_signals, "signals.npz"),
                 **{k: getattr(rec, k) for k in ("t_s", *ident.CHANNELS)}, **({"spool": rec.spool} if rec.spool is not None else {}))
    dv = None if args.dead_volume_cm3 is None else args.dead_volume_cm3 * 1e-6
    last = summary.get("last_check") if args.sil else None
    if last is not None and args.fc is None and dv is None and abs(last[2] - rec.duration_s) < 0.01:
        # the information check identified this very log (flushed when the excitation ended; the disarm
        # adds at most a tick or two): the same default options, so its result is the answer
        res = last[0]
    else:
        res = ident.identify(rec, base, ident.Options(progress=progress_enabled(args), fc_hz=args.fc, dead_volume_add_m3=dv))
    doc = res.to_json(truth)
    cal, rep = calibration_from(base, res)
    doc["calibration"] = rep
    v = verdict(res, args.target_ci, rec.duration_s)
    doc["verdict"] = v.to_json()
    if args.sil:
        doc["excite"] = {k: summary[k] for k in ("excited_s", "segments", "information", "probe") if k in summary}
    refused = None
    if args.out and (v.usable or args.write_unusable):
        from host_tools.bench import calibration_cli
        calibration_cli.save_identified(
            args.out, cal, base, usable=v.usable, source=rec.source, start_file=args.calibration,
            plant=(args.params or args.scenario) if args.sil else None,
            comment=f"identified by boom-bench identify from {rec.source}"
            + ("" if v.usable else "; NOT USABLE (written with --write-unusable): "
               + "; ".join(f"{k} {w}" for k, w in v.weak.items())))
        doc["calibration"]["path"] = args.out
    elif args.out:
        refused = args.out
    print(f"{'param':10s} {'value':>12s} {'ci95 lo':>12s} {'ci95 hi':>12s}" + ("  true" if truth else ""))
    for name, p in doc["params"].items():
        line = f"{name:10s} {p['value']:12.5g} {p['ci95'][0]:12.5g} {p['ci95'][1]:12.5g}"
        if "true" in p:
            line += f"  {p['true']:.5g} ({100 * (p['value'] / p['true'] - 1):+.2f} %)"
        print(line)
    print(f"fit R^2: x2 {res.mech.r2:.5f}, x3 {res.hyd.r2:.5f}; cond {res.mech.cond:.3g}, {res.hyd.cond:.3g}; "
          f"Levant L1 {rep['ftdo_l1']:.3g}, L2 {rep['ftdo_l2']:.3g}; eq. 29 min eig {rep['eq29_lambda_min']:.3g}")
    print(nuisance_line(res.options))
    for line in v.lines(args.target_ci):
        print(line)
    if args.report:
        from host_tools import verdict as vt
        from host_tools.report import write_identify_report
        rows = vt.identify_verdict(v, args.target_ci, [] if v.usable else next_commands(args, v, rec.duration_s))
        doc["verdict"]["table"] = rows
        path = write_identify_report(res, args.report, base, truth, verdict_rows=rows)
        print(f"boom-bench identify: wrote {path}", file=sys.stderr)
    if args.json:
        from host_tools.bench.cli import write_json
        write_json(doc, args.json)
    if refused:
        print(f"boom-bench identify: calibration not written to {refused}: not usable ("
              + "; ".join(f"{k} {w}" for k, w in {**v.weak, **v.edges}.items())
              + "). " + ("Would help: " + "; ".join(v.advice) if v.advice else "")
              + " (--write-unusable writes it anyway)", file=sys.stderr)
    if not v.usable and not args.write_unusable:
        # a verdict failed (exit 1, hal.cliutil) and what to run next, as commands
        for line in next_commands(args, v, rec.duration_s):
            print(f"next: {line}", file=sys.stderr)
        return 1
    return 0


def next_commands(args: argparse.Namespace, v, duration_s: float) -> list[str]:
    """What to run after a refusal, as commands: the same identification with what the verdict's largest
    variance parts ask for (a longer record, a measured dead volume, a larger amplitude, the IMU's timing)."""
    import math
    import shlex
    parts = set()
    for why in v.weak.values():
        for key, text in (("regression", "fit's own noise"), ("dead_volume", "dead volume"), ("imu", "IMU delay"),
                          ("coulomb", "friction")):
            if text in why:
                parts.add(key)
    if v.edges:
        parts.add("dead_volume" if any("dead" in k for k in v.edges) else "imu")
    if args.sil:
        base = ["boom-bench", "identify", "--sil", "--scenario", args.scenario, "--seed", str(args.seed)]
        if args.params:
            base += ["--plant", args.params]
    else:
        base = ["boom-bench", "identify", "--log", args.log]
        if args.calibration:
            base += ["--calibration", args.calibration]
    if args.out:
        base += ["--out", args.out]
    out = []
    extra: list[str] = []
    if "regression" in parts:
        longer = max(duration_s * 1.5, math.ceil(v.duration_factor * duration_s / 10) * 10
                     if math.isfinite(v.duration_factor) else 0.0)
        if args.sil:
            extra += ["--max-duration", f"{max(longer, args.max_duration * 1.5):.0f}"]
        else:
            out.append(f"record longer (about {longer:.0f} s of excitation): boom-bench excite --can ... --serial "
                       f"... --calibration FILE --duration {longer:.0f} --arm --log-dir DIR, then identify --log DIR")
    if "dead_volume" in parts:
        out.append("measure the hoses and fittings between the valve and each chamber (inner volume per side, cm^3, "
                   "beyond the data sheet's dead volume) and give it:")
        extra += ["--dead-volume-cm3", "CM3"]
    if extra:
        out.append(" ".join(shlex.quote(a) for a in base + extra))
    if "coulomb" in parts:
        out.append("a larger amplitude moves the joint further between friction reversals: boom-bench excite ... "
                   "--amplitude V (about 1.5x the plan's) --arm --log-dir DIR, then boom-bench identify --log DIR")
    if "imu" in parts:
        out.append("check the IMU's timing: its latency against the CAN channels is poorly determined (boom-bench "
                   "decode LOGDIR --json - shows the frame times; the SBG output rate and the serial link's latency)")
    return out


def nuisance_line(o: dict) -> str:
    """One line on what identify chose besides theta (the quantities a reviewer checks first)."""
    parts = []
    if o.get("imu_delay_s") is not None:
        parts.append(f"IMU delay {o['imu_delay_s'] * 1e3:.1f} ms")
    if o.get("coulomb_eps_rad_s") is not None:
        parts.append(f"Coulomb eps {o['coulomb_eps_rad_s'] * 1e3:.2f} mrad/s")
    sd = o.get("nuisance_std", {}).get("dead_volume_add_m3")
    dv = f"dead volume {o.get('dead_volume_add_m3', 0.0) * 1e6:+.1f} cm^3"
    parts.append(dv + (f" +- {sd * 1e6:.1f}" if sd else "") + f" ({o.get('dead_volume_note', '')})")
    sm = o.get("spool_model")
    if sm:
        parts.append(f"spool model {sm['freq_hz']:.1f} Hz, damping {sm['damping']:.2f}, delay {sm['delay_ms']:.1f} ms "
                     f"({'used' if sm.get('used') else 'not used'}: x3 residual x{sm['x3_residual_ratio']:.2f} "
                     "against the interpolated reports)")
    off = o.get("pressure_offsets_pa")
    if off:
        parts.append(f"pressure offsets {off[0] / 1e3:+.1f} / {off[1] / 1e3:+.1f} kPa")
    if o.get("gyro_noise_std_rad_s"):
        parts.append(f"gyro noise {math.degrees(o['gyro_noise_std_rad_s']):.3f} deg/s")
    return "chosen: " + "; ".join(parts)


def register(subparsers) -> None:
    from hal.cliutil import calibration_file, plant_arg, retire
    p = subparsers.add_parser("identify", help="identify theta1..theta6 (eq. 14) and size the observers")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--log", metavar="DIR", help="recording directory (signals.npz)")
    src.add_argument("--sil", action="store_true", help="run the excitation against the SIL plant")
    p.add_argument("--plant", dest="params", type=plant_arg, metavar="PLANT",
                   help="with --sil: the machine, a shipped plant set or a plant TOML (default: the scenario's)")
    retire(p, "--params", "--plant")
    p.add_argument("--scenario", choices=("lab", "field"), default="lab")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--calibration", type=calibration_file, metavar="FILE", help="starting calibration (geometry) for --log")
    p.add_argument("--log-dir", metavar="DIR", help="with --sil: keep the excitation log here (default: a temp dir)")
    p.add_argument("--duration", type=float, default=60.0, help="with --sil: excitation seconds (default 60)")
    p.add_argument("--fc", type=float, default=None, help="equation filter cut-off, Hz (default: automatic)")
    p.add_argument("--dead-volume-cm3", type=float, default=None, metavar="CM3",
                   help="a measured correction to both chamber volumes against the data sheet, cm^3 (default: "
                        "profiled from the recording)")
    p.add_argument("--out", metavar="FILE", help="write the identified calibration TOML here (only if it is usable: "
                   "exit 1 and nothing written otherwise)")
    p.add_argument("--write-unusable", action="store_true", help="write --out even when the verdict is not usable")
    p.add_argument("--target-ci", type=float, default=0.05,
                   help="target relative 95 %% interval on theta4..6 and I_P (default 0.05)")
    p.add_argument("--max-duration", type=float, default=180.0, metavar="S",
                   help="with --sil: the information check may extend the run up to S s of excitation (default "
                        "180; 0: no check)")
    p.add_argument("--save-signals", metavar="DIR", help="also write the recording as DIR/signals.npz")
    p.add_argument("--json", metavar="PATH")
    p.add_argument("--report", metavar="DIR", help="write report.md with plots (fits, residual spectra, estimates, "
                   "dead-volume profile) here")
    p.set_defaults(func=_guarded(cmd_identify))


def _guarded(fn):
    def run(args):
        if getattr(args, "params", None) and not getattr(args, "sil", False):
            print("boom-bench identify: --plant only applies with --sil", file=sys.stderr)
            return 2
        try:
            return fn(args)
        except ident.IdentificationError as e:
            print(f"boom-bench identify: {e}", file=sys.stderr)
            return 3
    return run


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="boom-bench")
    sub = ap.add_subparsers(dest="cmd", required=True)
    register(sub)
    args = ap.parse_args(argv)
    from hal.cliutil import run_cli
    return run_cli(f"boom-bench {args.cmd}", lambda: args.func(args))


if __name__ == "__main__":
    sys.exit(main())
