"""``boom-bench monitor``: decodes a live lockstep rig's traffic (lab, NRCDC armed) from the bus only, and never
sends: every frame a separate listener sees on the channel was sent by the rig's own two buses."""

from __future__ import annotations

import json
import threading

import pytest

from firmware.records import Fault
from hal.bus import open_bus
from host_tools.bench.cli import main
from host_tools.bench.monitor import Monitor, fault_names


def test_monitor_once_on_a_live_rig(tmp_path, capsys):
    from sim_target import lockstep as L
    with L.Rig(L.RunConfig("lab", "nrcdc", seed=1)) as rig:
        ch = rig.bus_plant.channel_id
        sent = {"n": 0}
        for bus in (rig.bus_plant, rig.bus_ctrl):
            orig = bus.send

            def counting(msg, timeout=None, _orig=orig):
                sent["n"] += 1
                return _orig(msg, timeout)
            bus.send = counting
        listener = open_bus(f"interface=virtual,channel={ch}")
        for _ in range(500):  # armed at 0.3 s
            rig.step()
        stop = threading.Event()

        def spin():
            while not stop.is_set():
                rig.step()
        th = threading.Thread(target=spin, daemon=True)
        k0 = rig.k
        th.start()
        try:
            rc = main(["monitor", "--can", f"interface=virtual,channel={ch}", "--once", "--duration", "1.0",
                       "--nominal-height", "0.5", "--json", str(tmp_path / "m.json")])
        finally:
            stop.set()
            th.join()
        assert rc == 0
        from hal import protocol as P
        seen = 0
        dist: dict = {P.US_LEFT.frame_id: set(), P.US_RIGHT.frame_id: set()}
        while (m := listener.recv(timeout=0.0)) is not None:
            seen += 1
            if m.arbitration_id in dist:
                dist[m.arbitration_id].add(P.US_LEFT.decode_dict(bytes(m.data))["Distance"])
        listener.shutdown()
        steps = rig.k
        us_sent = (steps - k0) // 20 + 1  # 50 Hz each: at most this many while the monitor listened
    assert seen == sent["n"], "the monitor put frames on the bus"  # listener opened before the rig's frames
    text = capsys.readouterr().out
    assert "mode ACTIVE" in text and "faults 0x0" in text
    snap = json.loads((tmp_path / "m.json").read_text())
    assert snap["mode"] == "ACTIVE" and snap["faults"] == []
    pf = snap["per_frame"]
    for name in ("CTRL_STATUS", "VALVE_CMD", "VALVE_STATUS", "CYL_POS", "PRESS", "US_LEFT", "US_RIGHT"):
        assert pf[name]["count"] > 0 and pf[name]["bad_length"] == 0, name
    assert pf["VALVE_CMD"]["count"] <= steps
    assert snap["valve_cmd_enable"] is True and snap["valve_enabled"] is True
    assert abs(snap["valve_cmd_v"]) <= 10.0
    # the tip distances shown are ones the ultrasonics really sent (the listener decoded the same frames)
    assert snap["tips"]["left"]["distance_m"] in dist[P.US_LEFT.frame_id]
    assert snap["tips"]["right"]["distance_m"] in dist[P.US_RIGHT.frame_id]
    # the rig steps at whatever pace this box gives its thread in the 1 s of wall time (a loaded box: 0.1x
    # real time, 5 frames a tip): every tip frame the monitor counted was sent, and it counted some
    for side in ("left", "right"):
        assert 5 <= snap["tips"][side]["n"] <= us_sent, (side, snap["tips"][side]["n"], us_sent)
    assert 0.0 <= snap["tips"]["left"]["f10"] <= 1.0 and snap["tips"]["left"]["rms_m"] >= 0.0
    # the rig keeps running while the monitor listens, so the stroke is somewhere on the 0.05 sin t
    # trajectory: |zeta| <= 0.05 rad + platform and pendulum roll (< 0.04 rad), times g1 <= 0.56 m/rad
    assert snap["stroke_m"] == pytest.approx(rig.side.ps.truth["stroke_at_l20_m"], abs=0.06)
    assert "not on the bus" in snap["roll"]


def test_monitor_decodes_scripted_frames_and_counts_errors():
    import can

    from hal import protocol as P
    mon = Monitor(nominal_height_m=1.0)
    st = P.CTRL_STATUS
    vals = [0] * len(st.names)
    vals[st.index("Mode")] = 4
    vals[st.index("Faults")] = int(Fault.STROKE_STALE | Fault.E2E)
    mon.feed(can.Message(arbitration_id=st.frame_id, data=bytes(st.encode(vals)), is_extended_id=False, timestamp=1.0))
    us = P.US_LEFT
    for i, d in enumerate((1.05, 1.20, 0.95, 1.0)):
        v = [0] * len(us.names)
        v[us.index("Distance")] = d
        mon.feed(can.Message(arbitration_id=us.frame_id, data=bytes(us.encode(v)), is_extended_id=False,
                             timestamp=1.0 + 0.02 * i))
    mon.feed(can.Message(arbitration_id=0x7FF, data=b"\x00", is_extended_id=False, timestamp=2.0))
    mon.feed(can.Message(is_error_frame=True, timestamp=2.0))
    mon.feed(can.Message(arbitration_id=P.US_RIGHT.frame_id, data=b"\x00", is_extended_id=False, timestamp=2.0))
    s = mon.snapshot()
    assert s["mode"] == "SAFE" and s["faults"] == ["STROKE_STALE", "E2E"] == fault_names(0x81)
    left = s["tips"]["left"]
    assert left["n"] == 4 and left["f10"] == pytest.approx(0.75)
    assert left["rms_m"] == pytest.approx(((0.05 ** 2 + 0.2 ** 2 + 0.05 ** 2 + 0.0) / 4) ** 0.5, abs=1e-6)
    assert s["per_frame"]["US_LEFT"]["rate_hz"] == pytest.approx(50.0, rel=1e-6)
    assert s["per_frame"]["US_RIGHT"]["bad_length"] == 1 and s["tips"]["right"]["n"] == 0
    assert s["unknown_ids"] == 1 and s["error_frames"] == 1
    assert "mode SAFE" in mon.render()


def test_monitor_bad_config(capsys):
    assert main(["monitor", "--can", "nonsense", "--once"]) == 2
    assert "monitor" in capsys.readouterr().err
