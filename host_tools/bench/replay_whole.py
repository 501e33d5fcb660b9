"""``boom-bench replay LOGDIR --whole --core c|py``: the whole controller over what a recorded run received.

A LogDir (``hal.logdir``: can.log, imu.sbg + imu.times, seam.bin, meta.json, from the SIL or a machine)
holds every frame the controller received and sent, the IMU bytes with the time each read arrived, and the
tick schedule (seam.bin's tick records, with its header: law, parameters, reference). A fresh controller is
built from the header: ``py`` the Python HAL + ``firmware.core.Core``, ``c`` the whole C application
(``firmware.capp``: its codecs, E2E, parser and drivers). Each tick, the frames and bytes the recorded run
read at that tick go in (the same ``App.step``: a recorded frame's time is the poll that read it), the
seam's operator calls between ticks are re-applied, and every frame the controller sends is checked against
the frames the recorded run sent at that tick:

- identical octets, except a command signal (``COMMAND_SIGNALS``: the spool setpoint) that differs by one
  least significant bit where binary32 and binary64 round to different sides of a boundary (the frame's E2E
  CRC then differs with it): counted (``lsb_diffs``), not a mismatch;
- the same number and order of frames per tick (a missing or extra frame is a mismatch);
- the mode of every tick equal to the recorded one, so every mode transition at the same tick.

Exit 0 equal, 1 a mismatch (the first ones named: tick, now_us, identifier, signal), 2 an unreadable log
(no seam.bin, no CAN log, no serial arrival times for a run with IMU bytes). ``--json PATH``: the record.
"""

from __future__ import annotations

import collections
import json
import os

import can

from firmware import seamlog
from hal import protocol as P
from hal.logdir import META_NAME, read_can, read_exceptions, read_sbg_chunks

COMMAND_SIGNALS = {P.VALVE_CMD.frame_id: ("SpoolSetpoint",)}
E2E_FIELDS = ("CRC",)
_CODECS = {c.frame_id: c for c in (getattr(P, n) for n in dir(P)) if isinstance(c, P.Codec)}


class ReplayLogError(ValueError):
    """The log directory cannot be replayed whole (exit 2); the message says what is missing."""


class _ReplayBus:
    """A python-can bus whose ``recv(0)`` gives the frames queued for this tick and whose ``send`` keeps
    what the controller sent. What the frame log cannot hold is taken from the seam's link counters and
    loop.exc: a receive error after the tick's frames (``recv_errors``), an exception in the poll
    (``exception``), and sends that failed (``send_failures`` of the frames the recording lacks)."""

    def __init__(self) -> None:
        self.rx: collections.deque = collections.deque()
        self.sent: list[can.Message] = []
        self.recv_errors = 0
        self.exception = False
        self.send_failures = 0
        self.recorded_ids: list[int] = []

    def recv(self, timeout=None):
        if self.rx:
            return self.rx.popleft()
        if self.exception:
            self.exception = False
            raise RuntimeError("replayed: the recorded run's poll raised in this tick (loop.exc)")
        if self.recv_errors > 0:
            self.recv_errors -= 1
            raise can.CanError("replayed: the recorded run's receive failed in this tick")
        return None

    def send(self, msg, timeout=None) -> None:
        if self.send_failures > 0 and msg.arbitration_id not in self.recorded_ids:
            self.send_failures -= 1
            raise can.CanError("replayed: the recorded run's send failed in this tick")
        self.sent.append(can.Message(arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
                                     data=bytes(msg.data)))


class _ReplayPort:
    """A serial port holding the bytes one recorded read returned."""

    def __init__(self) -> None:
        self.pending = b""

    @property
    def in_waiting(self) -> int:
        return len(self.pending)

    def read(self, n: int) -> bytes:
        out, self.pending = self.pending[:n], self.pending[n:]
        return out


def _files(path: str) -> tuple[str, str]:
    if not os.path.isdir(path):
        raise ReplayLogError(f"{path}: --whole needs a log directory (hal.logdir), not a file")
    seam = os.path.join(path, "seam.bin")
    can_name = "can.log"
    try:
        with open(os.path.join(path, META_NAME), encoding="utf-8") as fh:
            can_name = json.load(fh).get("files", {}).get("can", can_name)
    except (OSError, ValueError, AttributeError):
        pass
    can_path = os.path.join(path, can_name)
    for p, what in ((seam, "seam.bin (the tick schedule and the controller's set-up)"), (can_path, "the CAN log")):
        if not os.path.exists(p):
            raise ReplayLogError(f"{path}: no {what}: {os.path.basename(p)} is missing")
    return seam, can_path


def _controller(header: dict, core: str, bus, port):
    from firmware.app import App
    law, params = header["law"], header["params"]
    if core == "c":
        from firmware.capp import CApp
        from hal.capphal import CAppHal
        capp = CApp(params, law=law)
        c = capp.core
        hal = CAppHal(bus, port, capp)
    elif core == "py":
        from firmware.core import Core
        from hal.hal import Hal
        c = Core(params, law=law, float32=bool(header.get("float32", False)))
        hal = Hal(bus, port, c.inputs)
    else:
        raise ValueError(f"--core must be py or c, got {core!r}")
    ref = header.get("reference") or {"kind": "hold"}
    c.set_reference(ref["kind"], **ref.get("args", {}))
    if header.get("machine_id") is not None and hasattr(c, "set_machine"):  # the recorded run's binding
        c.set_machine(int(header["machine_id"]))
    seed = header.get("nonce_seed")  # the operator nonces the recorded run published and accepted
    return App(hal, c, nonce_seed=None if seed is None else int(seed)), c


def _raw(codec, data: bytes, name: str) -> int:
    s = codec.signal(name)
    v = int.from_bytes(bytes(data), "little") >> s.start & ((1 << s.length) - 1)
    return v - (1 << s.length) if s.signed and v >> (s.length - 1) else v


def command_lsb(rec: tuple[int, bytes], got: tuple[int, bytes]) -> int:
    """How many LSB the command signals of two frames of one identifier differ by at most (0: none, or
    not a command frame)."""
    codec = _CODECS.get(rec[0])
    return max((abs(_raw(codec, rec[1], n) - _raw(codec, got[1], n)) for n in COMMAND_SIGNALS.get(rec[0], ())),
               default=0)


def compare_frame(rec: tuple[int, bytes], got: tuple[int, bytes], lsb: int = 1) -> tuple[str, list[str]]:
    """'equal', 'lsb' (only a command signal, by at most ``lsb`` LSB, and the E2E CRC with it) or 'mismatch'
    with the names of the signals that differ."""
    (rid, rdata), (gid, gdata) = rec, got
    if rid != gid:
        return "mismatch", ["identifier"]
    if bytes(rdata) == bytes(gdata):
        return "equal", []
    codec = _CODECS.get(rid)
    if codec is None or len(rdata) != len(gdata):
        return "mismatch", ["length" if len(rdata) != len(gdata) else "octets"]
    diff = [n for n in codec.names if _raw(codec, rdata, n) != _raw(codec, gdata, n)]
    cmd = COMMAND_SIGNALS.get(rid, ())
    core = [n for n in diff if n not in E2E_FIELDS]
    if core and all(n in cmd and abs(_raw(codec, rdata, n) - _raw(codec, gdata, n)) <= lsb for n in core):
        return "lsb", core
    return "mismatch", diff or ["octets"]


def replay_whole(path: str, core: str = "c", keep: int = 10, progress=None, lsb: int = 1) -> dict:
    """Replay a log directory through the whole controller; the record (see the module doc). ``lsb``: how
    far a command signal may differ (1: the float32 rounding of one boundary; a run recorded with the other
    controller on a law whose command amplifies rounding needs more, docs/porting.md)."""
    from host_tools.bench.replay import apply_event
    seam_path, can_path = _files(path)
    try:
        log = seamlog.read(seam_path)
    except seamlog.SeamLogError as e:
        raise ReplayLogError(str(e)) from e
    rx: dict[int, list] = collections.defaultdict(list)
    tx: dict[int, list] = collections.defaultdict(list)
    try:
        for t, msg in read_can(can_path):
            (rx if msg.is_rx else tx)[t].append(msg)
    except (OSError, ValueError) as e:
        raise ReplayLogError(f"{can_path}: unreadable ({e})") from e
    try:
        chunks = read_sbg_chunks(path)
    except (OSError, ValueError) as e:
        raise ReplayLogError(str(e)) from e
    if chunks is None:
        if os.path.exists(os.path.join(path, "imu.sbg")) and os.path.getsize(os.path.join(path, "imu.sbg")):
            raise ReplayLogError(f"{path}: the log has IMU bytes but no arrival times (imu.times: recorded before "
                                 "they were logged); record the run again")
        chunks = []
    serial: dict[int, bytes] = collections.defaultdict(bytes)
    for t, data in chunks:
        serial[t] += data
    bus, port = _ReplayBus(), _ReplayPort()
    app, c = _controller(log.header, core, bus, port)
    im = seamlog.TICK_FIELDS.index("mode")
    i_sf = seamlog.TICK_FIELDS.index("link.send_failures")
    i_ef = seamlog.TICK_FIELDS.index("link.error_frames")
    exc_ticks = read_exceptions(path)
    prev_ef = 0
    # the seam records the send failures the core read in a tick (those of the sends before it): the sends
    # of tick k that failed are the next tick's count less this one's
    sf = [t[i_sf] for t in log.ticks]
    send_failed = {t[0]: sf[j + 1] - sf[j] for j, t in enumerate(log.ticks[:-1]) if sf[j + 1] != sf[j]}
    first: list[dict] = []
    res = {"source": path, "core": core, "ticks": 0, "events": 0, "frames_sent": 0, "frames_recorded": 0,
           "lsb_diffs": 0, "max_cmd_lsb": 0, "lsb_allowed": lsb, "mismatches": 0, "mode_mismatches": 0, "transitions": 0, "unplaced_rx": 0,
           "truncated": log.truncated}
    ticks_seen = set()
    n_items = len(log.items)
    every = max(1, n_items // 50)

    def note(d: dict) -> None:
        res["mismatches"] += 1
        if len(first) < keep:
            first.append(d)

    # overruns: the C application measures lateness from now_us itself; the Python core is told by the loop
    # (App.run_realtime), from the same schedule, unless the log recorded those calls as events
    infer_overruns = core == "py" and not any(k == "event" and e["op"] == "note_overrun" for k, e in log.items)
    t_next = None
    prev_mode = None
    for i, (kind, v) in enumerate(log.items):
        if kind == "event":
            res["events"] += 1
            apply_event(c, v)  # in-process calls (the bench law's session); a cab's key presses are frames
            continue
        now = v[0]
        res["ticks"] += 1
        ticks_seen.add(now)
        frames = rx.get(now, ())
        rec_tx = tx.get(now, ())
        bus.rx.extend(frames)
        # what the frames cannot show, from the seam's counters after this tick: receive errors beyond the
        # error frames read and a poll stopped at the budget; sends that failed
        budget_hit = 1 if len(frames) >= 32 else 0
        bus.recv_errors = max(0, v[i_ef] - prev_ef - sum(m.is_error_frame for m in frames) - budget_hit)
        bus.exception = now in exc_ticks
        bus.send_failures = max(0, send_failed.get(now, 0))
        bus.recorded_ids = [m.arbitration_id for m in rec_tx]
        prev_ef = v[i_ef]
        port.pending = serial.get(now, b"")
        if infer_overruns:
            t_next = now if t_next is None else t_next
            missed = (now - t_next) // app.PERIOD_US if now > t_next else 0
            if missed > 0:
                c.note_overrun(missed)
                t_next += missed * app.PERIOD_US
            t_next += app.PERIOD_US
        app.step(now)
        bus.rx.clear()
        got = [(m.arbitration_id, bytes(m.data)) for m in bus.sent]
        bus.sent.clear()
        rec = [(m.arbitration_id, bytes(m.data)) for m in rec_tx]
        res["frames_sent"] += len(got)
        res["frames_recorded"] += len(rec)
        for k in range(max(len(got), len(rec))):
            if k >= len(got) or k >= len(rec):
                fid = (rec[k] if k < len(rec) else got[k])[0]
                note({"tick": res["ticks"], "now_us": now, "id": hex(fid),
                      "what": "frame not sent" if k >= len(got) else "frame not in the recording"})
                continue
            verdict, sigs = compare_frame(rec[k], got[k], lsb)
            if verdict == "lsb":
                res["lsb_diffs"] += 1
                res["max_cmd_lsb"] = max(res["max_cmd_lsb"], command_lsb(rec[k], got[k]))
            elif verdict == "mismatch":
                note({"tick": res["ticks"], "now_us": now, "id": hex(rec[k][0]), "signals": sigs,
                      "recorded": rec[k][1].hex(), "replayed": got[k][1].hex()})
        mode = int(c.telemetry.mode)
        if mode != v[im]:
            res["mode_mismatches"] += 1
            note({"tick": res["ticks"], "now_us": now, "what": "mode", "recorded": v[im], "replayed": mode})
        if prev_mode is not None and v[im] != prev_mode:
            res["transitions"] += 1
        prev_mode = v[im]
        if progress is not None and i % every == 0:
            progress(i / n_items)
    res["unplaced_rx"] = sum(len(m) for t, m in rx.items() if t not in ticks_seen)
    res["first_mismatches"] = first
    res["equal"] = res["mismatches"] == 0 and res["ticks"] > 0 and res["frames_sent"] > 0
    return res


def cmd_replay_whole(args) -> int:
    import sys

    from host_tools.bench.progress import Progress
    try:
        with Progress("replay --whole") as bar:
            res = replay_whole(args.log, core=args.core, progress=bar, lsb=getattr(args, "lsb", 1))
    except ReplayLogError as e:
        print(f"boom-bench replay: {e}", file=sys.stderr)
        return 2
    print(f"replayed {res['ticks']} ticks of {res['source']} through the whole controller ({res['core']}): "
          f"{res['frames_sent']} frames sent, {res['frames_recorded']} recorded, {res['transitions']} mode "
          f"transitions; " + ("every frame equal" + (f" ({res['lsb_diffs']} command frames within one LSB)"
                                                     if res["lsb_diffs"] else "")
                              if res["equal"] else f"{res['mismatches']} mismatches"))
    for m in res["first_mismatches"]:
        print(f"  mismatch: {m}")
    if getattr(args, "json", None):
        from host_tools.bench.cli import write_json
        write_json(res, args.json)
    return 0 if res["equal"] else 1
