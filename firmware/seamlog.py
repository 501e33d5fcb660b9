"""The core-seam log: every input the core read, every operator call, every command it produced.

Style guide section 10 ("log the inputs at the core seam ... so host_tools can replay firmware.core
bit-for-bit"). A run is ``header`` + a stream of records; ``host_tools`` replays it with a fresh
``Core`` and checks that every valve command comes out identical.

File layout (all little-endian)::

    MAGIC (8 bytes "OBSEAM\\r\\n") | header length u32 | header JSON (UTF-8)
    then records, each starting with a tag byte:
      'T' tick record, fixed struct TICK (below), written after the tick (App.on_tick)
      'E' event record: u16 length + JSON {"op", "args", "result"}: an operator call made between ticks
          (arm, reset, disarm, set_reference, note_overrun,
          set_excitation); replay applies it before the next tick

Header JSON: ``schema`` "openboom.seamlog", ``schema_version``, ``law``, ``float32``, ``params`` (the
parameter dict handed to ``Core``; JSON floats round-trip exactly), ``reference`` ({"kind", "args"} set
before the first tick), ``tick_format`` (the struct format below, so a reader can refuse a mismatch),
``meta`` (free text fields of the recorder), ``nonce_seed`` (the operator nonce's seed the App took at
start-up, or null: replay seeds its core with it, so it publishes and accepts the same nonces).

Tick record: now_us; for each ``Inputs`` sample in ``SAMPLES`` order value (f64), t_us, status, count;
``LinkHealth`` (bus_off, error_frames, send_failures, e2e_errors, wrong_dlc, unknown_ids,
serial_crc_errors, serial_bytes_dropped, valve_fault, valve_enabled, machine_id, foreign_frames,
valve_echo_errors, foreign_sender, valve_echo_fault); then what the core produced for
verification: u_v (f64), enable, mode, faults, and the estimates beta, x1d (f64) for reports.

``send_failures`` is special: the HAL increments it in ``send()``, after the tick. The writer therefore
stores the value the tick saw: the one captured at the previous ``on_tick`` (poll never changes it).

Writing is off the tick (``App.on_tick``): one ``pack_into`` into a preallocated buffer per tick, flushed
to the injected binary file object when full and at least once a second of controller time (``now_us``),
so a SIGKILL loses at most about a second. The reader stops cleanly at a truncated last record.
"""

from __future__ import annotations

import json
import struct
from collections.abc import Iterator

from firmware.records import Inputs

MAGIC = b"OBSEAM\r\n"
SCHEMA = "openboom.seamlog"
SCHEMA_VERSION = 3  # 2: the cab terminal's op_request / op_height_mode samples (OPERATOR_CMD); 3: op_nonce,
#                     the one-commander and machine-identity link fields, the nonce seed in the header
SAMPLES = ("stroke_m", "p_a_pa", "p_b_pa", "tip_left_m", "tip_right_m", "imu_roll_rad", "imu_rate_rad_s",
           "valve_spool", "op_request", "op_height_mode", "op_nonce")
LINK_FIELDS = ("bus_off", "error_frames", "send_failures", "e2e_errors", "wrong_dlc", "unknown_ids",
               "serial_crc_errors", "serial_bytes_dropped", "valve_fault", "valve_enabled", "machine_id",
               "foreign_frames", "valve_echo_errors", "foreign_sender", "valve_echo_fault")
_BOOL_LINK = ("bus_off", "valve_fault", "valve_enabled", "foreign_sender", "valve_echo_fault")
TICK_FORMAT = "<cq" + "dqBQ" * len(SAMPLES) + "B7QBB3QBB" + "dBBQdd"
TICK = struct.Struct(TICK_FORMAT)
TAG_TICK = b"T"
TAG_EVENT = b"E"
_EVENT_HEAD = struct.Struct("<cH")
# field names of a decoded tick record, in struct order (after the tag)
TICK_FIELDS = (("now_us",) + tuple(f"{s}.{f}" for s in SAMPLES for f in ("value", "t_us", "status", "count"))
               + tuple(f"link.{f}" for f in LINK_FIELDS) + ("u_v", "enable", "mode", "faults", "beta_rad",
                                                                  "x1d_rad"))
OPS = ("arm", "reset", "disarm", "set_reference", "note_overrun", "set_excitation", "waive_test_stroke",
       "note_lateness")


class SeamLogError(ValueError):
    """A seam log is unreadable: bad magic, schema or header; the message names the problem."""


class SeamWriter:
    """Writes the seam log of one ``Core``. Call ``on_tick(now_us)`` after every tick (App.on_tick).

    Operator calls go through the writer (``arm``, ``reset``, ``disarm``, ``set_reference``,
    ``note_overrun``) so they are recorded where they happened. ``fh`` is any binary file object with
    ``write`` and ``flush``; the writer does not close it unless ``close(close_file=True)``.
    """

    def __init__(self, fh, core, *, law: str, params: dict[str, float], reference: dict | None = None,
                 float32: bool = False, meta: dict | None = None, buffer_ticks: int = 1024,
                 flush_us: int = 1_000_000, nonce_seed: int | None = None) -> None:
        self.fh = fh
        self.core = core
        self.inputs: Inputs = core.inputs
        self._samples = tuple(getattr(self.inputs, n) for n in SAMPLES)
        self._link = self.inputs.link
        self._buf = bytearray(TICK.size * buffer_ticks)
        self._view = memoryview(self._buf)
        self._off = 0
        self._flush_us = flush_us
        self._last_flush_us = 0
        self._send_failures_seen = self._link.send_failures
        self.ticks = 0
        self.events = 0
        self.closed = False
        header = {"schema": SCHEMA, "schema_version": SCHEMA_VERSION, "law": law, "float32": bool(float32),
                  "params": {k: float(v) for k, v in params.items()},
                  "reference": reference or {"kind": "hold", "args": {}}, "tick_format": TICK_FORMAT,
                  "meta": meta or {}, "nonce_seed": None if nonce_seed is None else int(nonce_seed)}
        sup = getattr(core, "sup", None)
        if sup is not None and getattr(sup, "machine_bound", False):
            # the calibration's machine binding (Core.set_machine): ARM and RESET depend on it, so a replay
            # binds its core the same (without it a replay accepted the ARM a machine mismatch had refused)
            header["machine_id"] = int(sup.machine_expect)
        blob = json.dumps(header, sort_keys=True).encode("utf-8")
        fh.write(MAGIC + struct.pack("<I", len(blob)) + blob)
        fh.flush()

    # -- per tick (off the tick proper: after the outputs went out) --------------------------------------
    def on_tick(self, now_us: int) -> None:
        if self._off + TICK.size > len(self._buf):
            self.flush()
        s0, s1, s2, s3, s4, s5, s6, s7, s8, s9, s10 = self._samples
        lk = self._link
        core = self.core
        cmd = core.command
        tm = core.telemetry
        TICK.pack_into(
            self._buf, self._off, TAG_TICK, now_us,
            s0.value, s0.t_us, s0.status, s0.count, s1.value, s1.t_us, s1.status, s1.count,
            s2.value, s2.t_us, s2.status, s2.count, s3.value, s3.t_us, s3.status, s3.count,
            s4.value, s4.t_us, s4.status, s4.count, s5.value, s5.t_us, s5.status, s5.count,
            s6.value, s6.t_us, s6.status, s6.count, s7.value, s7.t_us, s7.status, s7.count,
            s8.value, s8.t_us, s8.status, s8.count, s9.value, s9.t_us, s9.status, s9.count,
            s10.value, s10.t_us, s10.status, s10.count,
            lk.bus_off, lk.error_frames, self._send_failures_seen, lk.e2e_errors, lk.wrong_dlc, lk.unknown_ids,
            lk.serial_crc_errors, lk.serial_bytes_dropped, lk.valve_fault, lk.valve_enabled, lk.machine_id,
            lk.foreign_frames, lk.valve_echo_errors, lk.foreign_sender, lk.valve_echo_fault,
            cmd.u_v, cmd.enable, tm.mode, tm.faults, tm.beta_rad, tm.x1d_rad)
        self._off += TICK.size
        self._send_failures_seen = lk.send_failures
        self.ticks += 1
        if now_us - self._last_flush_us >= self._flush_us:
            self._last_flush_us = now_us
            self.flush()

    def flush(self) -> None:
        if self._off:
            self.fh.write(self._view[:self._off])
            self._off = 0
        self.fh.flush()

    # -- operator calls (between ticks) -------------------------------------------------------------
    def _event(self, op: str, args: dict, result) -> None:
        blob = json.dumps({"op": op, "args": args, "result": result}, sort_keys=True).encode("utf-8")
        if len(blob) > 0xFFFF:
            raise SeamLogError(f"event {op} too large ({len(blob)} bytes)")
        rec = _EVENT_HEAD.pack(TAG_EVENT, len(blob)) + blob
        if self._off + len(rec) > len(self._buf):
            self.flush()
        if len(rec) > len(self._buf):
            self.fh.write(rec)
        else:
            self._buf[self._off:self._off + len(rec)] = rec
            self._off += len(rec)
        self.events += 1

    def arm(self) -> bool:
        ok = self.core.arm()
        self._event("arm", {}, bool(ok))
        return ok

    def reset(self) -> bool:
        ok = self.core.reset()
        self._event("reset", {}, bool(ok))
        return ok

    def disarm(self) -> None:
        self.core.disarm()
        self._event("disarm", {}, None)

    def note_lateness(self, late_us: int) -> None:
        self.core.note_lateness(late_us)
        self._event("note_lateness", {"late_us": int(late_us)}, None)

    def waive_test_stroke(self) -> None:
        self.core.waive_test_stroke()
        self._event("waive_test_stroke", {}, None)

    def set_reference(self, kind: str, **args: float) -> None:
        self.core.set_reference(kind, **args)
        self._event("set_reference", {"kind": kind, "args": {k: float(v) for k, v in args.items()}}, None)

    def set_excitation(self, **plan) -> None:
        """Configure the bench law "excite" (firmware/excitelaw.py) and record the plan."""
        self.core.law.set_plan(**plan)
        self._event("set_excitation", {k: (list(v) if isinstance(v, tuple) else v) for k, v in plan.items()}, None)

    def note_overrun(self, missed_cycles: int = 1) -> None:
        self.core.note_overrun(missed_cycles)
        self._event("note_overrun", {"missed_cycles": int(missed_cycles)}, None)

    def close(self, close_file: bool = False) -> None:
        if self.closed:
            return
        self.flush()
        self.closed = True
        if close_file:
            self.fh.close()


# ---- reading ----------------------------------------------------------------------------------------

class SeamLog:
    """A parsed seam log: ``header`` and ``items`` [("tick", tuple) | ("event", dict)] in file order.

    ``truncated`` is True when the file ends inside a record (a killed writer); that partial record is
    dropped. ``ticks`` holds only the tick tuples (fields named by ``TICK_FIELDS``).
    """

    def __init__(self, header: dict, items: list, truncated: bool, source: str) -> None:
        self.header = header
        self.items = items
        self.truncated = truncated
        self.source = source

    @property
    def ticks(self) -> list[tuple]:
        return [v for k, v in self.items if k == "tick"]

    def arrays(self) -> dict:
        """Tick fields as numpy arrays keyed by ``TICK_FIELDS`` names (host-side analysis)."""
        import numpy as np
        rows = self.ticks
        if not rows:
            return {f: np.empty(0) for f in TICK_FIELDS}
        cols = list(zip(*rows))
        return {f: np.asarray(c) for f, c in zip(TICK_FIELDS, cols)}


def parse(data: bytes, source: str = "<bytes>") -> SeamLog:
    mv = memoryview(data)
    if len(data) < len(MAGIC) + 4 or bytes(mv[:len(MAGIC)]) != MAGIC:
        raise SeamLogError(f"{source}: not a seam log (bad magic; expected {MAGIC!r})")
    (hlen,) = struct.unpack_from("<I", data, len(MAGIC))
    off = len(MAGIC) + 4
    if off + hlen > len(data):
        raise SeamLogError(f"{source}: header truncated ({len(data) - off} of {hlen} bytes)")
    try:
        header = json.loads(bytes(mv[off:off + hlen]).decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise SeamLogError(f"{source}: header is not valid JSON ({e})") from e
    if not isinstance(header, dict) or header.get("schema") != SCHEMA:
        raise SeamLogError(f"{source}: schema is {header.get('schema') if isinstance(header, dict) else None!r}, "
                           f"expected {SCHEMA!r}")
    if header.get("schema_version") != SCHEMA_VERSION:
        raise SeamLogError(f"{source}: schema_version {header.get('schema_version')!r}, expected {SCHEMA_VERSION}")
    if header.get("tick_format") != TICK_FORMAT:
        raise SeamLogError(f"{source}: tick record format {header.get('tick_format')!r} differs from this "
                           f"reader's {TICK_FORMAT!r}")
    for key in ("law", "params", "reference"):
        if key not in header:
            raise SeamLogError(f"{source}: header has no {key!r}")
    off += hlen
    items: list = []
    truncated = False
    n = len(data)
    size = TICK.size
    unpack = TICK.unpack_from
    while off < n:
        tag = data[off:off + 1]
        if tag == TAG_TICK:
            if off + size > n:
                truncated = True
                break
            items.append(("tick", unpack(data, off)[1:]))
            off += size
        elif tag == TAG_EVENT:
            if off + _EVENT_HEAD.size > n:
                truncated = True
                break
            (_, ln) = _EVENT_HEAD.unpack_from(data, off)
            if off + _EVENT_HEAD.size + ln > n:
                truncated = True
                break
            body = bytes(mv[off + _EVENT_HEAD.size:off + _EVENT_HEAD.size + ln])
            try:
                ev = json.loads(body.decode("utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError) as e:
                raise SeamLogError(f"{source}: event record at byte {off} is not valid JSON ({e})") from e
            if not isinstance(ev, dict) or ev.get("op") not in OPS:
                raise SeamLogError(f"{source}: event record at byte {off} has unknown op {ev!r}")
            items.append(("event", ev))
            off += _EVENT_HEAD.size + ln
        else:
            raise SeamLogError(f"{source}: unknown record tag {tag!r} at byte {off}")
    return SeamLog(header, items, truncated, source)


def read(path) -> SeamLog:
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except OSError as e:
        raise SeamLogError(f"{path}: cannot read ({e})") from e
    return parse(data, str(path))


def load_inputs(inputs: Inputs, rec: tuple) -> int:
    """Write one decoded tick record into ``inputs``; returns its now_us (replay, host side)."""
    i = 1
    for name in SAMPLES:
        s = getattr(inputs, name)
        s.value, s.t_us, s.status, s.count = rec[i], rec[i + 1], rec[i + 2], rec[i + 3]
        i += 4
    lk = inputs.link
    for f in LINK_FIELDS:
        v = rec[i]
        setattr(lk, f, bool(v) if f in _BOOL_LINK else v)
        i += 1
    return rec[0]


def iter_ticks(log: SeamLog) -> Iterator[tuple]:
    for kind, v in log.items:
        if kind == "tick":
            yield v
