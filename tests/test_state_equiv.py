"""C internal states against the Python core's, tick by tick (host_tools/dev/state_equiv.py, issue 25 item 4).

One short lab NRCDC run recorded through the real drivers; its seam log replayed through the double and the
float32-mode Python core and the C core. The whole matrix of laws, scenarios and modes: `make states`."""

import ctypes

import pytest

from firmware import ccore, seamlog
from host_tools.dev import state_equiv as se
from sim_target import lockstep


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    d = tmp_path_factory.mktemp("states")
    lockstep.run(lockstep.RunConfig("lab", "nrcdc", duration_s=1.2, log_dir=str(d), test_stroke=False))
    return seamlog.read(str(d / "seam.bin"))


def test_c_states_within_tolerance(log):
    r = se.compare(log)
    assert r["ok"], se.table(r)
    assert r["active_ticks"] >= 800 and "ACTIVE" in r["modes"]
    names = {s["state"] for s in r["states"]}
    # every part of the core is compared: estimator, filters, reference, observers, adaptation, law, supervisor
    for want in ("est.zeta_dot", "est.svf_l2.e", "ref.r0", "obs.e3", "obs.z4", "adapt.a4", "law.th4", "sup.u_sent",
                 "sup.osc_amp", "u_prev"):
        assert want in names, want
    assert "sup.spool_since" in {s["state"] for s in r["ints"]}
    assert len(r["states"]) > 250 and len(r["ints"]) > 100


def test_mirror_is_the_c_layout():
    """The ctypes mirror parsed from ob_core.h: layout checked against the library (ob_b_layout) at load; a
    value written through the C API reads back at its place."""
    c = ccore.CCore(law="nrcdc")
    assert ctypes.sizeof(ccore.core_state_type()) == c._lib.ob_b_sizeof_core()
    c.set_reference("step", amplitude_rad=0.01)
    assert c.state.ref.kind == 2 and c.state.ref.amp == pytest.approx(0.01)
    assert c.state.law_name == ccore.LAWS.index("nrcdc") and c.state.sup.mode == c.sup.mode


def test_a_diverging_state_is_found(log, monkeypatch):
    """A C state moved by 1e-4 from tick 600 on: the comparison names it, its tick, and fails."""
    tick = ccore.CCore.tick
    n = [0]

    def bad_tick(self, now_us):
        cmd = tick(self, now_us)
        n[0] += 1
        if n[0] > 600:
            self.state.adapt.th5 += 1e-4 * abs(self.state.adapt.th5)
        return cmd

    monkeypatch.setattr(ccore.CCore, "tick", bad_tick)
    r = se.compare(log)
    assert not r["ok"]
    worst = max(r["states"], key=lambda s: s["ulps"])
    assert worst["state"] == "adapt.th5" and worst["first_over_tick"] >= 600 and not worst["ulps_py32"] <= 65536, worst


def test_nothing_replayed_fails(log):
    empty = seamlog.SeamLog.__new__(seamlog.SeamLog)
    empty.__dict__.update(log.__dict__)
    empty.items = [it for it in log.items if it[0] == "event"]
    r = se.compare(empty)
    assert not r["ok"] and "no tick replayed" in r["why"]
    standby = seamlog.SeamLog.__new__(seamlog.SeamLog)
    standby.__dict__.update(log.__dict__)
    standby.items = [it for it in log.items if it[0] != "event"][:200]  # never armed
    r = se.compare(standby)
    assert not r["ok"] and any("no law ran" in w for w in r["why"])
