"""Observers: implicit solve vs the backward-Euler equations, ESO step by hand, convergence, explicit fails."""

import math

import pytest
from core_plant1dof import Plant1, me_deg, run_closed_loop

from firmware.core import Core
from firmware.observers import Observers, levant_gains
from firmware.params import OBS_ESO, OBS_FTDO_EXPLICIT, OBS_FTDO_IMPLICIT, defaults

H = 1e-3


def obs(kind, **kw):
    p = defaults()
    p["observer"] = float(kind)
    p.update(kw)
    return Observers(p)


def seed(o, z0, z1, z2, z3, z4):
    """Observer states as if the last measurements were y2 = y3 = 0 (the implicit FTDO carries e = z - y)."""
    o.z0, o.z1, o.z2, o.z3, o.z4 = z0, z1, z2, z3, z4
    o.e0, o.e3, o.y2_last, o.y3_last = z0, z3, 0.0, 0.0


def phi(e, a):
    return abs(e) ** a * (1.0 if e > 0 else -1.0 if e < 0 else 0.0)


@pytest.mark.parametrize("y2, y3", [(0.3, 2.0), (-0.01, -0.05), (1e-9, 1e-9), (5.0, -40.0)])
def test_implicit_step_satisfies_backward_euler(y2, y3):
    o = obs(OBS_FTDO_IMPLICIT, ftdo_l1=10.0, ftdo_l2=200.0)
    seed(o, 0.01, 0.02, -0.03, 0.1, 0.5)
    o.store(0.004, -0.2)
    prev = (o.z0, o.z1, o.z2, o.z3, o.z4)
    o.correct(y2, y3)
    a1, a2, a3, a4, a5 = levant_gains(10.0, 200.0)
    b1 = a2 * math.sqrt(a1)
    e0 = o.z0 - y2
    e3 = o.z3 - y3
    if abs(e0) > 1e-12:  # off the sliding set: every equation holds with sgn(e(k))
        assert o.z2 == pytest.approx(prev[2] - H * a3 * phi(e0, 0), abs=1e-12)
        assert o.z1 == pytest.approx(prev[1] + H * (-b1 * phi(e0, 1 / 3) + o.z2), abs=1e-9)
        assert o.z0 == pytest.approx(prev[0] + H * (-a1 * phi(e0, 2 / 3) + o.z1 + 0.004), abs=1e-9)
    if abs(e3) > 1e-12:
        assert o.z4 == pytest.approx(prev[4] - H * a5 * phi(e3, 0), abs=1e-12)
        assert o.z3 == pytest.approx(prev[3] + H * (-a4 * phi(e3, 0.5) + o.z4 - 0.2), abs=1e-9)


def test_newton_fixed_six_iterations_match_twelve_over_random_residuals():
    """The cubic solve has a fixed iteration count; 6 already equals 12 to 1e-9 (model_notes 5)."""
    import random
    rng = random.Random(3)
    for _ in range(2000):
        l1 = 10 ** rng.uniform(-2, 5)
        z0 = rng.uniform(-1, 1) * 10 ** rng.uniform(-9, 0)
        res = []
        for n in (6.0, 12.0):
            o = obs(OBS_FTDO_IMPLICIT, ftdo_l1=l1, ftdo_newton_iter=n)
            seed(o, z0, 0.0, 0.0, 0.0, 0.0)
            o.correct(0.0, 0.0)
            res.append(o.z0)
        assert res[0] == pytest.approx(res[1], rel=1e-9, abs=1e-15)


def test_eso_one_step_by_hand():
    o = obs(OBS_ESO, eso_w1_rad_s=20.0, eso_w2_rad_s=40.0)
    o.z0, o.z1, o.z2, o.z3, o.z4 = 0.1, 0.2, 0.3, 1.0, 2.0
    o.store(0.05, -0.5)
    o.correct(0.12, 1.1)
    e, w = 0.02, 20.0
    assert o.z0 == pytest.approx(0.1 + H * (0.05 + 0.2 + 3 * w * e))
    assert o.z1 == pytest.approx(0.2 + H * (0.3 + 3 * w * w * e))
    assert o.z2 == pytest.approx(0.3 + H * w ** 3 * e)
    assert o.z3 == pytest.approx(1.0 + H * (-0.5 + 2.0 + 2 * 40.0 * 0.1))
    assert o.z4 == pytest.approx(2.0 + H * 40.0 ** 2 * 0.1)


def _converge(kind, **kw):
    """Open-loop 1-DOF (eq. 14 x2 row): x2' = m2 + D1, D1 steps 0 -> 0.02 rad/s^2 at t = 0.5 s."""
    o = obs(kind, **kw)
    x2 = 0.0
    m2 = 0.01
    out = []
    for k in range(3000):
        d1 = 0.02 if k >= 500 else 0.0
        x2 += H * (m2 + d1)
        o.correct(x2, 0.0)
        o.store(m2, 0.0)
        out.append(o.d1)
    return out


@pytest.mark.parametrize("kind, kw", [(OBS_FTDO_IMPLICIT, {"ftdo_l1": 0.5}), (OBS_ESO, {})])
def test_observer_converges_on_step_disturbance(kind, kw):
    d = _converge(kind, **kw)
    # stated bound: within 5 % of the 0.02 rad/s^2 step at most 1.0 s after it, and stays there
    assert all(abs(v - 0.02) < 0.001 for v in d[1500:])
    assert abs(d[499]) < 1e-4


def test_ftdo_converges_in_closed_loop_1dof_with_step_torque():
    """NRCDC on the eq. 14 test plant; a 650 N m torque step (D1 = 0.0199 rad/s^2) at t = 3 s."""
    p = defaults()
    core = Core(p, "nrcdc")
    core.set_reference("sine", amplitude_rad=0.05, freq_rad_s=1.0)
    plant = Plant1()
    rows = run_closed_loop(core, plant, 7.0, disturbance=lambda t: 650.0 if t >= 3.0 else 0.0)
    d_true = 650.0 / plant.I
    # stated bound: |D1 hat - D1| < 10 % of the step within 1.5 s, for the rest of the run
    late = [r[4] for r in rows if r[0] >= 4.5]
    assert max(abs(v - d_true) for v in late) < 0.1 * d_true
    assert me_deg(rows, 5.0) < 0.05


def test_paper_explicit_form_fails_at_1ms_where_implicit_works():
    res = {}
    for name, kind in (("explicit", OBS_FTDO_EXPLICIT), ("implicit", OBS_FTDO_IMPLICIT)):
        p = defaults()
        p.update(observer=float(kind), ftdo_paper_gains=1.0, d1_max=1e4, d2_max=1e7)
        core = Core(p, "nrcdc")
        core.set_reference("sine", amplitude_rad=0.05, freq_rad_s=1.0)
        rows = run_closed_loop(core, Plant1(), 8.0)
        u = [r[3] for r in rows[4000:]]
        chatter = sum(abs(u[i] - u[i - 1]) for i in range(1, len(u))) / len(u)
        d1 = [r[4] for r in rows[4000:]]
        jump = max(abs(d1[i] - d1[i - 1]) for i in range(1, len(d1)))
        res[name] = (me_deg(rows, 4.0), chatter, jump)
    me_x, ch_x, j_x = res["explicit"]
    me_i, ch_i, j_i = res["implicit"]
    assert j_x > 0.5  # D1 hat jumps by more than the actuator's whole authority per tick
    assert j_x > 20 * j_i
    assert ch_x > 10 * ch_i
    assert me_x > 5 * me_i
