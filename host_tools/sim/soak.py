"""`make soak`: the two-process setup in real time for a chosen duration, with a health report.

    boom-sim soak --duration 1800 --json out/soak.json

Starts a python-can-remote server (``virtual`` backend, bound to 127.0.0.1), the plant process
(``boom-sim serve``) and the controller process (``boomctl run --arm``) on it, the IMU over a pty, lets
them run closed-loop in real time, samples both processes' resident memory from ``/proc/PID/status``
every few seconds, then stops the controller with SIGTERM (the safe-state path) and the plant with SIGINT.

Report (JSON and a short text summary):
``loop``: ticks, deadline misses (ticks started more than one period late), the lateness histogram and
its percentiles (upper bin edges, us), max lateness and work per tick; ``rss_kb``: per process first
sample after warm-up, last, max, growth and a least-squares slope in kB/min; ``counters``: the HAL's
driver counters and the valve emulator's; ``modes_ms``, ``exit``: return codes and whether a traceback
appeared on either stderr (an escaped exception).

The IMU goes over loopback TCP by default (``serve --imu-tcp``, ``boomctl --serial socket://...``):
a pty's bytes reach the reader through a kernel worker thread that a loaded host starves for hundreds of
ms (the 12-minute soak went SAFE on IMU_STALE that way while both processes kept their deadlines);
``--imu pty`` runs the pty path instead.

This shared 2-core box cannot hold the production freshness budget through a websocket relay, so the
controller runs the "loose timing" calibration of tests/test_two_process.py; the soak is about leaks,
escaped exceptions and counters over time, and the lateness figures say what the box did.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time

PY = sys.executable
LOOSE = {  # as tests/test_two_process.py: a loaded box and a websocket relay
    "timeout_stroke_us": 200_000.0, "timeout_pressure_us": 200_000.0, "timeout_imu_us": 250_000.0,
    "timeout_valve_us": 300_000.0, "timeout_tip_us": 1_000_000.0, "overrun_max_cycles": 100.0,
    "stuck_window_us": 500_000.0, "plaus_window_us": 300_000.0,
    "mon_window_us": 300_000.0, "track_window_us": 1_000_000.0, "track_err_max_rad": 0.2, "mon_spool_tol": 0.8, "late_tick_us": 20_000.0, "late_share_max": 0.2,
}


def rss_kb(pid: int) -> int | None:
    try:
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def free_port() -> int:
    """A free TCP port on 127.0.0.1 (the only address these tools bind)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait(pred, proc: subprocess.Popen, what: str, limit_s: float = 30.0) -> None:
    end = time.monotonic() + limit_s
    while time.monotonic() < end:
        if proc.poll() is not None:
            raise RuntimeError(f"{what}: process exited early (rc {proc.returncode})")
        if pred():
            return
        time.sleep(0.05)
    raise RuntimeError(f"{what}: not ready after {limit_s:.0f} s")


def _port_open(port: int) -> bool:
    with socket.socket() as s:
        return s.connect_ex(("127.0.0.1", port)) == 0


def stop_process(proc: subprocess.Popen, sig: int, wait_s: float = 20.0) -> None:
    """Signal, wait, then kill: a child never outlives its caller."""
    if proc.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            proc.send_signal(sig)
        try:
            proc.wait(wait_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _slope_kb_min(samples: list[tuple[float, int]]) -> float:
    n = len(samples)
    if n < 2:
        return 0.0
    mt = sum(t for t, _ in samples) / n
    mv = sum(v for _, v in samples) / n
    den = sum((t - mt) ** 2 for t, _ in samples)
    return 60.0 * sum((t - mt) * (v - mv) for t, v in samples) / den if den else 0.0


def _rss_report(samples: list[tuple[float, int]], warmup_s: float) -> dict:
    after = [(t, v) for t, v in samples if t >= warmup_s] or samples
    if not after:
        return {"samples": 0}
    return {"samples": len(after), "first_kb": after[0][1], "last_kb": after[-1][1],
            "max_kb": max(v for _, v in after), "growth_kb": after[-1][1] - after[0][1],
            "slope_kb_per_min": round(_slope_kb_min(after), 1)}


def _last_json(path: str) -> dict:
    with open(path, encoding="utf-8", errors="replace") as fh:
        lines = fh.read().strip().splitlines()
    for line in reversed(lines):
        if line.strip().startswith("{"):
            return json.loads(line)
    return {}


def _percentiles(hist: dict[str, int]) -> dict[str, int]:
    edges = sorted((int(k), n) for k, n in hist.items())
    total = sum(n for _, n in edges) or 1
    out = {}
    for q in (0.5, 0.9, 0.99, 0.999):
        acc = 0
        for e, n in edges:
            acc += n
            if acc >= q * total:
                out[f"p{q * 100:g}_le_us"] = e
                break
    return out


def _serve_line(path: str, prefix: str) -> str | None:
    try:
        with open(path, encoding="utf-8", errors="replace") as fh:
            for line in fh:
                if line.startswith(prefix):
                    return line[len(prefix):].strip()
    except OSError:
        return None
    return None


def soak(seconds: float, workdir: str, sample_every_s: float = 5.0, scenario: str = "lab",
         progress=None, imu: str = "tcp", calibration: str | None = None, rt_priority: int = 0) -> dict:
    from firmware.calibration import save
    from sim_target.params import load_plant, nominal_calibration

    os.makedirs(workdir, exist_ok=True)
    cal_path = os.path.join(workdir, "cal.toml")
    if calibration is not None:  # the user's, as it is (its own timeouts)
        shutil.copyfile(calibration, cal_path)
    else:
        cal = nominal_calibration(load_plant(scenario).nominal)
        cal.update(LOOSE)
        # named: boomctl --arm presses once the I/O node's NODE_INFO named the machine, and an unnamed
        # calibration is refused there (MACHINE_MISMATCH)
        save(cal_path, cal, comment="soak: nominal set, loose timing (shared box, websocket relay)",
             machine=load_plant(scenario).machine)
    port = free_port()
    can_cfg = f"interface=remote,channel=ws://127.0.0.1:{port}/"
    link = os.path.join(workdir, "imu")
    stats_path = os.path.join(workdir, "ctl.json")
    procs: list[tuple[subprocess.Popen, object, object]] = []

    def start(name: str, argv: list[str]) -> subprocess.Popen:
        out = open(os.path.join(workdir, f"{name}.out"), "w")
        err = open(os.path.join(workdir, f"{name}.err"), "w")
        p = subprocess.Popen(argv, stdout=out, stderr=err, text=True)
        procs.append((p, out, err))
        return p

    rss: dict[str, list[tuple[float, int]]] = {"boomctl": [], "serve": []}
    try:
        # rt_priority (root): the loops SCHED_FIFO at it and the relay, the bus's wire, one below
        chrt = ["chrt", "-f", str(max(1, rt_priority - 1))] if rt_priority and shutil.which("chrt") else []
        server = start("can_remote", [*chrt, PY, "-m", "can_remote", "--interface", "virtual", "--channel",
                                      f"soak-{port}", "-H", "127.0.0.1", "-p", str(port)])
        _wait(lambda: _port_open(port), server, "can_remote server")
        # the chassis still: the controller starts a second or more after the plant, and the first ARM's test
        # stroke then judged a boom swinging with the lab roll at whatever phase it met (INVERTED_STROKE or
        # HARD_OVER, SAFE): a soak measures the loops' endurance, on a parked machine as the operator arms it
        argv = [PY, "-m", "host_tools.sim.cli", "serve", "--can", can_cfg, "--scenario", scenario,
                "--excitation", "none",
                "--seed", "1", "--pty-link", link, "--valve-timeout-ms", "200", "--spin-us", "0",
                "--rt-priority", str(rt_priority)]
        if imu == "tcp":
            argv += ["--imu-tcp", "0"]
        plant = start("serve", argv)
        _wait(lambda: os.path.islink(link), plant, "boom-sim serve")
        serial_url = link
        if imu == "tcp":
            serve_out = os.path.join(workdir, "serve.out")
            _wait(lambda: _serve_line(serve_out, "imu tcp:") is not None, plant, "boom-sim serve IMU TCP")
            serial_url = _serve_line(serve_out, "imu tcp:")
        ctl = start("boomctl", [PY, "-m", "hal.boomctl", "run", "--can", can_cfg, "--serial", serial_url,
                                "--calibration", cal_path, "--scenario", scenario, "--arm", "--quiet",
                                "--spin-us", "0", "--json", stats_path, "--rt-priority", str(rt_priority)])
        t0 = time.monotonic()
        next_sample = 0.0
        while True:
            t = time.monotonic() - t0
            if t >= seconds:
                break
            for p in (ctl, plant, server):
                if p.poll() is not None:
                    raise RuntimeError(f"{p.args[2]} exited during the soak (rc {p.returncode}); see {workdir}")
            if t >= next_sample:
                next_sample += sample_every_s
                for name, p in (("boomctl", ctl), ("serve", plant)):
                    v = rss_kb(p.pid)
                    if v is not None:
                        rss[name].append((round(t, 2), v))
                if progress is not None:
                    progress(t, seconds)
            time.sleep(min(0.2, max(0.01, seconds - t)))
        stop_process(ctl, signal.SIGTERM, 30.0)
        time.sleep(0.5)
        stop_process(plant, signal.SIGINT, 30.0)
        stop_process(server, signal.SIGTERM, 10.0)
    finally:
        for p, out, err in procs:
            stop_process(p, signal.SIGKILL, 5.0)
            out.close()
            err.close()
    errs = {}
    for name in ("boomctl", "serve"):
        with open(os.path.join(workdir, f"{name}.err"), encoding="utf-8", errors="replace") as fh:
            errs[name] = fh.read()
    ctl_doc = _last_json(os.path.join(workdir, "boomctl.out"))
    plant_doc = _last_json(os.path.join(workdir, "serve.out"))
    loop = ctl_doc.get("loop", {})
    warm = min(60.0, 0.2 * seconds)
    return {
        "duration_s": seconds,
        "scenario": scenario,
        "imu_link": imu,
        "exit": {"boomctl_rc": ctl.returncode, "serve_rc": plant.returncode,
                 "traceback": {n: ("Traceback" in e) for n, e in errs.items()}},
        "loop": {"ticks": loop.get("ticks"), "deadline_misses": loop.get("overruns"),
                 "max_late_us": loop.get("max_late_us"), "max_work_us": loop.get("max_work_us"),
                 "late_hist_us": loop.get("late_hist_us", {}), **_percentiles(loop.get("late_hist_us", {}))},
        "rss_kb": {n: _rss_report(s, warm) for n, s in rss.items()},
        "modes_ms": ctl_doc.get("modes_ms"),
        "transitions": ctl_doc.get("transitions"),
        "mode_at_end": ctl_doc.get("mode_at_end"),
        "tracking": ctl_doc.get("tracking"),
        "counters": {"hal": ctl_doc.get("hal"), "valve": plant_doc.get("valve"), "sbg": plant_doc.get("sbg")},
        "workdir": workdir,
    }


def summary(doc: dict) -> str:
    lp = doc["loop"]
    lines = [f"soak {doc['duration_s']:.0f} s ({doc['scenario']}, IMU over {doc.get('imu_link', 'pty')}): boomctl rc {doc['exit']['boomctl_rc']}, "
             f"serve rc {doc['exit']['serve_rc']}, tracebacks {doc['exit']['traceback']}",
             f"loop: {lp['ticks']} ticks, {lp['deadline_misses']} deadline misses, late p50<={lp.get('p50_le_us')} "
             f"p99<={lp.get('p99_le_us')} p99.9<={lp.get('p99.9_le_us')} max {lp['max_late_us']} us, "
             f"max work {lp['max_work_us']} us",
             f"modes: {doc['modes_ms']}"]
    for n, r in doc["rss_kb"].items():
        if r.get("samples"):
            lines.append(f"rss {n}: {r['first_kb']} -> {r['last_kb']} kB (growth {r['growth_kb']} kB, "
                         f"slope {r['slope_kb_per_min']} kB/min, {r['samples']} samples)")
    return "\n".join(lines)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options (``boom-sim soak`` and ``python -m host_tools.sim.soak``)."""
    from hal.cliutil import calibration_file, retire
    p.add_argument("--duration", type=float, default=1800.0, metavar="S", help="seconds (default 1800: 30 min)")
    retire(p, "--minutes", "--duration (seconds)")
    retire(p, "--seconds", "--duration")
    p.add_argument("--calibration", type=calibration_file, default=None, metavar="FILE",
                   help="the controller's calibration, as it is (default: the scenario's data sheet with loose "
                        "freshness timeouts for a shared box)")
    p.add_argument("--json", metavar="PATH")
    p.add_argument("--workdir", default=None, help="keep the processes' output here (default: a temp dir)")
    p.add_argument("--scenario", choices=("lab", "field"), default="lab")
    p.add_argument("--imu", choices=("tcp", "pty"), default="tcp", help="IMU link (default: loopback TCP)")
    p.add_argument("--rt-priority", type=int, default=0, metavar="N",
                   help="run the relay, the plant and the controller SCHED_FIFO (N for the loops; needs root)")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m host_tools.sim.soak", description=__doc__.split("\n")[0])
    add_arguments(p)
    return run(p.parse_args(argv))


def run(a: argparse.Namespace) -> int:
    from hal.cliutil import emit_json, progress_enabled
    seconds = a.duration
    if not seconds > 0:
        print("soak: duration must be positive", file=sys.stderr)
        return 2
    work = a.workdir or tempfile.mkdtemp(prefix="boom-soak-")

    def progress(t: float, total: float) -> None:
        print(f"\rsoak {t:6.0f}/{total:.0f} s", end="", file=sys.stderr, flush=True)

    show = progress_enabled(a)
    doc = soak(seconds, work, sample_every_s=5.0 if seconds > 60 else 1.0, scenario=a.scenario,
               progress=progress if show else None, imu=a.imu, calibration=a.calibration,
               rt_priority=a.rt_priority)
    if show:
        print(file=sys.stderr)
    print(summary(doc))
    if a.json:
        emit_json(doc, a.json, indent=2, sort_keys=True)
        if a.json != "-":
            print(f"wrote {a.json}")
    ok = doc["exit"]["boomctl_rc"] == 0 and doc["exit"]["serve_rc"] == 0 and not any(doc["exit"]["traceback"].values())
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
