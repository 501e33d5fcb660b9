"""Shared pytest setup: leak checks (CAN buses, threads, child processes) and environment markers."""

from __future__ import annotations

import os
import threading
import time

import pytest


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


@pytest.fixture(autouse=True)
def no_leaks():
    """Fail a test that leaves a python-can bus open, a thread running or a child process alive."""
    buses0 = _virtual_bus_count()
    threads0 = {t.ident for t in threading.enumerate()}
    kids0 = _children()
    yield
    deadline = time.monotonic() + 2.0
    while True:
        leaked_threads = [t for t in threading.enumerate() if t.ident not in threads0 and t.is_alive()]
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


def have_vcan0() -> bool:
    return os.path.exists("/sys/class/net/vcan0")


def pytest_collection_modifyitems(config, items):
    if have_vcan0():
        return
    skip = pytest.mark.skip(reason="no SocketCAN vcan0 here: `make test-vcan` runs these inside user-mode Linux "
                            "(apt-get install user-mode-linux), or `sudo make vcan` on a kernel with CAN")
    for item in items:
        if "vcan" in item.keywords:
            item.add_marker(skip)
