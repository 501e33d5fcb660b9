"""Shared pytest setup: leak checks (CAN buses, threads, child processes) and environment markers."""

from __future__ import annotations

import json
import math
import os
import resource
import threading
import time

# One BLAS thread per process: the suite already runs two xdist workers (and forked pools) on two cores,
# and OpenBLAS threads on top of that spin against each other (identify: 9 instead of 11 CPU-s per fit).
# Set before numpy loads here or in any child; the results are the same bits (checked on identify and
# the field excitation), and no longer depend on the machine's core count.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import pytest  # noqa: E402


def _virtual_bus_count() -> int:
    try:
        from can.interfaces import virtual
    except Exception:  # python-can missing: nothing to leak
        return 0
    with virtual.channels_lock:
        return sum(len(v) for v in virtual.channels.values())


def _children() -> set[int]:
    pids: set[int] = set()
    task_dir = f"/proc/{os.getpid()}/task"
    try:
        for tid in os.listdir(task_dir):
            try:
                with open(f"{task_dir}/{tid}/children") as fh:
                    pids.update(int(p) for p in fh.read().split())
            except OSError:
                pass
    except OSError:
        pass
    # zombies are reaped by their owner; count only live ones
    live = set()
    for pid in pids:
        try:
            with open(f"/proc/{pid}/stat") as fh:
                if fh.read().split()[2] != "Z":
                    live.add(pid)
        except OSError:
            pass
    return live


def _process_lifetime_threads() -> set[int]:
    """Threads of a library's process-wide pool, started on its first use and by design never stopped (so
    started inside whichever test uses the library first, not that test's to stop): distributed's offload
    executor (``distributed.utils._offload_executor``, one thread; a LocalCluster's in-process scheduler
    materialises every task graph on it). Everything a Client or LocalCluster starts itself is still checked."""
    import sys
    ex = getattr(sys.modules.get("distributed.utils"), "_offload_executor", None)
    return {t.ident for t in getattr(ex, "_threads", ())}


@pytest.fixture(autouse=True)
def no_leaks():
    """Fail a test that leaves a python-can bus open, a thread running or a child process alive."""
    buses0 = _virtual_bus_count()
    threads0 = {t.ident for t in threading.enumerate()}
    kids0 = _children()
    yield
    deadline = time.monotonic() + 2.0
    while True:
        lifetime = _process_lifetime_threads()
        leaked_threads = [t for t in threading.enumerate()
                          if t.ident not in threads0 and t.ident not in lifetime and t.is_alive()]
        leaked_kids = _children() - kids0
        if (not leaked_threads and not leaked_kids) or time.monotonic() > deadline:
            break
        time.sleep(0.02)
    problems = []
    if _virtual_bus_count() > buses0:
        problems.append(f"{_virtual_bus_count() - buses0} python-can virtual bus(es) not shut down")
    if leaked_threads:
        problems.append(f"threads left running: {[t.name for t in leaked_threads]}")
    if leaked_kids:
        problems.append(f"child processes left running: {sorted(leaked_kids)}")
    if problems:
        pytest.fail("resource leak: " + "; ".join(problems))


# OPENBOOM_CPU_DURATIONS=FILE: one JSON line per test (setup + call + teardown): its CPU seconds in this
# process and in the children it reaped (forked pools, subprocesses), and its wall seconds. On a shared box
# the wall time says how busy the box was; the CPU time is the test's own cost (what the suite's budget
# is made of): `python -m host_tools.dev.cpu_durations FILE` ranks them.
_CPU_LOG = os.environ.get("OPENBOOM_CPU_DURATIONS")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    if not _CPU_LOG:
        yield
        return
    ch0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    c0, w0 = time.process_time(), time.monotonic()
    yield
    c1, w1 = time.process_time(), time.monotonic()
    ch1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    kids = (ch1.ru_utime + ch1.ru_stime) - (ch0.ru_utime + ch0.ru_stime)
    line = json.dumps({"test": item.nodeid, "cpu_s": round(c1 - c0, 3), "children_cpu_s": round(kids, 3),
                       "wall_s": round(w1 - w0, 3), "worker": os.environ.get("PYTEST_XDIST_WORKER", "")})
    with open(_CPU_LOG, "a", encoding="utf-8") as fh:  # one short line per write: workers may share the file
        fh.write(line + "\n")


def have_vcan0() -> bool:
    return os.path.exists("/sys/class/net/vcan0")


# On vcan0 the real-time loops (controller, plant, excite) run SCHED_FIFO (`--rt-priority`), as the
# controller does on its target, where permitted (root: CI, inside user-mode Linux). There one guest CPU
# carries every node of the bench, and the plant stands for physics and the devices' own hardware, which
# nothing on a real bus holds up; under the default scheduler either 1 ms loop waited behind the other's
# work and any third process (test_two_process's flood case went SAFE on OVERRUN in about half the runs;
# with both loops FIFO none did, measured). The flood's per-frame work stays the controller's own, inside
# its tick, so that test still fails when draining it does not fit the period. Over the websocket relay
# (make test) the loops keep the default scheduler.
VCAN_RT = 10 if hasattr(os, "geteuid") and os.geteuid() == 0 else 0


# Scheduling for `make test` (pytest-xdist --dist loadgroup --no-loadscope-reorder): a module whose tests share
# one expensive computation (a module-level cache of SIL runs) is one xdist group, so one worker computes it
# once instead of both computing it; and the longest work is queued first, so the two workers finish
# together instead of one running a 3-minute group alone at the end. Ranks by CPU time (OPENBOOM_CPU_DURATIONS,
# session 9): identify_machines ~95 s, faults ~80, control_quality's compare_shared group ~78, identify_sil ~76,
# identify ~52 (the identification modules fork pools of 2), then the rest.
FIRST = ("test_identify_machines.py", "test_faults.py", "test_control_quality.py", "test_identify_sil.py",
         "test_identify.py", "test_sil.py", "test_plant.py", "test_memory.py", "test_soak.py", "test_realtime_cli.py",
         "test_core_alloc.py", "test_two_process.py")
# lab NRCDC at 16 pi s, whose first 10 pi s are test_lab_first_ranked's NRCDC run (one run, not two: 7 CPU s)
LONG_SPAN_FIRST = ("test_lab_nrcdc_no_worse_than_the_best_fair_baseline",)
GROUPED = ("test_identify_sil.py", "test_identify_machines.py", "test_identify.py", "test_faults.py")


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(FIRST)}
    for item in items:
        name = item.path.name
        if name in GROUPED:
            item.add_marker(pytest.mark.xdist_group(name.removesuffix(".py")))
    # stable: file order kept within a rank, but a compare_runs test asking a longer span of a scenario runs
    # before one asking a shorter span of the same controllers (the long run serves both: SPANS, also_s)
    items.sort(key=lambda it: (rank.get(it.path.name, len(FIRST)), it.originalname not in LONG_SPAN_FIRST))
    if have_vcan0():
        return
    skip = pytest.mark.skip(reason="no SocketCAN vcan0 here: `make test-vcan` runs these inside user-mode Linux "
                            "(apt-get install user-mode-linux), or `sudo make vcan` on a kernel with CAN")
    for item in items:
        if "vcan" in item.keywords:
            item.add_marker(skip)


_COMPARE: dict = {}
# Durations the tests ask compare_runs for, per scenario: a run of one of them gives the shorter ones too
# (lockstep.run's also_s: nothing before step d depends on the duration, so each is the run a d-second
# compare makes, bit for bit); never a longer run than asked for
SPANS = {"field": (60.0, 30.0), "lab": (16 * math.pi, 10 * math.pi)}


@pytest.fixture(scope="session")
def compare_runs():
    """``host_tools.sim.compare.compare`` that runs each (scenario, controller, options) once per worker.

    Every controller of a compare is its own deterministic lockstep run, independent of the others in the
    list, so a test asking for (lab, nrcdc, 16 pi s, seed 1) gets the summary another test already computed;
    the document is assembled as compare assembles it. Tests sharing runs are in one xdist group. A
    run of a duration in ``SPANS`` keeps its scenario's shorter ones as well."""
    import copy

    from host_tools.sim import compare as cmp
    from sim_target.scenarios import SCENARIOS

    def compare(scenario: str, controllers, **kw) -> dict:
        kw.setdefault("progress", False)
        assert not kw.get("keep_series"), "compare_runs keeps summaries only"
        if kw.get("duration_s") is None:
            kw["duration_s"] = SCENARIOS[scenario].duration_s  # what compare runs for None
        asked = dict(kw)

        def key(duration_s: float) -> tuple:
            return tuple(sorted((k, duration_s if k == "duration_s" else v) for k, v in asked.items()
                                if k != "progress"))
        opts = key(kw["duration_s"])
        missing = [c for c in controllers if (scenario, c, opts) not in _COMPARE]
        if missing:
            if kw["duration_s"] in SPANS.get(scenario, ()):
                kw["also_s"] = tuple(d for d in SPANS[scenario] if d < kw["duration_s"])
            doc = cmp.compare(scenario, tuple(missing), **kw)
            docs = {kw["duration_s"]: doc, **doc.pop("also", {})}
            for d, dd in docs.items():
                for c in missing:
                    _COMPARE[(scenario, c, key(d))] = (dd, dd["controllers"][c], dd.get("spray", {}).get(c))
        runs = [_COMPARE[(scenario, c, opts)] for c in controllers]
        spray = {c: r[2] for c, r in zip(controllers, runs) if r[2] is not None}
        out: dict = {}
        for k, v in runs[-1][0].items():  # compare's key order
            if k == "controllers":
                out[k] = {c: r[1] for c, r in zip(controllers, runs)}
                if spray:
                    out["spray"] = spray
            elif k != "spray":
                out[k] = v
        return copy.deepcopy(out)

    return compare
