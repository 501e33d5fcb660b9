"""A text progress bar on stderr for long bench operations (only when stderr is a terminal or forced)."""

from __future__ import annotations

import sys


class Progress:
    """``with Progress("label") as bar: bar(fraction)``; redraws at most every whole percent."""

    def __init__(self, label: str, stream=None, enabled: bool | None = None) -> None:
        self.label = label
        self.stream = stream or sys.stderr
        self.enabled = self.stream.isatty() if enabled is None else enabled
        self._last = -1

    def __call__(self, frac: float) -> None:
        if not self.enabled:
            return
        pct = int(100 * min(max(frac, 0.0), 1.0))
        if pct == self._last:
            return
        self._last = pct
        n = pct * 30 // 100
        self.stream.write(f"\r{self.label} [{'#' * n}{'.' * (30 - n)}] {pct:3d} %")
        self.stream.flush()

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        if self.enabled and self._last >= 0:
            self(1.0)
            self.stream.write("\n")
            self.stream.flush()
