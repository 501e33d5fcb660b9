"""The one linkage module (firmware.linkage, eq. 1/2/5) and its users agree; choice codes are decoded once."""

import math

import numpy as np
import pytest

from firmware.core import Core
from firmware.estimation import Estimator
from firmware.linkage import Linkage
from firmware.params import check, defaults
from firmware.paramspec import ParamError
from host_tools.bench.identify import stroke_to_joint
from sim_target.params import load_plant, nominal_calibration
from sim_target.plant import Plant


def test_linkage_derivatives_and_round_trip():
    lk = Linkage.from_params(defaults())
    for stroke in (0.01, 0.05, 0.09, 0.14, 0.17):
        l2 = lk.l2_m(stroke)
        ang = lk.angle_rad(l2)
        g1 = lk.g1_m_rad(math.sin(ang), l2)
        dg1 = lk.dg1_m(math.cos(ang), g1, l2)
        h = 1e-6  # central differences in zeta: g1 = dl2/dzeta (eq. 5), dg1 = dg1/dzeta
        lp, lm = lk.l2_from_cos_m(math.cos(ang + h)), lk.l2_from_cos_m(math.cos(ang - h))
        assert (lp - lm) / (2 * h) == pytest.approx(g1, rel=1e-8)
        gp = lk.g1_m_rad(math.sin(ang + h), lp)
        gm = lk.g1_m_rad(math.sin(ang - h), lm)
        assert (gp - gm) / (2 * h) == pytest.approx(dg1, rel=1e-6)
        assert lk.stroke_m(lk.l2_from_cos_m(math.cos(ang))) == pytest.approx(stroke, abs=1e-12)
    assert lk.zeta_rad(lk.stroke_at_l20_m) == 0.0
    assert lk.g1_at_zero_m_rad() == pytest.approx(lk.g1_m_rad(math.sin(lk.zeta0_rad), lk.l20_m), rel=1e-14)
    assert lk.closes(lk.l20_m) and not lk.closes(lk.l_pq_m + lk.l_pr_m)


class _Out:
    pass


@pytest.mark.parametrize("stroke", [-0.5, 0.0, 0.033, 0.09, 0.1234, 0.18, 2.0])  # incl. a clamped cosine
def test_joint_into_is_the_pieces_bit_for_bit(stroke):
    lk = Linkage.from_params(defaults())
    o = _Out()
    lk.joint_into(stroke, o)
    l2 = lk.l2_m(stroke)
    ang = lk.angle_rad(l2)
    g1 = lk.g1_m_rad(math.sin(ang), l2)
    assert (o.l2, o.x_l, o.zeta, o.g1) == (l2, l2 - lk.l20_m, ang - lk.zeta0_rad, g1)
    assert o.dg1 == lk.dg1_m(math.cos(ang), g1, l2)


def test_core_plant_and_identify_use_the_same_kinematics():
    ps = load_plant("lab")
    cal = check(nominal_calibration(ps.truth))
    lk = Linkage.from_params(cal)
    est = Estimator(cal)
    plant = Plant(ps.truth, None)
    strokes = np.array([0.02, 0.08, 0.15])
    zeta_i, g1_i, _ = stroke_to_joint(strokes, cal)
    for s, zi, gi in zip(strokes, zeta_i, g1_i):
        est.kinematics(float(s))
        assert est.zeta == lk.zeta_rad(float(s))
        assert zi == pytest.approx(est.zeta, abs=1e-15) and gi == pytest.approx(est.g1, rel=1e-15)
        plant.be, plant.th = est.zeta, 0.0  # joint angle zeta with the pendulum upright
        assert plant.stroke_m == pytest.approx(float(s), abs=1e-12)
        assert plant.g1_m_rad == pytest.approx(est.g1, rel=1e-12)


def test_choice_codes_are_whole_numbers():
    with pytest.raises(ParamError, match="f32_mode = 0.7 is not a whole number"):
        check({"f32_mode": 0.7})
    assert check({"observer": 2.0})["observer"] == 2.0
    core = Core({"observer": 1.5})
    assert not core.arm() and "observer" in core.param_error
