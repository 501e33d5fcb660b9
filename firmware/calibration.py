"""Calibration files: TOML, schema "openboom.calibration" version 1, one flat [params] table.

Top level also: ``machine`` (the plant file's ``[machine] name`` the calibration was made on, "" for a bench
file bound to no machine), ``machine_id`` (``zlib.crc32`` of that name, 0 for none) and ``checksum``
(``crc32:<8 hex>`` over the identity and every value, ``checksum_of``): a file edited by hand or for another
machine is refused, or refused to arm (the supervisor compares machine_id with the I/O node's NODE_INFO,
RefuseReason.MACHINE_MISMATCH; bind it with ``core.set_machine``). Safety parameters beyond their hard
limits are refused naming the key, the value, the limit and the file (firmware.params.SAFETY_LIMITS).

Read with tomllib; written by hand (flat table of floats) atomically: temp file in the same directory,
fsync, os.replace, fsync of the directory. Not used in the tick.
"""

from __future__ import annotations

import math
import os
import tomllib
import zlib
from collections.abc import Mapping

from firmware.files import atomic_write_text
from firmware.params import CONTROLLER_PARAMS, check
from firmware.paramspec import ParamError, validate

SCHEMA = "openboom.calibration"
SCHEMA_VERSION = 1


class CalibrationError(ParamError):
    """The calibration file is unreadable, of the wrong schema, or holds an invalid value."""


def machine_id_of(name: str) -> int:
    """The machine identity of a plant file's ``[machine] name`` (TEAM.md: zlib.crc32 of its UTF-8)."""
    return zlib.crc32(name.encode()) if name else 0


def checksum_of(params: Mapping[str, float], machine: str, machine_id: int) -> str:
    """``crc32:<8 hex>`` over the identity and every value (sorted names, repr of the float)."""
    text = f"{machine}\n{int(machine_id)}\n" + "".join(f"{k}={float(params[k])!r}\n" for k in sorted(params))
    return f"crc32:{zlib.crc32(text.encode()):08x}"


def parse_identity(text: str, source: str = "<string>") -> tuple[dict[str, float], str, int]:
    """Parse calibration TOML text: (the complete validated parameter dict, machine, machine_id)."""
    p = parse(text, source)
    doc = tomllib.loads(text)
    return p, doc["machine"], int(doc["machine_id"])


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
            f"the ground at the lowest boom position (0.25 for a sensor installed at >= 0.23 m); a bench whose "
            f"floor the tips cannot reach: the hard limit 0.05")
    machine, mid, cs = doc.get("machine"), doc.get("machine_id"), doc.get("checksum")
    if not isinstance(machine, str) or isinstance(mid, bool) or not isinstance(mid, int) or not 0 <= mid <= 0xFFFFFFFF:
        raise CalibrationError(f"{source}: machine = {machine!r}, machine_id = {mid!r}: a calibration names the machine "
                               f"it was made on (the plant file's [machine] name and zlib.crc32 of it; \"\" and 0 "
                               f"for a bench file)")
    if mid != machine_id_of(machine):
        raise CalibrationError(f"{source}: machine_id = {mid} is not the id of machine {machine!r} "
                               f"({machine_id_of(machine)})")
    want = checksum_of({k: float(v) for k, v in params.items()}, machine, mid)
    if cs != want:
        raise CalibrationError(f"{source}: checksum = {cs!r} does not match the file's values ({want}): edited by "
                               f"hand or damaged; write calibrations with firmware.calibration.save")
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


def dumps(params: Mapping[str, float], comment: str = "", machine: str = "") -> str:
    """Serialise a parameter dict (validated first, hard limits included) as calibration TOML for ``machine``
    (the plant file's ``[machine] name``; "" for a bench file bound to none)."""
    vals = validate(CONTROLLER_PARAMS, dict(params))
    if '"' in machine or "\\" in machine or "\n" in machine:
        raise CalibrationError(f"machine = {machine!r}: no quotes, backslashes or newlines in a machine name")
    mid = machine_id_of(machine)
    lines = []
    if comment:
        lines += [f"# {c}" for c in comment.splitlines()]
    lines += [f'schema = "{SCHEMA}"', f"schema_version = {SCHEMA_VERSION}", f'machine = "{machine}"',
              f"machine_id = {mid}", f'checksum = "{checksum_of(vals, machine, mid)}"', "", "[params]"]
    for name, v in vals.items():
        if not math.isfinite(v):  # validate already refuses; belt and braces for TOML output
            raise CalibrationError(f"{name} = {v!r} is not finite")
        lines.append(f"{name} = {v!r}")
    return "\n".join(lines) + "\n"


def save(path: str | os.PathLike[str], params: Mapping[str, float], comment: str = "", machine: str = "") -> None:
    """Validate, serialise and write atomically (``firmware.files``)."""
    atomic_write_text(path, dumps(params, comment, machine))


def load_identity(path: str | os.PathLike[str]) -> tuple[dict[str, float], str, int]:
    """Load a calibration file: (parameters, machine, machine_id); bind a core with ``core.set_machine(id)``."""
    p = load(path)
    with open(os.fspath(path), "rb") as fh:
        doc = tomllib.loads(fh.read().decode("utf-8"))
    return p, doc["machine"], int(doc["machine_id"])
