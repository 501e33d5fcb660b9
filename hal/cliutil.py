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
