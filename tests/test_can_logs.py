"""CAN logs other tools read: wall-clock stamps in candump/ASC/BLF, the controller-clock mapping in
meta.json, python-can's readers and Debian's can-utils ``log2asc``; output files honour the umask."""

from __future__ import annotations

import json
import os
import re
import shutil
import stat
import subprocess
from datetime import datetime

import can
import pytest

from firmware import seamlog
from firmware.files import atomic_write_json, current_umask
from hal import protocol as P
from hal.logdir import CLOCK_KEY, LogDir, can_clock, read_can
from host_tools.bench.cli import decode_file
from host_tools.bench.replay import replay

WALL_NS = 1_797_000_000_123_456_789  # a fixed "now" (2026-12-11): deterministic T0
FIRST_US = 1_234  # controller time of the first frame


def _t0(first_us: int = FIRST_US) -> int:
    us = WALL_NS // 1000 - first_us
    return (us + 500) // 1000 * 1000


def _frames():
    """(now_us, message, tx): irregular controller times, standard and extended ids, 0..8 bytes."""
    out = []
    now = FIRST_US
    for k in range(600):
        ext = k % 7 == 3
        data = bytes((k * 13 + i) & 0xFF for i in range(k % 9))
        msg = can.Message(arbitration_id=(0x1ABCDE0 + k if ext else 0x100 + k % 0x80), is_extended_id=ext,
                          data=data, dlc=len(data))
        out.append((now, msg, k % 3 == 0))
        now += 1 + (k * 7919) % 4000  # 1 us .. 4 ms steps, sub-ms parts everywhere
    now += 2_000_000  # a gap past a second boundary (log2asc used to print a header per frame there)
    out.append((now, can.Message(arbitration_id=0x7FF, data=b"\xff", dlc=1, is_extended_id=False), False))
    return out


def _write(d, fmt: str, frames):
    ld = LogDir(str(d), can_name=f"can.{fmt}", wall_ns=lambda: WALL_NS)
    for now, msg, tx in frames:
        ld.can_tap(msg, now, tx)
        ld.on_tick(now)
    ld.close()
    return os.path.join(str(d), f"can.{fmt}")


@pytest.mark.parametrize("fmt", ["log", "asc", "blf"])
def test_round_trip_through_python_can_readers(fmt, tmp_path):
    frames = _frames()
    path = _write(tmp_path, fmt, frames)
    t0 = _t0()
    meta = json.loads((tmp_path / "meta.json").read_text())
    assert meta[CLOCK_KEY] == {"t0_unix_us": t0} and can_clock(path) == t0
    want_unix = [t0 + now for now, _m, _tx in frames]
    # the format's own reader, absolute times: wall clock to the microsecond
    if fmt == "log":
        reader = can.CanutilsLogReader(path)
    elif fmt == "asc":
        reader = can.ASCReader(path, relative_timestamp=False)
    else:
        reader = can.BLFReader(path)
        assert reader.start_timestamp == t0 / 1e6  # the header holds the origin (all zero before 1990)
    got = list(reader)
    assert [round(m.timestamp * 1e6) for m in got] == want_unix
    assert [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in got] == \
        [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for _n, m, _tx in frames]
    if fmt != "blf":  # python-can's BLF writer keeps no direction
        assert [m.is_rx for m in got] == [not tx for _n, _m, tx in frames]
    # the generic reader (can.LogReader), through read_can: the controller clock, as recorded
    assert [t for t, _m in read_can(path)] == [now for now, _m, _tx in frames]
    res = decode_file(path)
    assert res["stats"]["clock"] == "controller" and res["stats"]["t0_unix_us"] == t0
    assert [f["fields"]["ts_us"] for f in res["frames"]] == [now for now, _m, _tx in frames]
    if fmt == "asc":  # python-can's default (relative) ASC times are the controller clock; date = T0
        head = (tmp_path / "can.asc").read_text().splitlines()
        trig = [ln for ln in head if ln.startswith("Begin Triggerblock")]
        assert len(trig) == 1
        date = datetime.strptime(trig[0].split(" ", 2)[2], "%a %b %d %H:%M:%S.%f %Y")
        assert round(date.timestamp() * 1e6) == t0
        assert [round(m.timestamp * 1e6) for m in can.LogReader(path)] == [now for now, _m, _tx in frames]


def test_log_without_the_mapping_reads_as_before(tmp_path):
    """A log recorded before the mapping (controller-clock stamps, no can_clock) decodes unchanged."""
    path = tmp_path / "can.log"
    w = can.CanutilsLogWriter(str(path))
    times = [1000, 2000, 2500, 1_000_001]
    for t in times:
        w.on_message_received(can.Message(timestamp=t / 1e6, arbitration_id=P.VALVE_CMD.frame_id,
                                          data=bytes(P.VALVE_CMD.length), is_extended_id=False))
    w.stop()
    (tmp_path / "meta.json").write_text(json.dumps({"schema": "openboom.logdir", "files": {"can": "can.log"}}))
    assert can_clock(str(path)) is None
    res = decode_file(str(path))
    assert res["stats"]["clock"] == "file"
    assert [f["fields"]["ts_us"] for f in res["frames"]] == times
    # a mapping for another file in the directory is not this file's
    (tmp_path / "meta.json").write_text(json.dumps({"files": {"can": "can.blf"}, CLOCK_KEY: {"t0_unix_us": 5}}))
    assert can_clock(str(path)) is None


@pytest.mark.skipif(shutil.which("log2asc") is None, reason="can-utils log2asc absent: apt-get install can-utils")
def test_can_utils_log2asc_converts_our_candump_log(tmp_path):
    frames = _frames()
    path = _write(tmp_path, "log", frames)
    out = tmp_path / "out.asc"
    subprocess.run(["log2asc", "-I", path, "-O", str(out), "can0"], check=True, timeout=30)
    text = out.read_text()
    assert len(re.findall(r"^date ", text, re.M)) == 1, text[:500]  # one header, not one per frame
    date = re.search(r"^date \w+ (.+)$", text, re.M).group(1)
    assert abs(datetime.strptime(date, "%b %d %H:%M:%S %Y").timestamp() - _t0() / 1e6 - FIRST_US / 1e6) < 1.0
    got = list(can.ASCReader(str(out)))  # log2asc writes times relative to the first frame
    assert len(got) == len(frames)
    assert [round(m.timestamp * 1e6) for m in got] == [now - FIRST_US for now, _m, _tx in frames]
    assert [(m.arbitration_id, bytes(m.data), m.is_rx) for m in got] == \
        [(m.arbitration_id, bytes(m.data), not tx) for _n, m, tx in frames]


@pytest.mark.sil
@pytest.mark.parametrize("fmt", ["log", "blf"])
def test_sil_run_stamps_the_wall_clock_and_replays_exactly(fmt, tmp_path):
    """A lockstep run: CAN stamps are wall-clock, they map back onto seam.bin's ticks, replay is exact."""
    from sim_target import lockstep as L
    d = str(tmp_path / "run")
    L.run(L.RunConfig("lab", "nrcdc", duration_s=1.0, log_dir=d, log_can_name=f"can.{fmt}"))
    meta = json.loads(open(os.path.join(d, "meta.json")).read())
    t0 = meta[CLOCK_KEY]["t0_unix_us"]
    assert meta["started_unix_s"] - 5 < t0 / 1e6 < meta["stopped_unix_s"] + 5
    path = os.path.join(d, f"can.{fmt}")
    assert min(m.timestamp for m in can.LogReader(path)) > 1.7e9  # the file holds wall-clock Unix seconds
    log = seamlog.read(os.path.join(d, "seam.bin"))
    ticks = {t[0] for t in log.ticks}
    cmd = [t for t, m in read_can(path) if m.arbitration_id == P.VALVE_CMD.frame_id]
    assert len(cmd) >= 400 and set(cmd) <= ticks  # every command frame at the tick that sent it
    assert replay(log)["exact"]


def test_atomic_writes_honour_the_umask(tmp_path):
    old = os.umask(0o027)
    try:
        assert current_umask() == 0o027
        atomic_write_json(tmp_path / "a.json", {"x": 1})
        with open(tmp_path / "plain.txt", "w") as fh:  # what every other log gets
            fh.write("x")
        mode = stat.S_IMODE(os.stat(tmp_path / "a.json").st_mode)
        assert mode == 0o640 == stat.S_IMODE(os.stat(tmp_path / "plain.txt").st_mode)
        os.umask(0o002)
        atomic_write_json(tmp_path / "b.json", {"x": 1})
        assert stat.S_IMODE(os.stat(tmp_path / "b.json").st_mode) == 0o664
        os.chmod(tmp_path / "b.json", 0o600)  # an existing file keeps its mode, like open(path, "w")
        atomic_write_json(tmp_path / "b.json", {"x": 2})
        assert stat.S_IMODE(os.stat(tmp_path / "b.json").st_mode) == 0o600
        # a LogDir's meta.json (atomic) and its CAN log (plain open) end up alike
        _write(tmp_path / "run", "log", _frames()[:3])
        modes = {stat.S_IMODE(os.stat(tmp_path / "run" / n).st_mode) for n in ("meta.json", "can.log", "seam.bin")}
        assert modes == {0o664}
    finally:
        os.umask(old)


def test_real_time_run_stamps_frames_with_the_wall_clock(tmp_path):
    """App.run_realtime with a LogDir: each logged frame's stamp is the wall clock at which the HAL sent it
    (python-can's virtual bus stamps the receiver's copy with time.time()), to within the tick's own run
    time; far from it if the log kept the controller clock (near 0) or a T0 from another instant."""
    from firmware.app import App
    from firmware.core import Core
    from hal.bus import open_bus
    from hal.hal import Hal
    ch = f"rt-{os.getpid()}"
    bus, spy = open_bus(f"interface=virtual,channel={ch}"), open_bus(f"interface=virtual,channel={ch}")
    try:
        core = Core()
        hal = Hal(bus, None, core.inputs)
        app = App(hal, core)
        d = tmp_path / "rt"
        with LogDir(str(d)) as ld:
            ld.attach(app, hal, core, law="nrcdc", params={})
            app.run_realtime(duration_s=0.3, spin_us=0)
        seen = []
        while (m := spy.recv(0)) is not None:
            seen.append((m.arbitration_id, bytes(m.data), m.timestamp))
    finally:
        bus.shutdown()
        spy.shutdown()
    logged = [(m.arbitration_id, bytes(m.data), m.timestamp) for m in can.LogReader(str(d / "can.log"))
              if not m.is_rx]
    assert len(logged) >= 100 and [x[:2] for x in logged] == [x[:2] for x in seen]
    diffs = sorted(abs(a[2] - b[2]) for a, b in zip(logged, seen))
    assert diffs[len(diffs) // 2] < 0.02, diffs[len(diffs) // 2]
    # and back onto the controller clock: the stamps are ticks of the run (now_us from 0, 1 ms apart)
    log_us = [t for t, m in read_can(str(d / "can.log"))]
    assert 0 <= log_us[0] < 50_000 and log_us[-1] < 400_000


def test_mapping_reaches_meta_json_within_a_second_before_close(tmp_path):
    """What a SIGKILL leaves: after the first second's flush meta.json already maps the stamps."""
    ld = LogDir(str(tmp_path), wall_ns=lambda: WALL_NS)
    msg = can.Message(arbitration_id=P.VALVE_CMD.frame_id, data=bytes(P.VALVE_CMD.length), is_extended_id=False)
    for now in range(1000, 1_002_000, 1000):
        ld.can_tap(msg, now, True)
        ld.on_tick(now)
    assert ld._meta_thread is not None
    ld._meta_thread.join()
    meta = json.loads((tmp_path / "meta.json").read_text())
    assert meta["complete"] is False and meta[CLOCK_KEY] == {"t0_unix_us": _t0(1000)}
    got = [t for t, _m in read_can(str(tmp_path / "can.log"))]  # the text flushed so far
    assert got and got == list(range(1000, 1000 + 1000 * len(got), 1000)) and got[-1] >= 1_000_000
    ld.close()
    assert json.loads((tmp_path / "meta.json").read_text())["complete"] is True
