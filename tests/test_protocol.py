"""The struct codecs derived from hal/boom.dbc equal cantools decoding, and the DBC meets the rate plan."""

from __future__ import annotations

import math
import random

import cantools
import pytest

from hal import protocol as P


def test_dbc_loads_strict_and_has_every_frame():
    db = cantools.database.load_file(P.DBC_PATH, strict=True)
    names = {m.name for m in db.messages}
    assert names == {"VALVE_CMD", "CYL_POS", "PRESS", "VALVE_STATUS", "US_LEFT", "US_RIGHT", "OPERATOR_CMD",
                     "CTRL_STATUS", "CTRL_STATUS2", "DTC", "NODE_INFO", "LIFT_REQ"}
    for m in db.messages:
        assert not m.is_extended_frame and m.frame_id < 0x800
        assert m.cycle_time, m.name
        assert m.comment, m.name
        for s in m.signals:
            assert s.minimum is not None and s.maximum is not None, (m.name, s.name)
    # priority order of can_and_safety.md 2.3
    order = ["VALVE_CMD", "CYL_POS", "PRESS", "VALVE_STATUS", "US_LEFT", "CTRL_STATUS", "DTC"]
    ids = [db.get_message_by_name(n).frame_id for n in order]
    assert ids == sorted(ids)


def test_e2e_messages_have_unique_data_ids():
    e2e = [c for c in P.CODECS.values() if c.data_id]
    assert {c.name for c in e2e} >= {"VALVE_CMD", "VALVE_STATUS", "CYL_POS", "PRESS", "CTRL_STATUS", "CTRL_STATUS2"}
    assert len({c.data_id for c in e2e}) == len(e2e)
    assert len({(c.data_id >> 8) & 0xF for c in e2e}) == len(e2e)  # nibbles differ too
    assert len({c.data_id & 0xFF for c in e2e}) == len(e2e)


def test_struct_decode_equals_cantools_20000_random_frames():
    rng = random.Random(20240601)
    codecs = list(P.CODECS.values())
    for _ in range(20_000):
        c = rng.choice(codecs)
        data = bytes(rng.getrandbits(8) for _ in range(c.length))
        ref = P.DB.get_message_by_frame_id(c.frame_id).decode(data, decode_choices=False, scaling=True)
        got = c.decode(data)
        assert tuple(ref) == c.names
        assert got == tuple(ref.values()), (c.name, data.hex())


def test_encode_round_trips_against_cantools():
    rng = random.Random(7)
    for c in P.CODECS.values():
        msg = P.DB.get_message_by_name(c.name)
        for _ in range(500):
            vals = []
            for s in c.signals:
                v = rng.uniform(s.minimum, s.maximum)
                vals.append(round(v) if s.scale == 1 else v)
            data = c.encode(vals)
            ref = msg.decode(bytes(data), decode_choices=False)
            for s, v in zip(c.signals, vals):
                assert math.isclose(ref[s.name], v, abs_tol=s.scale / 2 + 1e-12), (c.name, s.name)
            # cantools encodes the physical values it decoded to the same bytes
            assert msg.encode(ref, strict=True) == bytes(data)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 1e30, -1e30])
def test_encoder_saturates_never_raises(bad):
    for c in P.CODECS.values():
        data = c.encode([bad] * len(c.names))
        vals = c.decode(data)
        for s, v in zip(c.signals, vals):
            assert s.minimum <= v <= s.maximum, (c.name, s.name, v)


def test_bus_load_rate_plan_b():
    assert P.bus_load_pct(500_000) <= 50.0
    assert P.frame_bits(8) == 135 and P.frame_bits(8, True) == 160 and P.frame_bits(0) == 55
    assert P.frame_bits(1) == 65
    assert P.frame_bits(8, stuffing=False) == 111 and P.frame_bits(8, True, stuffing=False) == 131


def test_e2e_state_machine_attributes_from_the_dbc():
    # every E2E message carries the E2E_SMCheck parameters: its BA_ or the BA_DEF_DEF_ default
    for c in P.CODECS.values():
        assert (c.e2e is None) == (not c.data_id), c.name
    assert P.VALVE_CMD.e2e == (2, 4, 2, 1, 1, 2, 3, 0)
    defs = P.DB.dbc.attribute_definitions
    assert [defs[n].default_value for n in P.E2E_ATTRIBUTES] == list(P.CTRL_STATUS2.e2e)


def test_new_frames_layout():
    assert P.CTRL_STATUS2.frame_id == 0x701 and P.NODE_INFO.frame_id == 0x720
    assert P.CTRL_STATUS2.cycle_us == 100_000 and P.NODE_INFO.cycle_us == 1_000_000 and not P.NODE_INFO.data_id
    assert (P.OPERATOR_CMD.signal("Nonce").start, P.OPERATOR_CMD.signal("Nonce").length) == (24, 16)
    assert (P.VALVE_STATUS.signal("CmdCounterEcho").start, P.VALVE_STATUS.signal("CmdCounterEcho").length) == (56, 4)
    d = P.CTRL_STATUS2.decode_dict(P.CTRL_STATUS2.encode([0, 0, 0, 0xBEEF, 3, 2, 0, 0, 0]))
    assert (d["Nonce"], d["RefuseReason"], d["TestStroke"]) == (0xBEEF, 3, 2)


def test_value_tables_match_the_record_enums():
    from firmware.records import RefuseReason, TestStrokeResult
    m = P.DB.get_message_by_name("CTRL_STATUS2")
    for sig, enum in (("RefuseReason", RefuseReason), ("TestStroke", TestStrokeResult)):
        choices = {int(k): str(v) for k, v in m.get_signal_by_name(sig).choices.items()}
        assert choices == {int(e): e.name for e in enum}, sig
