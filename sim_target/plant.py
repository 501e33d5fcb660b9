"""2-DOF SIL plant: pendulum (vartheta about O), boom (beta about P), linkage, cylinder, valve, chambers.

Equations (paper = Cui et al. 2023; corrections from shared/docs/model_notes.md §1.2):
- Mechanics: Lagrange for two rigid bodies on a moving pivot O (chassis roll phi, heave), replacing the
  paper's 1-DOF eq. 4. M11 = m_p lc^2 + J_c + M l1^2, M12 = M l1 d cos(beta - vartheta), M22 = I1 + M d^2.
  The cylinder torque g1 F acts on zeta = beta - vartheta (+ on the boom, - on the pendulum: eq. 4 puts it
  on beta only). The paper's K1, C1 are the series pendulum mount on vartheta - phi (notes §1.1).
- Linkage: eq. 1 (denominator corrected to 2 lPQ lPR), l2 by the cosine rule, g1 = eq. 2/5 with zeta.
- Chambers: eq. 6-7 with the leakage sign of eq. 7 corrected to +Ct PL; V1 = V01 + A1 xL, V2 = V02 - A2 xL.
- Valve: eq. 8-9 generalised to a 4-land symmetric spool (kq1 = kq2, notes #11) with lap, a laminar-
  regularised sqrt, saturation and a 2nd-order spool lag (the paper has an ideal static valve); a null
  offset ``valve_null_frac`` (the spool position where the lands are centred) for the bench's valve zeroing.
- Hold: with the enable dropped the spool spring-centres. On a machine with pilot-operated load-holding
  valves on the cylinder ports (``hold_leakage_frac`` 0: field24) they close too, so the paper's lumped
  leakage Ct, identified with the valve in the circuit (eq. 7), no longer joins the chambers; without them (1:
  the other sets) it goes on. ``hold_leakage_m3_s_pa`` adds a failed piston seal's leakage (a fault case).
  Unsealed, the blocked differential cylinder drains both chambers to ~0.1 MPa within 10 s (the rod-area
  force extends it, the trapped oil decompresses) and the unpressurised joint lets a locked boom swing at
  twice the chassis roll (field24 passive, smooth field: beta 3.95 deg on 2.0 deg, a tip to -0.12 m; sealed:
  2.05 deg, 0.28 m).
- Main lift: ``lift_m`` raises the pivot O (and with it the whole suspension) above its working position;
  kinematic only (the lift's accelerations, ~0.2 m/s reached in a step, are not fed to the dynamics).
- Added (not in the paper): cavitation floor, port relief, end-stop cushions, smoothed Coulomb friction on
  both joints and the seal, air damping on beta. The null-force drift (A1 - A2) P0 of the asymmetric
  cylinder on a symmetric valve is not added: it emerges.
Integration: fixed-step RK4, ``substeps`` per 1 ms period, zero-order hold on the command. The
derivative is tight scalar Python (no numpy in the step), about 60 000 steps x substeps x 4 calls per run.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping

from firmware.linkage import Linkage

from .excitation import Excitation, NoExcitation, make_excitation
from .params import G_M_S2, areas_m2, load_plant

DT_S = 1e-3
DEFAULT_SUBSTEPS = 2        # 0.5 ms RK4: 60 s field run differs from 0.05 ms by 1e-7 % of RMS beta (see tests)


class Plant:
    """``Plant(p, excitation, seed=0)``; ``step(u_v, enable)`` advances one 1 ms controller period."""

    def __init__(self, p: Mapping[str, float], excitation: Excitation | None = None, seed: int = 0,
                 substeps: int = DEFAULT_SUBSTEPS, rigid: bool = False, one_dof: bool = False) -> None:
        self.p = p
        self.exc = excitation if excitation is not None else NoExcitation()
        self.seed = seed                       # the plant is deterministic; kept for the seam
        self.rigid = rigid
        self.one_dof = one_dof                 # pendulum locked to the chassis (vartheta = phi): eq. 4's 1-DOF
        self.substeps = int(substeps)
        self.k = 0                             # 1 ms step index; t_s = k * DT_S
        g = G_M_S2
        M, d, l1 = p["boom_mass_kg"], p["cog_below_p_m"], p["pendulum_length_m"]
        mp, lc = p["pendulum_mass_kg"], p["pendulum_cog_m"]
        self.m11 = mp * lc * lc + p["pendulum_inertia_cog_kgm2"] + M * l1 * l1
        self.m22 = p["boom_inertia_cog_kgm2"] + M * d * d
        self.mld = M * l1 * d
        self.kgp = mp * lc + M * l1            # pendulum gravity/base-acceleration lever
        self.kgb = M * d
        self.g = g
        self.lk = Linkage.from_params(p)                  # eq. 1, 2, 5 (firmware.linkage)
        self.l20 = self.lk.l20_m
        self.zeta0 = self.lk.zeta0_rad
        self.a1, self.a2 = areas_m2(p)
        self.s0 = p["stroke_at_l20_m"]
        self.slen = p["stroke_length_m"]
        self.v01 = p["dead_volume_a_m3"] + self.a1 * self.s0
        self.v02 = p["dead_volume_b_m3"] + self.a2 * (self.slen - self.s0)
        self.ps, self.pr = p["supply_pressure_pa"], p["return_pressure_pa"]
        self.u_max = p["u_max_v"]
        self.kv = p["ku_m3_s_v_sqrtpa"] * self.u_max      # flow gain at full spool, m3/(s sqrt(Pa))
        # state
        self.th = self.thd = self.be = self.bed = 0.0
        self.xs = self.xsd = 0.0
        # balanced start: A1 P1 = A2 P2 with P2 = Ps/2 (no net cylinder force at zeta = 0)
        self.p2 = 0.5 * self.ps
        self.p1 = self.p2 * self.a2 / self.a1
        self._xref = 0.0
        self._bk = -1
        self._bcache = (0.0, 0.0, 0.0, 0.0, 0.0)
        self.hold_leakage_m3_s_pa = 0.0       # a failed piston seal's extra leakage while holding (module doc)
        self.lift_m = 0.0                      # the main lift's height above the working position (sim_target/lift.py)
        self._deriv = self._make_deriv()
        self._deriv_hold = self._make_deriv(self._hold_ct())
        phi, phid, _, _ = self.exc.at_index(0)
        if rigid:
            self.th = self.be = phi
            self.thd = self.bed = phid
        else:
            self.th = self.be = phi            # start at rest relative to the chassis
            self.thd = self.bed = phid

    def depressurise(self) -> None:
        """Pump off, both chambers vented: supply, return and chamber pressures 0 Pa (gauge).

        The bench state for zeroing the pressure transducers (``boom-bench zero --pump-off``), with the boom
        pinned (``rigid``: the step does not integrate the hydraulics, so the chambers stay at 0 Pa). A free
        boom would press its weight into a chamber and the step's cavitation floor (``cavitation_pa``) would
        lift a vented chamber off 0: the procedure pins the boom for that reason. ``_make_deriv`` captures
        ps/pr in its closure, so it is rebuilt here.
        """
        self.ps = self.pr = 0.0
        self.p1 = self.p2 = 0.0
        self.rebuild()

    def rebuild(self) -> None:
        """Rebuild the derivatives after a change of ``p``, the pressures' supply or ``hold_leakage_m3_s_pa``
        (``_make_deriv`` captures them in its closure)."""
        self._deriv = self._make_deriv()
        self._deriv_hold = self._make_deriv(self._hold_ct())

    def _hold_ct(self) -> float:
        """The leakage joining the chambers while the valve holds (see the module doc)."""
        return self.p["hold_leakage_frac"] * self.p["leakage_m3_s_pa"] + self.hold_leakage_m3_s_pa

    # -- construction helpers ------------------------------------------------------------------------
    @classmethod
    def from_scenario(cls, scenario: str = "field", which: str = "truth", seed: int = 1, **kw) -> Plant:
        ps = load_plant(scenario)
        p = ps.truth if which == "truth" else ps.nominal
        return cls(p, make_excitation(scenario, seed=seed, half_span_m=p["half_span_m"]), seed=seed, **kw)

    @classmethod
    def rigid_boom(cls, p: Mapping[str, float], excitation: Excitation | None = None, seed: int = 0) -> Plant:
        """The unsuspended reference: boom fixed to the chassis (beta = vartheta = phi)."""
        return cls(p, excitation, seed, rigid=True)

    def _make_deriv(self, leakage_m3_s_pa: float | None = None):
        """The RK4 derivative; ``leakage_m3_s_pa`` replaces the set's Ct (the held cylinder's own leakage)."""
        p = self.p
        m11, m22, mld, kgp, kgb = self.m11, self.m22, self.mld, self.kgp, self.kgb
        l20 = self.l20
        # firmware.linkage's l2_from_cos_m and g1_m_rad, inlined on its constants: this is the RK4's hot path
        # (8 derivatives a step; the same arithmetic, so the plant stays bit for bit)
        lk_app, lk_2a, lk_qr = self.lk.a_pp_m2, self.lk.two_a_m2, self.lk.lqlr_m2
        cz0, sz0 = math.cos(self.zeta0), math.sin(self.zeta0)
        a1, a2, v01, v02 = self.a1, self.a2, self.v01, self.v02
        s0, slen = self.s0, self.slen
        ps, pr, kv = self.ps, self.pr, self.kv
        be_ = p["bulk_modulus_pa"]
        ct = p["leakage_m3_s_pa"] if leakage_m3_s_pa is None else leakage_m3_s_pa
        lap = p["lap_frac"]
        vnull = p["valve_null_frac"]                        # hydraulic centre of the spool (fraction of travel)
        dl2 = p["laminar_dp_pa"] ** 2
        pfl = p["cavitation_pa"]
        prel, krel = p["relief_pa"], p["relief_gain_m3_s_pa"]
        ko, co, to = p["mount_stiffness_nm_rad"], p["mount_damping_nms_rad"], p["mount_coulomb_nm"]
        tp, cp, caero = p["joint_coulomb_nm"], p["joint_viscous_nms_rad"], p["aero_damping_nms_rad"]
        fcs, cvs = p["seal_coulomb_n"], p["seal_viscous_ns_m"]
        er, em = p["coulomb_eps_rad_s"], p["coulomb_eps_m_s"]
        smg, kst, cst = p["endstop_margin_m"], p["endstop_stiffness_n_m"], p["endstop_damping_ns_m"]
        slo, shi = smg, slen - smg
        wsp = 2.0 * math.pi * p["spool_freq_hz"]
        wsp2, zw2 = wsp * wsp, 2.0 * p["spool_damping"] * wsp
        sin, cos, sqrt = math.sin, math.cos, math.sqrt
        one_dof = self.one_dof

        def deriv(th, thd, be, bed, p1, p2, xs, xsd, xref, phi, phid, ax, ayg, phidd):
            sth, cth, sbe, cbe = sin(th), cos(th), sin(be), cos(be)
            sz = sbe * cth - cbe * sth                      # sin(zeta), zeta = beta - vartheta (eq. 3)
            cz = cbe * cth + sbe * sth
            zd = bed - thd
            cza = cz * cz0 - sz * sz0                        # cos(zeta + zeta0)
            sza = sz * cz0 + cz * sz0
            l2 = sqrt(lk_app - lk_2a * cza)                  # eq. 1 inverted (cosine rule)
            g1 = lk_qr * sza / l2                            # eq. 2 / 5
            xl = l2 - l20
            xld = g1 * zd                                    # eq. 2
            st = s0 + xl
            # valve: 4 lands, symmetric, lap; Q = kv * opening * sqrt_reg(dp)  (eq. 8-9 generalised)
            x = (1.0 if xs > 1.0 else (-1.0 if xs < -1.0 else xs)) - vnull   # opening from the hydraulic centre
            q1 = q2 = 0.0
            o = x + lap                                      # P->A and B->T open for x > -lap
            if o > 0.0:
                d = ps - p1
                q1 = o * d * (d * d + dl2) ** -0.25
                d = p2 - pr
                q2 = -o * d * (d * d + dl2) ** -0.25
            o = lap - x                                      # A->T and P->B
            if o > 0.0:
                d = p1 - pr
                q1 -= o * d * (d * d + dl2) ** -0.25
                d = ps - p2
                q2 += o * d * (d * d + dl2) ** -0.25
            pl = p1 - p2
            # chambers: eq. 6 and eq. 7 with +Ct PL (notes #7); relief to tank above prel
            f1 = kv * q1 - a1 * xld - ct * pl
            f2 = kv * q2 + a2 * xld + ct * pl
            if p1 > prel:
                f1 -= krel * (p1 - prel)
            if p2 > prel:
                f2 -= krel * (p2 - prel)
            dp1 = be_ * f1 / (v01 + a1 * xl)
            dp2 = be_ * f2 / (v02 - a2 * xl)
            if p1 <= pfl and dp1 < 0.0:                      # cavitation floor
                dp1 = 0.0
            if p2 <= pfl and dp2 < 0.0:
                dp2 = 0.0
            # cylinder force: pressures, seal friction (smoothed Coulomb + viscous), end-stop cushions
            f = a1 * p1 - a2 * p2 - fcs * xld / (abs(xld) + em) - cvs * xld
            if st < slo:
                fs = kst * (slo - st) - cst * xld
                if fs > 0.0:
                    f += fs
            elif st > shi:
                fs = kst * (st - shi) + cst * xld
                if fs > 0.0:
                    f -= fs
            tz = g1 * f - tp * zd / (abs(zd) + er) - cp * zd   # torque on zeta (joint P friction)
            rel = thd - phid
            to_ = -ko * (th - phi) - co * rel - to * rel / (abs(rel) + er)   # series mount on vartheta - phi
            m12 = mld * cz
            r1 = to_ - tz + mld * sz * bed * bed - kgp * (ax * cth + ayg * sth)
            r2 = tz - caero * bed - mld * sz * thd * thd - kgb * (ax * cbe + ayg * sbe)
            if one_dof:                                     # vartheta prescribed = phi
                thdd = phidd
                bedd = (r2 - m12 * phidd) / m22
            else:
                det = m11 * m22 - m12 * m12
                thdd = (m22 * r1 - m12 * r2) / det
                bedd = (m11 * r2 - m12 * r1) / det
            xsdd = wsp2 * (xref - xs) - zw2 * xsd          # spool 2nd-order lag
            return thd, thdd, bed, bedd, dp1, dp2, xsd, xsdd

        return deriv

    # -- stepping --------------------------------------------------------------------------------------
    def _base(self, k: int) -> tuple[float, float, float, float, float]:
        """phi, phi_dot, the pivot O's acceleration (ax, ay + g) and phi_ddot at grid index k."""
        phi, phid, phidd, hdd = self.exc.at_index(k)
        h = self.p["pivot_height_m"]
        s, c = math.sin(phi), math.cos(phi)
        # O = (-h sin phi, heave + h cos phi)
        ax = -h * (c * phidd - s * phid * phid)
        ay = hdd - h * (s * phidd + c * phid * phid)
        return phi, phid, ax, ay + self.g, phidd

    def step(self, u_v: float, enable: bool = True) -> None:
        """Advance one 1 ms period with ``u_v`` (V) held; ``enable=False`` centres the spool (block)."""
        k = self.k
        if self.rigid:
            self.k = k + 1
            phi, phid, _, _ = self.exc.at_index(k + 1)
            self.th = self.be = phi
            self.thd = self.bed = phid
            return
        if enable and u_v == u_v:
            xref = u_v / self.u_max
            xref = 1.0 if xref > 1.0 else (-1.0 if xref < -1.0 else xref)
            f = self._deriv
        else:
            xref = 0.0
            f = self._deriv_hold                            # ports held shut: the seal's leakage only
        self._xref = xref
        b0 = self._bcache if self._bk == k else self._base(k)
        b1 = self._base(k + 1)
        self._bk, self._bcache = k + 1, b1                  # reused as the next step's start
        phi0, phid0, ax0, ay0, pdd0 = b0
        phi1, phid1, ax1, ay1, pdd1 = b1
        n = self.substeps
        h = DT_S / n
        h2, h6 = 0.5 * h, h / 6.0
        pfl = self.p["cavitation_pa"]
        th, thd, be, bed, p1, p2, xs, xsd = self.th, self.thd, self.be, self.bed, self.p1, self.p2, self.xs, self.xsd
        dphi, dphid, dax, day, dpdd = phi1 - phi0, phid1 - phid0, ax1 - ax0, ay1 - ay0, pdd1 - pdd0
        for i in range(n):
            # excitation interpolated linearly inside the 1 ms grid
            sa, sm, sb = i / n, (i + 0.5) / n, (i + 1.0) / n
            ea = (phi0 + sa * dphi, phid0 + sa * dphid, ax0 + sa * dax, ay0 + sa * day, pdd0 + sa * dpdd)
            em = (phi0 + sm * dphi, phid0 + sm * dphid, ax0 + sm * dax, ay0 + sm * day, pdd0 + sm * dpdd)
            eb = (phi0 + sb * dphi, phid0 + sb * dphid, ax0 + sb * dax, ay0 + sb * day, pdd0 + sb * dpdd)
            k1 = f(th, thd, be, bed, p1, p2, xs, xsd, xref, *ea)
            k2 = f(th + h2 * k1[0], thd + h2 * k1[1], be + h2 * k1[2], bed + h2 * k1[3],
                   p1 + h2 * k1[4], p2 + h2 * k1[5], xs + h2 * k1[6], xsd + h2 * k1[7], xref, *em)
            k3 = f(th + h2 * k2[0], thd + h2 * k2[1], be + h2 * k2[2], bed + h2 * k2[3],
                   p1 + h2 * k2[4], p2 + h2 * k2[5], xs + h2 * k2[6], xsd + h2 * k2[7], xref, *em)
            k4 = f(th + h * k3[0], thd + h * k3[1], be + h * k3[2], bed + h * k3[3],
                   p1 + h * k3[4], p2 + h * k3[5], xs + h * k3[6], xsd + h * k3[7], xref, *eb)
            th += h6 * (k1[0] + 2.0 * (k2[0] + k3[0]) + k4[0])
            thd += h6 * (k1[1] + 2.0 * (k2[1] + k3[1]) + k4[1])
            be += h6 * (k1[2] + 2.0 * (k2[2] + k3[2]) + k4[2])
            bed += h6 * (k1[3] + 2.0 * (k2[3] + k3[3]) + k4[3])
            p1 += h6 * (k1[4] + 2.0 * (k2[4] + k3[4]) + k4[4])
            p2 += h6 * (k1[5] + 2.0 * (k2[5] + k3[5]) + k4[5])
            xs += h6 * (k1[6] + 2.0 * (k2[6] + k3[6]) + k4[6])
            xsd += h6 * (k1[7] + 2.0 * (k2[7] + k3[7]) + k4[7])
            if p1 < pfl:
                p1 = pfl
            if p2 < pfl:
                p2 = pfl
        self.th, self.thd, self.be, self.bed, self.p1, self.p2, self.xs, self.xsd = th, thd, be, bed, p1, p2, xs, xsd
        self.k = k + 1

    def run(self, u_v: float, enable: bool, n_steps: int) -> None:
        for _ in range(n_steps):
            self.step(u_v, enable)

    # -- truth properties (SI) -------------------------------------------------------------------------
    @property
    def t_s(self) -> float:
        return self.k * DT_S

    @property
    def phi_rad(self) -> float:
        return self.exc.roll_at_index(self.k)

    @property
    def vartheta_rad(self) -> float:
        return self.th

    @property
    def vartheta_dot_rad_s(self) -> float:
        return self.thd

    @property
    def beta_rad(self) -> float:
        return self.be

    @property
    def beta_dot_rad_s(self) -> float:
        return self.bed

    @property
    def zeta_rad(self) -> float:
        return self.be - self.th

    @property
    def zeta_dot_rad_s(self) -> float:
        return self.bed - self.thd

    def _l2(self) -> float:
        return self.lk.l2_from_cos_m(math.cos(self.be - self.th + self.zeta0))

    @property
    def g1_m_rad(self) -> float:
        return self.lk.g1_m_rad(math.sin(self.be - self.th + self.zeta0), self._l2())

    @property
    def stroke_m(self) -> float:
        return self.lk.stroke_m(self._l2())

    @property
    def stroke_dot_m_s(self) -> float:
        return self.g1_m_rad * (self.bed - self.thd)

    @property
    def p_a_pa(self) -> float:
        return self.p1

    @property
    def p_b_pa(self) -> float:
        return self.p2

    @property
    def spool(self) -> float:
        return max(-1.0, min(1.0, self.xs))

    @property
    def cylinder_force_n(self) -> float:
        return self.a1 * self.p1 - self.a2 * self.p2

    def _p_pos(self) -> tuple[float, float]:
        """Joint P in the world frame."""
        phi = self.exc.roll_at_index(self.k)
        h, l1 = self.p["pivot_height_m"], self.p["pendulum_length_m"]
        ox = -h * math.sin(phi)
        oy = self.exc.heave_at_index(self.k) + h * math.cos(phi) + self.lift_m
        return ox + l1 * math.sin(self.th), oy - l1 * math.cos(self.th)

    def _tip_heights(self) -> tuple[float, float]:
        px, py = self._p_pos()
        s = self.p["half_span_m"]
        yl = py - s * math.sin(self.be)
        yr = py + s * math.sin(self.be)
        t = self.t_s
        f = self.p["floor_below_axis_m"]
        return yl + f - self.exc.ground_left_m(t), yr + f - self.exc.ground_right_m(t)

    @property
    def tip_left_height_m(self) -> float:
        return self._tip_heights()[0]

    @property
    def tip_right_height_m(self) -> float:
        return self._tip_heights()[1]

    @property
    def ground_angle_rad(self) -> float:
        """Slope of the ground line under the two tips (positive: right side higher)."""
        t = self.t_s
        s = self.p["half_span_m"]
        return math.atan2(self.exc.ground_right_m(t) - self.exc.ground_left_m(t), 2.0 * s)

    @property
    def target_beta_rad(self) -> float:
        """What a perfect terrain follower holds: the boom parallel to the ground line under the tips."""
        return self.ground_angle_rad

    # -- diagnostics -----------------------------------------------------------------------------------
    def energy_j(self) -> float:
        """Mechanical + stored hydraulic energy, valid for a still chassis (phi = 0, no heave).

        Chamber energy V (beta_e e^{P/beta_e} - P - beta_e) satisfies dE/dt = -P dV/dt for Pdot = -beta_e
        Vdot / V, so with the valve blocked only friction, damping and leakage change the total.
        """
        th, be = self.th, self.be
        m12 = self.mld * math.cos(be - th)
        ke = 0.5 * self.m11 * self.thd ** 2 + m12 * self.thd * self.bed + 0.5 * self.m22 * self.bed ** 2
        pe = -self.g * (self.kgp * math.cos(th) + self.kgb * math.cos(be))
        pe += 0.5 * self.p["mount_stiffness_nm_rad"] * th * th
        st = self.stroke_m
        slo, shi = self.p["endstop_margin_m"], self.slen - self.p["endstop_margin_m"]
        pen = slo - st if st < slo else (st - shi if st > shi else 0.0)
        pe += 0.5 * self.p["endstop_stiffness_n_m"] * pen * pen
        b = self.p["bulk_modulus_pa"]
        xl = self._l2() - self.l20
        eh = 0.0
        for pp, vol in ((self.p1, self.v01 + self.a1 * xl), (self.p2, self.v02 - self.a2 * xl)):
            eh += vol * (b * math.expm1(pp / b) - pp)
        return ke + pe + eh


def measure_realtime_factor(scenario: str = "field", duration_s: float = 60.0,
                            substeps: int = DEFAULT_SUBSTEPS) -> float:
    """Simulated seconds per wall-clock second for the plant alone (truth set, a steady 1 V command).

    The excitation is precomputed before timing starts (it is part of scenario set-up, not of stepping).
    """
    plant = Plant.from_scenario(scenario, substeps=substeps)
    n = int(round(duration_s / DT_S))
    plant.exc.prefetch(n + 1)
    u = 0.0
    t0 = time.perf_counter()
    for k in range(n):
        u = 1.0 if (k // 2000) % 2 else -1.0                  # slow square wave keeps the valve busy
        plant.step(u, True)
    wall = time.perf_counter() - t0
    return duration_s / wall if wall > 0 else float("inf")
