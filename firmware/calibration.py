"""Calibration files: TOML, schema "openboom.calibration" version 1, one flat [params] table.

Read with tomllib; written by hand (flat table of floats) atomically: temp file in the same directory,
fsync, os.replace, fsync of the directory. Not used in the tick.
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Mapping

from firmware.files import atomic_write_text
from firmware.params import CONTROLLER_PARAMS, check
from firmware.paramspec import ParamError, validate

SCHEMA = "openboom.calibration"
SCHEMA_VERSION = 1


class CalibrationError(ParamError):
    """The calibration file is unreadable, of the wrong schema, or holds an invalid value."""


def parse(text: str, source: str = "<string>") -> dict[str, float]:
    """Parse calibration TOML text; return the complete validated parameter dict."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise CalibrationError(f"{source}: not valid TOML ({e})") from e
    if doc.get("schema") != SCHEMA:
        raise CalibrationError(f"{source}: schema is {doc.get('schema')!r}, expected {SCHEMA!r}")
    if doc.get("schema_version") != SCHEMA_VERSION:
        raise CalibrationError(f"{source}: schema_version is {doc.get('schema_version')!r}, expected {SCHEMA_VERSION}")
    params = doc.get("params")
    if not isinstance(params, dict):
        raise CalibrationError(f"{source}: missing [params] table")
    try:
        p = check(params, source=source)
    except ParamError as e:
        raise CalibrationError(str(e)) from e
    if "tip_min_m" not in params:
        raise CalibrationError(
            f"{source}: tip_min_m is missing: a calibration must set the ground-clearance minimum explicitly "
            f"(m; a tip reading below it latches SAFE). Field: at least the ultrasonic's install height above "
            f"the ground at the lowest boom position (0.25 for a sensor installed at >= 0.23 m); 0 disables "
            f"the monitor and is for a bench whose floor the tips cannot reach")
    return p


def load(path: str | os.PathLike[str]) -> dict[str, float]:
    """Load and validate a calibration file (clear CalibrationError on any problem)."""
    p = os.fspath(path)
    try:
        with open(p, "rb") as fh:
            raw = fh.read()
    except OSError as e:
        raise CalibrationError(f"{p}: cannot read ({e})") from e
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise CalibrationError(f"{p}: not UTF-8 text ({e})") from e
    return parse(text, source=p)


def dumps(params: Mapping[str, float], comment: str = "") -> str:
    """Serialise a parameter dict (validated first) as calibration TOML."""
    vals = validate(CONTROLLER_PARAMS, dict(params))
    lines = []
    if comment:
        lines += [f"# {c}" for c in comment.splitlines()]
    lines += [f'schema = "{SCHEMA}"', f"schema_version = {SCHEMA_VERSION}", "", "[params]"]
    for name, v in vals.items():
        if not math.isfinite(v):  # validate already refuses; belt and braces for TOML output
            raise CalibrationError(f"{name} = {v!r} is not finite")
        lines.append(f"{name} = {v!r}")
    return "\n".join(lines) + "\n"


def save(path: str | os.PathLike[str], params: Mapping[str, float], comment: str = "") -> None:
    """Validate, serialise and write atomically (``firmware.files``)."""
    atomic_write_text(path, dumps(params, comment))
