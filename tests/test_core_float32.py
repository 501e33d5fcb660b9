"""float32 fidelity: closed loop with every core state rounded to binary32 keeps Me within 5 % of float64."""

import pytest
from core_plant1dof import Plant1, me_deg, run_closed_loop

from firmware.core import Core
from firmware.fmath import f32


def test_f32_rounds_to_binary32():
    assert f32(0.1) != 0.1
    assert f32(0.1) == pytest.approx(0.1, rel=1e-7)
    assert f32(f32(1.0 / 3.0)) == f32(1.0 / 3.0)


@pytest.mark.parametrize("law", ["nrcdc", "vfpi"])
def test_float32_closed_loop_within_5_percent(law):
    me = {}
    for fp32 in (False, True):
        core = Core({}, law, float32=fp32)
        core.set_reference("sine", amplitude_rad=0.05, freq_rad_s=1.0)
        rows = run_closed_loop(core, Plant1(), 9.0)
        me[fp32] = me_deg(rows, 9.0 - 6.28)
        if fp32:
            assert f32(core.obs.z1) == core.obs.z1 and f32(core.est.svf_l2.e) == core.est.svf_l2.e
            assert f32(core.obs.e3) == core.obs.e3 and f32(core.est.svf_l2.u_last) == core.est.svf_l2.u_last
    assert me[True] == pytest.approx(me[False], rel=0.05), me
