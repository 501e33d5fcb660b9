"""Each law against hand-computed values (eq. 20-27 corrected; RFC; VFPI)."""

import math
from types import SimpleNamespace as NS

import pytest

from firmware.laws import RFC, VFPI, Backstepping
from firmware.params import defaults

TH = dict(theta1=0.5, theta2=0.2, theta3=0.1, theta4=2e-4, theta5=2e4, theta6=2e-8)


def params(**kw):
    p = defaults()
    p.update(TH)
    p.update(k1=10.0, k2=4.0, k3=20.0, f32_comp=1.0)  # eq. 27 as derived; the fraction has its own test
    p.update(kw)
    return p


def est(**kw):
    e = NS(beta=0.01, beta_dot=0.002, x3=0.1, g1=0.5, dg1=-0.1, zeta_dot=0.003, vartheta_dot=-0.001, vartheta_ddot=0.02,
           c32=0.02, f33=1e5, f31_pos=3.0e4, f31_neg=2.0e4)
    e.__dict__.update(kw)
    return e


REF = NS(r0=0.02, r1=0.01, r2=-0.002, r3=-0.001)


def sf(x):
    return 2 / math.pi * math.atan(900 * x)


def dsf(x):
    return 2 / math.pi * 900 / (1 + (900 * x) ** 2)


def nrcdc_by_hand(e, r, d1, d1d, d2, use_zeta, comp=1.0):
    t1, t2, t3, t4, t5, t6 = (TH[f"theta{i}"] for i in range(1, 7))
    t5 *= comp
    k1, k2, k3 = 10.0, 4.0, 20.0
    xs = e.zeta_dot if use_zeta else e.beta_dot
    z1 = e.beta - r.r0                                   # eq. 20
    x2eq = r.r1 - k1 * z1                                # eq. 21 (#22)
    z2 = e.beta_dot - x2eq
    x2dot = e.g1 * e.x3 - t1 * e.beta - t2 * e.beta_dot - t3 * sf(xs) + d1
    x2eq_dot = r.r2 - k1 * (e.beta_dot - r.r1)
    n = x2eq_dot + t1 * e.beta + t2 * e.beta_dot + t3 * sf(xs) - d1 - k2 * z2   # eq. 23
    a2 = n / e.g1
    xs_dot = x2dot - e.vartheta_ddot if use_zeta else x2dot          # zeta'' with the fix, beta'' in the paper's
    ndot = (r.r3 - k1 * (x2dot - r.r2)) + t1 * e.beta_dot + t2 * x2dot + t3 * dsf(xs) * xs_dot - d1d \
        - k2 * (x2dot - x2eq_dot)
    a2c = ndot / e.g1 - n * e.dg1 * e.zeta_dot / e.g1 ** 2                        # eq. 26 (#25, #6)
    z3 = e.x3 - a2
    f32 = e.c32 * e.g1 * (e.zeta_dot if use_zeta else e.beta_dot)
    num = t5 * f32 + t6 * e.f33 - d2 + a2c - k3 * z3                              # eq. 27
    f31 = e.f31_pos if num >= 0 else e.f31_neg                                    # #13
    return num / (t4 * f31)


@pytest.mark.parametrize("mode", [0.0, 1.0])
def test_nrcdc_matches_hand_computation(mode):
    law = Backstepping(params(f32_mode=mode), with_obs=True)
    obs = NS(d1=0.003, d1dot=-0.01, d2=0.5)
    e = est()
    u = law.update(e, REF, obs)
    assert u == pytest.approx(nrcdc_by_hand(e, REF, 0.003, -0.01, 0.5, mode == 1.0), rel=1e-12)
    # the observers change the answer (compensation is really applied)
    assert abs(u - law.update(e, REF, NS(d1=0.0, d1dot=0.0, d2=0.0))) > 1e-3


@pytest.mark.parametrize("mode", [0.0, 1.0])
def test_flc_ignores_observers_and_uses_the_baseline_f32(mode):
    # default 1: the fair FLC has NRCDC's f32 fix; 0 is flc-paper
    law = Backstepping(params(baseline_f32_mode=mode), with_obs=False)
    e = est()
    u = law.update(e, REF, NS(d1=5.0, d1dot=5.0, d2=50.0))
    assert u == pytest.approx(nrcdc_by_hand(e, REF, 0.0, 0.0, 0.0, use_zeta=mode == 1.0), rel=1e-12)


def test_f32_comp_scales_the_compensated_f32_term():
    e = est()
    law = Backstepping(params(f32_comp=0.7), with_obs=True)
    obs = NS(d1=0.003, d1dot=-0.01, d2=0.5)
    u = law.update(e, REF, obs)
    assert u == pytest.approx(nrcdc_by_hand(e, REF, 0.003, -0.01, 0.5, True, comp=0.7), rel=1e-12)
    assert u != pytest.approx(nrcdc_by_hand(e, REF, 0.003, -0.01, 0.5, True), rel=1e-6)


def test_sign_of_u_picks_f31_branch():
    law = Backstepping(params(), with_obs=False)
    e_up = est(beta=-0.05)
    e_dn = est(beta=0.08)
    assert law.update(e_up, REF, None) > 0  # far below the reference: extend
    assert law.update(e_dn, REF, None) < 0


def test_rfc_by_hand():
    law = RFC(params())
    e = est()
    z1 = e.beta - REF.r0
    z2 = e.beta_dot - REF.r1 + 10.0 * z1
    a2 = -4.0 * z2 / e.g1
    num = -20.0 * (e.x3 - a2)
    f31 = e.f31_pos if num >= 0 else e.f31_neg
    assert law.update(e, REF, None) == pytest.approx(num / (TH["theta4"] * f31), rel=1e-12)


@pytest.mark.parametrize("pend", [False, True])
def test_vfpi_by_hand_with_antiwindup(pend):
    p = params(vfpi_kp=40.0, vfpi_ki=8.0, vfpi_kf=25.0, vfpi_pendulum_ff=1.0 if pend else 0.0)
    law = VFPI(p)
    e = est()
    err = REF.r0 - e.beta
    ff = REF.r1 - (e.vartheta_dot if pend else 0.0)
    u = law.update(e, REF, None)
    assert u == pytest.approx(40.0 * err + 8.0 * 1e-3 * err + 25.0 * ff, rel=1e-12)
    law.post(u, saturated=False)
    assert law.integ == pytest.approx(1e-3 * err)
    law.update(e, REF, None)
    law.post(10.0, saturated=True)  # saturated in the direction of e: integrator frozen
    assert law.integ == pytest.approx(1e-3 * err)
