"""Parameter declarations: name, unit, default, range and doc, declared once and validated on load.

Used by the controller's parameter table (``firmware.params``) and by the plant's parameter sets
(``sim_target.params``), so every parameter file in the project fails the same way: with the key, the
offending value and the allowed range in the message.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Iterable, Mapping
from dataclasses import dataclass


class ParamError(ValueError):
    """A parameter file or set is invalid; the message names the key, the value and the allowed range."""


@dataclass(frozen=True, slots=True)
class ParamSpec:
    name: str
    unit: str
    default: float
    lo: float
    hi: float
    doc: str
    integer: bool = False  # a choice code or a count: only whole numbers are valid (stored as float)
    # a safety parameter (firmware/params.py SAFETY_LIMITS): the loosest value the firmware accepts from any
    # file; ``tighter`` is +1 when a larger value is the safer one (tip_min_m), -1 when a smaller one is
    limit: float | None = None
    tighter: int = 0

    @property
    def safety(self) -> bool:
        return self.limit is not None

    def check_limit(self, v: float, source: str = "") -> None:
        """A safety parameter beyond its hard limit (loosened, or a monitor switched off): one line naming the
        key, the value, the limit and the file."""
        lim = self.limit
        if lim is None:
            return
        # the limit as binary32 too: a calibration image (f32) of a value at the limit is at the limit
        lim32 = struct.unpack("<f", struct.pack("<f", lim))[0]
        if (self.tighter < 0 and v > max(lim, lim32)) or (self.tighter > 0 and v < min(lim, lim32)):
            where = f"{source}: " if source else ""
            op = "<=" if self.tighter < 0 else ">="
            raise ParamError(f"{where}{self.name} = {v!r} {self.unit} crosses its hard limit {lim!r} {self.unit} "
                             f"(a safety parameter: a file may only tighten it, {self.name} {op} {lim!r})")

    def check(self, value: object, source: str = "") -> float:
        where = f"{source}: " if source else ""
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ParamError(f"{where}{self.name} = {value!r} is not a number (unit {self.unit}, allowed {self.lo} .. {self.hi})")
        v = float(value)
        if not math.isfinite(v):
            raise ParamError(f"{where}{self.name} = {value!r} is not finite (allowed {self.lo} .. {self.hi} {self.unit})")
        if not (self.lo <= v <= self.hi):
            raise ParamError(f"{where}{self.name} = {v!r} {self.unit} is out of range (allowed {self.lo} .. {self.hi} {self.unit})")
        if self.integer and v != int(v):
            raise ParamError(f"{where}{self.name} = {v!r} is not a whole number (a code or count: {self.doc})")
        return v


def validate(specs: Iterable[ParamSpec], values: Mapping[str, object], source: str = "",
             require_all: bool = False, limits: bool = True) -> dict[str, float]:
    """Check ``values`` against ``specs``; return a complete dict (defaults fill what is missing).

    Unknown keys are errors (a typo must not silently fall back to a default). With ``require_all`` a
    missing key is an error too. With ``limits`` (the default) a safety parameter beyond its hard limit is
    an error (ParamSpec.check_limit).
    """
    table = {s.name: s for s in specs}
    where = f"{source}: " if source else ""
    unknown = sorted(set(values) - set(table))
    if unknown:
        raise ParamError(f"{where}unknown parameter(s) {', '.join(unknown)}; known: {', '.join(sorted(table))}")
    out: dict[str, float] = {}
    for name, spec in table.items():
        if name in values:
            out[name] = spec.check(values[name], source)
            if limits:
                spec.check_limit(out[name], source)
        elif require_all:
            raise ParamError(f"{where}missing parameter {name} ({spec.unit}, allowed {spec.lo} .. {spec.hi}): {spec.doc}")
        else:
            out[name] = spec.default
    return out
