"""What a failed real-time test says: did the host miss the deadlines the test needs, or did the controller
misbehave on time? From the controller's and the plant's loop figures and the seam log's input ages.

``diagnose(ctl, plant, seam_path, limits, busy)`` -> one paragraph: the measured lateness of both loops, the
CPU each loop's tick took (its process's CPU time per tick, ``loop.cpu_us``), how busy the machine was
(``busy_share``) and the worst age of every input the controller used (now - sample time, from the seam
log), each beside what the test allows, then the verdict: "CONTROLLER" when the controller's own tick
needs more CPU than its period leaves (no host explains that), else "HOST" when a lateness or an age
exceeded its limit before the first fault (the box did not give the loops the CPU their ticks fit in),
else "CONTROLLER" (the host kept the deadlines and the controller still went SAFE: a defect).
"""

from __future__ import annotations

import os

PERIOD_US = 1000
# The share of the 1 ms period a loop's tick may take of its process's CPU time: the loop then keeps its
# deadlines on a CPU of its own (the target), whatever else a test machine runs beside it. Measured: the
# controller 189 us of CPU per tick, the plant about 190 us (python-can-remote, a busy 2-core host).
CPU_SHARE_MAX = 0.8
# Inside user-mode Linux: the guest (every node of the bench on one pinned host CPU) needs most of it; below
# this share the host, not the code under test, held the loops back
HOST_SHARE_MIN = 0.9

# seam-log channel -> the calibration key of its freshness limit
FRESHNESS = {"stroke_m": "timeout_stroke_us", "p_a_pa": "timeout_pressure_us", "p_b_pa": "timeout_pressure_us",
             "imu_roll_rad": "timeout_imu_us", "imu_rate_rad_s": "timeout_imu_us", "valve_spool": "timeout_valve_us"}


def input_ages(seam_path: str, until_us: int | None = None) -> dict[str, tuple[int, int]]:
    """channel -> (worst age in us, controller time of it) over the ticks up to ``until_us``, once fresh."""
    from firmware import seamlog
    log = seamlog.read(seam_path)
    names = seamlog.TICK_FIELDS
    i_now = names.index("now_us")
    out: dict[str, tuple[int, int]] = {}
    idx = {ch: names.index(f"{ch}.t_us") for ch in FRESHNESS}
    for v in log.ticks:
        now = v[i_now]
        if until_us is not None and now > until_us:
            break
        for ch, i in idx.items():
            t = v[i]
            if t <= 0:
                continue  # not seen yet
            age = now - t
            if age > out.get(ch, (-1, 0))[0]:
                out[ch] = (age, now)
    return out


def first_fault(ctl: dict) -> tuple[float, str] | None:
    for tr in ctl.get("transitions", []):
        if tr["mode"] == "SAFE":
            return tr["t_s"], ",".join(tr.get("faults") or []) or "?"
    return None


def cpu_busy() -> tuple[int, int]:
    """(busy, total) jiffies of the machine so far (/proc/stat), for ``busy_share``."""
    try:
        with open("/proc/stat") as fh:
            v = [int(x) for x in fh.readline().split()[1:8]]
    except (OSError, ValueError):
        return 0, 0
    return sum(v) - v[3] - v[4], sum(v)  # all but idle and iowait


def host_cpu() -> tuple[float, float] | None:
    """(host CPU s, wall s) the whole user-mode Linux guest got so far, from run-in-uml.sh's sampler (the
    file ``UML_HOST_CPU_FILE``, every 0.5 s); None outside UML."""
    path = os.environ.get("UML_HOST_CPU_FILE")
    if not path:
        return None
    try:
        with open(path) as fh:
            cpu_s, wall_s = (float(x) for x in fh.read().split())
    except (OSError, ValueError):
        return None
    return cpu_s, wall_s


def host_share(before, after) -> float | None:
    """The share of one host CPU the guest got between two ``host_cpu()`` readings (1.0: all of it)."""
    if before is None or after is None or after[1] - before[1] < 1.0:
        return None
    return (after[0] - before[0]) / (after[1] - before[1])


def own_cpu_per_tick(loop: dict, share: float | None = None) -> float | None:
    """A loop's own CPU per tick (us). Inside UML a process's CPU time also counts the time the host took the
    guest's CPU away (the guest cannot see it), so there it is scaled by the share the host gave."""
    cpu, ticks = loop.get("cpu_us"), loop.get("ticks") or 0
    if cpu is None or not ticks:
        return None
    return cpu / ticks * (min(1.0, share) if share is not None else 1.0)


def busy_share(before: tuple[int, int], after: tuple[int, int]) -> float | None:
    """The share of every CPU the machine spent busy between two ``cpu_busy()`` readings."""
    d = after[1] - before[1]
    return (after[0] - before[0]) / d if d > 0 else None


def diagnose(ctl: dict, plant: dict, seam_path: str | None, limits: dict[str, float],
             busy: float | None = None, share: float | None = None) -> str:
    overrun_us = 1000.0 * limits.get("overrun_max_cycles", 2.0)
    lines = []
    host_bad: list[str] = []
    own_bad: list[str] = []  # the loop's own work did not fit: no host explains that
    ff = first_fault(ctl)
    for who, loop in (("controller", ctl.get("loop", {})), ("plant", plant.get("loop", {}))):
        late = loop.get("max_late_us")
        if late is None:
            continue
        lines.append(f"{who} loop: max late {late / 1000:.1f} ms, p99 <= {(loop.get('late_p99_le_us') or 0) / 1000:.1f} ms, "
                     f"{loop.get('missed_periods', '?')} missed periods (the test allows {overrun_us / 1000:.0f} ms)")
        if late > overrun_us:
            host_bad.append(f"the {who} loop was held {late / 1000:.0f} ms")
        ticks, missed = loop.get("ticks") or 0, loop.get("missed_periods") or 0
        cpu = loop.get("cpu_us")
        per_tick = own_cpu_per_tick(loop, share)
        if per_tick is not None and cpu is not None:
            # the loop's own work: its process's CPU per tick against the 1 ms period. Above CPU_SHARE_MAX of
            # it the tick does not fit whatever the host does (the controller's defect); below, periods it
            # missed were the host's (the CPU went to other processes: in UML, every node shares one CPU)
            lines.append(f"{who} loop: {per_tick:.0f} us of CPU per tick ({cpu / 1e6:.2f} s over {ticks} ticks"
                         f"{'' if share is None else f', scaled by the host share {share:.2f}'}; "
                         f"the test needs <= {CPU_SHARE_MAX * PERIOD_US:.0f} us of the {PERIOD_US} us period)")
            if per_tick > CPU_SHARE_MAX * PERIOD_US:
                (own_bad if who == "controller" else host_bad).append(
                    f"the {who} loop's tick needs {per_tick:.0f} us of CPU per {PERIOD_US} us period")
        if ticks and missed > 0.1 * ticks:
            host_bad.append(f"the {who} loop ran {ticks} of {ticks + missed} periods ({100 * ticks / (ticks + missed):.0f} %: "
                            f"the host did not give it the CPU)")
    if seam_path:
        try:
            ages = input_ages(seam_path, None if ff is None else int(ff[0] * 1e6))
        except Exception as exc:  # noqa: BLE001 - a diagnosis must not hide the failure it explains
            ages = {}
            lines.append(f"(seam log unreadable: {exc})")
        for ch, (age, at) in sorted(ages.items()):
            lim = limits.get(FRESHNESS[ch])
            flag = lim is not None and age > lim
            lines.append(f"input {ch}: worst age {age / 1000:.1f} ms at t={at / 1e6:.2f} s (the test allows "
                         f"{(lim or 0) / 1000:.0f} ms){'  <- LATE' if flag else ''}")
            if flag:
                host_bad.append(f"{ch} arrived {age / 1000:.0f} ms old")
    sbg = plant.get("sbg") or {}
    if sbg.get("overflow_bytes") and not plant.get("imu_tcp"):  # (over TCP: the unread pty's, before the connect)
        host_bad.append(f"the IMU pty was not drained: {sbg['overflow_bytes']} bytes dropped by the emulator "
                        "(the kernel's pty worker or the reader was starved)")
    head = f"first SAFE at t={ff[0]:.2f} s on {ff[1]}" if ff else "no SAFE"
    if busy is not None:
        lines.append(f"the machine the loops ran on was {100 * busy:.0f} % busy over the run (every CPU it has)")
    if share is not None:
        lines.append(f"the host gave the user-mode Linux guest {100 * share:.0f} % of its CPU over the run")
        if share < HOST_SHARE_MIN:
            host_bad.append(f"the host gave the guest only {100 * share:.0f} % of the CPU it is pinned to")
    if own_bad:
        verdict = "CONTROLLER: its own work does not fit the deadlines (" + "; ".join(own_bad) + ")"
    elif host_bad:
        verdict = "HOST: the box missed the deadlines this test needs (" + "; ".join(host_bad) + ")"
    else:
        verdict = "CONTROLLER: the host kept every deadline the test needs, so the controller misbehaved"
    return f"{verdict}; {head}\n  " + "\n  ".join(lines)
