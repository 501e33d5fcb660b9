"""One way for every command-line tool to fail on bad input: one line on stderr, exit status 2.

A bad bus config, serial port, file or parameter is the user's to fix, and a traceback only hides the
line that says what is wrong. ``BOOM_TRACEBACK=1`` in the environment re-raises (for developers).
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable

EXIT_USAGE = 2
# What a user's input can raise: BusConfigError and TOML/parameter errors are ValueErrors; a missing or
# unreadable file, a serial port that does not open (serial.SerialException is an OSError) are OSErrors.
USER_ERRORS: tuple[type[BaseException], ...] = (ValueError, OSError, KeyError)


def one_line(exc: BaseException) -> str:
    text = str(exc) if not isinstance(exc, KeyError) else f"unknown name {exc}"
    text = " ".join(text.split()) or type(exc).__name__
    if isinstance(exc, OSError) and exc.filename and str(exc.filename) not in text:
        text = f"{text}: {exc.filename}"
    return text


def run_cli(prog: str, fn: Callable[[], int | None]) -> int:
    """Run a CLI body; user errors become ``prog: error: <one line>`` and exit 2."""
    try:
        return int(fn() or 0)
    except USER_ERRORS as exc:
        if os.environ.get("BOOM_TRACEBACK"):
            raise
        print(f"{prog}: error: {one_line(exc)}", file=sys.stderr)
        return EXIT_USAGE


def check_rt_priority(priority: int) -> None:
    """--rt-priority's range, checked before anything is opened (ValueError naming the value)."""
    if not 0 <= priority <= 99:
        raise ValueError(f"--rt-priority {priority}: SCHED_FIFO priorities are 1-99 (0: the default scheduler)")


def set_rt_priority(priority: int) -> str:
    """Run this process under SCHED_FIFO at ``priority`` (1-99); 0 leaves the scheduler as it is.

    For a 1 ms loop on a shared CPU: under the default scheduler the loop waits its turn behind every
    other runnable task. Returns what was set (for the run summary); a user error (out of range, not
    permitted, no SCHED_FIFO on this OS) raises ValueError or OSError with the fix in the message."""
    check_rt_priority(priority)
    if priority == 0:
        return "default"
    if not hasattr(os, "sched_setscheduler"):
        raise OSError(f"--rt-priority {priority}: this OS has no SCHED_FIFO (Linux only)")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError as exc:
        raise OSError(f"--rt-priority {priority}: not permitted to use SCHED_FIFO: run as root, or grant "
                      f"CAP_SYS_NICE or an rtprio limit (/etc/security/limits.conf)") from exc
    return f"fifo:{priority}"
