"""`boom-bench decode`: CAN logs through python-can's readers and raw SBG captures to CSV/JSON."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import can
import pytest

from firmware.records import ValveCommand
from hal import protocol as P
from hal.e2e import E2ESender
from host_tools.bench.cli import decode_file, main

SBG = Path(__file__).resolve().parent / "data" / "sbg"  # real captures, see its README


def _frames():
    s = E2ESender(P.CYL_POS.data_id)
    out = []
    for i in range(5):
        d = P.CYL_POS.encode((0, 0, 0, 0.01 * (i + 1), 0))
        s.protect(d)
        out.append(can.Message(timestamp=1.0 + i * 0.002, arbitration_id=P.CYL_POS.frame_id, is_extended_id=False,
                               data=d))
    out.append(can.Message(timestamp=2.0, arbitration_id=0x555, is_extended_id=False, data=b"\x01\x02"))
    from firmware.records import Inputs
    from hal.valve import ValveDriver
    cmd = ValveCommand()
    cmd.u_v, cmd.enable = 1.5, True
    d = ValveDriver(Inputs()).encode_command(cmd)
    out.append(can.Message(timestamp=2.5, arbitration_id=P.VALVE_CMD.frame_id, is_extended_id=False, data=d))
    return out


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
def test_decode_can_logs(tmp_path, suffix):
    path = tmp_path / f"bus{suffix}"
    with can.Logger(str(path)) as log:
        for m in _frames():
            log.on_message_received(m)
    res = decode_file(str(path))
    names = [f["name"] for f in res["frames"]]
    assert names.count("CYL_POS") == 5 and "VALVE_CMD" in names and res["stats"]["unknown"] == 1
    cyl = [f for f in res["frames"] if f["name"] == "CYL_POS"]
    assert cyl[2]["fields"]["stroke_m"] == pytest.approx(0.03)
    assert cyl[1]["fields"]["ts_us"] - cyl[0]["fields"]["ts_us"] == pytest.approx(2000, abs=2)
    vc = [f for f in res["frames"] if f["name"] == "VALVE_CMD"][0]["fields"]
    assert vc["spool_setpoint_v"] == pytest.approx(1.5) and vc["enable"] == 1 and vc["data_id_nibble"] == 1


def test_decode_sbg_json(tmp_path):
    out = tmp_path / "d.json"
    assert main(["decode", str(SBG / "ulysse_NAV.raw"), "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["stats"]["sbg_frames"] == 40 and res["stats"]["crc_errors"] == 0
    f = res["frames"][0]
    assert f["source"] == "sbg" and f["name"] == "EKF_NAV"
    assert {"ts_us", "latitude_deg", "velocity_n_m_s", "solution_status"} <= set(f["fields"])


def test_decode_csv_stdout(capsys):
    assert main(["decode", str(SBG / "ulysse_UTC.raw")]) == 0
    rows = list(csv.DictReader(io.StringIO(capsys.readouterr().out)))
    assert len(rows) == 70 and rows[0]["name"] == "UTC_TIME" and rows[0]["gps_tow_ms"] == "36780"
