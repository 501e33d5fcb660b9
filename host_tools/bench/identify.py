"""Least-squares identification of the eq. 14 parameters theta1..theta6 from recorded bench signals.

What is measured (the rig's sensors, as the HAL delivers them): cylinder stroke, both chamber pressures,
the IMU roll angle and rate of the pendulum (vartheta, vartheta_dot), the valve command u (V) and, where
the valve reports it, the spool position (-1..1). Geometry and hydraulic constants (linkage, areas, Ps,
Pr, u_max) come from the calibration (data sheet) and are not identified; the pressure-transducer offsets
come from the calibration too (``boom-bench zero --pump-off`` measures them: at 0.2 MPa they were 2 % on
theta4 through sqrt(Ps - P)). The chamber dead volume *is* identified (below): fittings and hoses are
rarely in the data sheet.

How the 1-DOF theta map onto the 2-DOF plant (pendulum vartheta about O, boom beta about P)
------------------------------------------------------------------------------------------
The boom row of the 2-DOF Lagrange equations, with the platform held still (bench identification), is

    I_P beta'' + M d l1 (cos zeta vartheta'' + sin zeta vartheta'^2) + M g d sin beta
        + C_a beta' + (C_P + c_v g1^2) zeta' + (T_P + g1 F_c) Sf(zeta') = g1 (A1 P1 - A2 P2)

with I_P = I1 + M d^2. Dividing by I_P gives eq. 14's x2 line with x3 = (A1 P1 - A2 P2)/I_P and

    theta1 = M g d / I_P                 (gravity stiffness on beta; K_O of the pendulum mount acts on
                                          vartheta, not on beta, so it is *not* in theta1)
    theta2 = (C_a + C_P + c_v g1(0)^2) / I_P   (all viscous damping, lumped on the joint rate)
    theta3 = (T_P + g1(0) F_c) / I_P     (Coulomb torque at the joint)
    kappa  = M d l1 / I_P                (pendulum coupling: the 2-DOF term that eq. 14 calls d1)

theta1..theta3 are therefore *effective* 1-DOF values, exactly the ones ``nominal_calibration`` computes
from a physical set. The regression is written on the joint: the damping and friction regressors use the
measured joint rate zeta' (from the stroke), which is what the cylinder, joint and seals see; the
pendulum coupling is a separate measured regressor (vartheta'' from the differentiated gyro), so it is
not aliased into theta1..3; a constant term absorbs pressure-sensor offsets. The acceleration beta'' =
zeta'' + vartheta'' is the left-hand side and g1 (A1 P1 - A2 P2) a regressor with coefficient 1/I_P, so
I_P is identified too (x3 needs it, and theta4..6 are per I_P).

The x3 line is written in force units: F = A1 P1 - A2 P2,

    F' = (beta_e k_u) f31 u - beta_e f32 - (beta_e C_t) f33 - c0,
    f31 = A1/V1 R1 + A2/V2 R2,  f32 = (A1^2/V1 + A2^2/V2) g1 zeta'  (the "f32 fix": zeta', not beta'),
    f33 = (A1/V1 + A2/V2) P_L,  V1 = V01 + A1 x_L,  V2 = V02 - A2 x_L,

and theta4 = beta_e k_u / I_P, theta5 = beta_e / I_P, theta6 = beta_e C_t / I_P follow with the identified
1/I_P (the delta method gives their intervals). theta4 and theta5 are the hydraulic parameters; they are
physical in both the 1-DOF and the 2-DOF plant. When the valve reports its spool position, u in f31 is
spool * u_max (the flow follows the spool, not the command; the field valve lags by about 13 ms).

Filtering and differentiation
-----------------------------
All raw signals are put on one uniform grid, pre-smoothed with a zero-phase low-pass at 2.5 fc (to make
the nonlinear regressors from clean rates), the equation terms are then filtered with the *same*
zero-phase Butterworth at fc (exactness: an LTI filter commutes with constant parameters and with the
central-difference derivative), decimated, and the first/last ``trim_s`` discarded (filter ends). Three
things keep the channels consistent with each other, because the field boom's pendulum coupling moves by
10-15 % on a 0.2 % gain or 0.5 ms timing error between them:

* channels sampled slower than the grid and linearly interpolated onto it (``Recording.interp_period_s``:
  IMU 5 ms, CAN sensors 2 ms) have that interpolation's sinc^2 undone in the pre-filter;
* the valve's 100 Hz spool reports are replaced by a fitted spool model (:class:`SpoolModel`, 2nd order
  plus dead time, run on the 1 kHz command) when that lowers the x3 residual; a valve that reports no
  spool gets the same model profiled on the x3 residual itself (Nelder-Mead; SIL field valve: 12.0 Hz,
  damping 0.80 found, theta4 within 0.2 %, where the bare command put it 77 % low);
* the Coulomb shape is evaluated on a joint rate pre-filtered at 10 fc (its sharp reversals otherwise leak
  into the pendulum coupling).

Nuisances chosen by profile least squares: the IMU latency (x2 residual), the Coulomb smoothing width
(x2) and the dead-volume correction dv added to both chamber volumes (x3; the hold staircase moves the
piston, so V changes by +-15 % while beta_e does not). The gyro noise is compensated in the x2 fit
(bias-compensated least squares, its covariance from noise realisations run through the same chain):
beta'' and the kappa regressor carry the same gyro noise with opposite signs.

Confidence intervals
--------------------
cov = s^2 (X^T X)^-1 * N / N_eff, s^2 = RSS/(N - p), N_eff from the residual autocorrelation (coloured
residuals carry fewer independent samples than N); 95 % = +- 1.96 sqrt(diag). Derived parameters
(theta4..6 = B * b) use the delta method with the two equations' estimates treated as independent. Then
the model structure: each profiled nuisance's sigma (from its profile's curvature; the dead volume with a
floor of 2 % of the chamber volume, which the SIL showed between noise-free and noisy runs) times each
estimate's slope against it, and half the estimates' spread over Coulomb pre-filters of 5 and 20 fc, are
added in quadrature. In the SIL (tests/test_identify_sil.py, lab and field, seeds 1-3) every 95 %
interval then contains its true value; the lab's theta2, theta3 and kappa intervals are wide (+-50..150 %)
because the stiff lab mount barely lets the pendulum move on a still platform: they are honest, not tight.

Refusal and verdict
-------------------
The data is refused (:class:`NotExcitingError`) if either regressor matrix, with its columns scaled to
unit RMS, has a condition number above ``cond_max`` (the message names the most collinear columns), or
if the joint rate or the valve command barely moved. Samples with a chamber near cavitation or within 5 %
of the supply are not used (the orifice law of eq. 8-9 does not hold there). Each estimate keeps the
parts of its std (``Estimate.parts``: regression, each nuisance, the Coulomb pre-filter spread); the
verdict (``host_tools.bench.ident.verdict``) judges the law's parameters against a target interval and
names the measurement that would help.

Where the code is
-----------------
This module is the public face (``identify``, ``Recording``, ``Options``, the results); the work is in
``host_tools.bench.ident``: ``recording`` (the Recording seam and the errors), ``spool`` (SpoolModel and the
grid + Nelder-Mead minimiser of both spool fits), ``fit`` (one fit at fixed nuisances: regressors,
least squares, intervals) and ``profile`` (the nuisance profiles around it). The linkage is
``firmware.linkage``, the core's own.
"""

from __future__ import annotations

# the public names, from the modules that hold them
from host_tools.bench.ident.fit import (
    GEOMETRY_KEYS,
    SF_SLOPE,
    THETA_NAMES,
    Z95,
    Estimate,
    Identification,
    Options,
    Regression,
    sf,
    stroke_to_joint,
)
from host_tools.bench.ident.profile import identify
from host_tools.bench.ident.recording import CHANNELS, IdentificationError, NotExcitingError, Recording
from host_tools.bench.ident.spool import SpoolModel, fit_spool_model
from host_tools.dsp import white_noise_std

__all__ = ["CHANNELS", "GEOMETRY_KEYS", "SF_SLOPE", "THETA_NAMES", "Z95", "Estimate", "Identification",
           "IdentificationError", "NotExcitingError", "Options", "Recording", "Regression", "SpoolModel",
           "fit_spool_model", "identify", "sf", "stroke_to_joint", "white_noise_std"]
