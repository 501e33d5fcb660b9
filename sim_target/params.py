"""The plant's parameter table, the lab/field parameter sets and the nominal controller calibration.

``load_plant("lab" | "field" | "field24" | path)`` reads ``sim_target/data/<name>.toml``: ``[nominal]`` (the
data sheet, every key required), ``[truth]`` (overrides: what the machine really is) and an optional
``[controller]`` (controller parameters commissioned for this machine, e.g. gains; firmware.params names),
with optional ``[controller.<law>]`` tables for what one law was commissioned with on top of it (RFC, which has
no model terms, cannot run at the model-based laws' gains on the lab bench), and ``[machine] name = "..."``
(the machine's identity: ``PlantSet.machine_id = zlib.crc32(name)``, what its I/O node reports in NODE_INFO;
every shipped file has one, a file without it is a machine with id 0, "not configured").
All are validated (``PLANT_PARAMS``, ``CONTROLLER_PARAMS``), so any bad value names key, value and range.
"""

from __future__ import annotations

import math
import tomllib
import zlib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from firmware.linkage import Linkage
from firmware.paramspec import ParamError, ParamSpec, validate

DATA_DIR = Path(__file__).with_name("data")
G_M_S2 = 9.80665

_S = ParamSpec
PLANT_PARAMS: tuple[ParamSpec, ...] = (
    # mechanics (2-DOF: pendulum vartheta about O, boom beta about P)
    _S("boom_mass_kg", "kg", 970.6, 10.0, 1e4, "boom mass M"),
    _S("boom_inertia_cog_kgm2", "kg m2", 32700.0, 1.0, 1e6, "boom roll inertia about its CoG, I1"),
    _S("cog_below_p_m", "m", 0.15, 0.0, 2.0, "boom CoG distance d below the joint P"),
    _S("pendulum_length_m", "m", 0.98, 0.05, 5.0, "pendulum rod OP, l1"),
    _S("pendulum_mass_kg", "kg", 80.0, 0.1, 1e3, "pendulum mass m_p"),
    _S("pendulum_cog_m", "m", 0.49, 0.0, 5.0, "pendulum CoG below O, lc"),
    _S("pendulum_inertia_cog_kgm2", "kg m2", 6.4, 0.0, 1e3, "pendulum inertia about its CoG, J_c"),
    _S("pivot_height_m", "m", 1.5, 0.1, 5.0, "O above the chassis/platform roll axis, h_O"),
    _S("floor_below_axis_m", "m", 0.0, 0.0, 5.0,
       "ground (or bench target plates) below the roll axis plane: the tip sensors' zero"),
    _S("half_span_m", "m", 14.0, 1.0, 30.0, "boom half-span (P to a tip)"),
    _S("mount_stiffness_nm_rad", "N m/rad", 7.28e5, 0.0, 1e8, "pendulum mount stiffness K_O on vartheta-phi"),
    _S("mount_damping_nms_rad", "N m s/rad", 3.97e5, 0.0, 1e8, "pendulum mount damping C_O on vartheta-phi"),
    _S("mount_coulomb_nm", "N m", 30.0, 0.0, 1e4, "pivot O Coulomb torque T_O"),
    _S("joint_coulomb_nm", "N m", 40.0, 0.0, 1e4, "joint P Coulomb torque T_P (on zeta)"),
    _S("joint_viscous_nms_rad", "N m s/rad", 200.0, 0.0, 1e6, "joint P viscous damping C_P (on zeta)"),
    _S("aero_damping_nms_rad", "N m s/rad", 1000.0, 0.0, 1e6, "air/structural damping on beta"),
    # linkage and cylinder
    _S("l_pq_m", "m", 0.615, 0.05, 3.0, "linkage P-Q (Table 1)"),
    _S("l_pr_m", "m", 0.570, 0.05, 3.0, "linkage P-R (Table 1)"),
    _S("l20_m", "m", 0.460, 0.05, 3.0, "cylinder length at zeta = 0 (Table 1)"),
    _S("stroke_length_m", "m", 0.18, 0.01, 2.0, "cylinder stroke"),
    _S("stroke_at_l20_m", "m", 0.09, 0.0, 2.0, "stroke reading at l2 = l20"),
    _S("bore_m", "m", 0.040, 0.005, 0.5, "piston diameter"),
    _S("rod_m", "m", 0.022, 0.002, 0.5, "rod diameter"),
    _S("seal_coulomb_n", "N", 150.0, 0.0, 1e5, "cylinder seal Coulomb force"),
    _S("seal_viscous_ns_m", "N s/m", 2000.0, 0.0, 1e7, "cylinder viscous friction"),
    _S("dead_volume_a_m3", "m3", 4e-5, 1e-7, 1e-2, "dead volume, piston side (valve, line)"),
    _S("dead_volume_b_m3", "m3", 4e-5, 1e-7, 1e-2, "dead volume, rod side"),
    _S("endstop_margin_m", "m", 0.005, 1e-4, 0.05, "end-stop cushion depth inside each stroke end"),
    _S("endstop_stiffness_n_m", "N/m", 2e8, 1e5, 1e10, "end-stop cushion stiffness"),
    _S("endstop_damping_ns_m", "N s/m", 2e5, 0.0, 1e8, "end-stop cushion damping"),
    # hydraulics and valve
    _S("bulk_modulus_pa", "Pa", 7e8, 1e7, 3e9, "effective bulk modulus beta_e"),
    _S("leakage_m3_s_pa", "m3/(s Pa)", 1e-12, 0.0, 1e-9, "internal leakage Ct (eq. 6-7)"),
    _S("hold_leakage_frac", "1", 1.0, 0.0, 1.0, "share of Ct that still joins the chambers with the valve "
       "holding (enable off): 1 without load-holding valves, 0 with load-holding valves on the cylinder ports"),
    _S("ku_m3_s_v_sqrtpa", "m3/(s V sqrt(Pa))", 1.21e-8, 1e-11, 1e-5, "valve flow gain k_u = sqrt(2) kq ki"),
    _S("u_max_v", "V", 10.0, 0.1, 100.0, "valve command full scale"),
    _S("supply_pressure_pa", "Pa", 1e7, 1e5, 5e7, "supply pressure Ps"),
    _S("return_pressure_pa", "Pa", 8e4, 0.0, 5e6, "return pressure Pr"),
    _S("spool_freq_hz", "Hz", 60.0, 0.5, 500.0, "spool 2nd-order natural frequency"),
    _S("spool_damping", "1", 0.7, 0.05, 5.0, "spool damping ratio"),
    _S("lap_frac", "1", 0.002, -0.2, 0.2, "underlap (+) / overlap (-) as a fraction of full spool travel"),
    _S("valve_null_frac", "1", 0.0, -0.2, 0.2, "spool position (fraction of full travel) at which the valve is "
       "hydraulically centred: the flow equations see spool - valve_null_frac (the null command is "
       "valve_null_frac * u_max_v, the controller's valve_null_v)"),
    _S("laminar_dp_pa", "Pa", 1e5, 1e2, 1e7, "orifice laminar transition (sqrt regularisation)"),
    _S("cavitation_pa", "Pa", 1e4, 0.0, 1e6, "chamber pressure floor"),
    _S("relief_pa", "Pa", 1.4e7, 1e6, 1e8, "cross-port relief cracking pressure"),
    _S("relief_gain_m3_s_pa", "m3/(s Pa)", 1e-10, 0.0, 1e-8, "relief flow per Pa above cracking"),
    _S("coulomb_eps_rad_s", "rad/s", 2e-3, 1e-6, 1.0, "Coulomb smoothing width, joints"),
    _S("coulomb_eps_m_s", "m/s", 1e-3, 1e-6, 1.0, "Coulomb smoothing width, seal"),
)
_TABLE = {s.name: s for s in PLANT_PARAMS}


class Params(Mapping[str, float]):
    """A validated, read-only parameter set with attribute access (``p.boom_mass_kg``)."""

    __slots__ = ("_d",)

    def __init__(self, values: Mapping[str, float]):
        object.__setattr__(self, "_d", dict(values))

    def __getattr__(self, name: str) -> float:
        try:
            return self._d[name]
        except KeyError:
            raise AttributeError(f"no plant parameter {name!r}") from None

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError("Params is read-only; use replace()")

    def __getitem__(self, key: str) -> float:
        return self._d[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._d)

    def __len__(self) -> int:
        return len(self._d)

    def __repr__(self) -> str:
        return f"Params({self._d!r})"

    def replace(self, **changes: float) -> Params:
        """A validated copy with ``changes`` applied."""
        return Params(validate(PLANT_PARAMS, {**self._d, **changes}, "replace", require_all=True))


@dataclass(frozen=True, slots=True)
class PlantSet:
    name: str
    nominal: Params
    truth: Params
    controller: Mapping[str, float] = field(default_factory=dict)  # commissioned controller parameters
    # per law (``[controller.rfc]``...): what that law was commissioned with on this machine, over ``controller``
    controller_law: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    machine: str = ""  # [machine] name: the machine's identity ("" = not configured)

    @property
    def machine_id(self) -> int:
        """``zlib.crc32`` of the machine name (NODE_INFO MachineId); 0 when the file names no machine."""
        return machine_id(self.machine)


MACHINE_NAME_MAX_BYTES = 31  # the calibration image's machine[32] field, NUL padded (TEAM.md)


def machine_id(name: str) -> int:
    """The machine id of a name: ``zlib.crc32(name.encode())`` (TEAM.md); 0 for no name."""
    return zlib.crc32(name.encode("utf-8")) if name else 0


def _check_geometry(p: Mapping[str, float], where: str) -> None:
    if p["rod_m"] >= p["bore_m"]:
        raise ParamError(f"{where}: rod_m = {p['rod_m']} must be smaller than bore_m = {p['bore_m']}")
    if not 0.0 <= p["stroke_at_l20_m"] <= p["stroke_length_m"]:
        raise ParamError(f"{where}: stroke_at_l20_m = {p['stroke_at_l20_m']} m is out of range "
                         f"(allowed 0 .. stroke_length_m = {p['stroke_length_m']})")
    lq, lr = p["l_pq_m"], p["l_pr_m"]
    lk = Linkage.from_params(p)
    for s in (0.0, p["stroke_length_m"]):
        l2 = lk.l2_m(s)
        if not lk.closes(l2):
            raise ParamError(f"{where}: cylinder length {l2:.4f} m at stroke {s} m cannot close the triangle "
                             f"l_pq_m = {lq}, l_pr_m = {lr} (allowed {abs(lq - lr):.4f} .. {lq + lr:.4f})")


OPTIONAL_NOMINAL = {"hold_leakage_frac": 1.0}


def load_plant(name_or_path: str | Path) -> PlantSet:
    """Load and validate ``lab``, ``field`` or a TOML file path; ``[truth]`` overrides ``[nominal]``."""
    path = Path(name_or_path)
    if path.suffix != ".toml" and not path.exists():
        path = DATA_DIR / f"{name_or_path}.toml"
    with open(path, "rb") as fh:
        doc = tomllib.load(fh)
    src = str(path)
    extra = sorted(set(doc) - {"schema", "schema_version", "nominal", "truth", "controller", "machine"})
    if extra:
        raise ParamError(f"{src}: unknown section(s) {', '.join(extra)} (allowed: nominal, truth, controller, "
                         f"machine)")
    machine = _machine_name(doc.get("machine", {}), src)
    if doc.get("schema", "openboom.plant") != "openboom.plant":
        raise ParamError(f"{src}: schema = {doc.get('schema')!r}, expected 'openboom.plant'")
    # keys added after plant files were written: their default is the behaviour those files had
    nominal = validate(PLANT_PARAMS, {**OPTIONAL_NOMINAL, **doc.get("nominal", {})}, f"{src} [nominal]",
                       require_all=True)
    over = doc.get("truth", {})
    validate(PLANT_PARAMS, over, f"{src} [truth]")   # unknown/bad keys are named in [truth]
    truth = validate(PLANT_PARAMS, {**nominal, **over}, f"{src} [truth]", require_all=True)
    _check_geometry(nominal, f"{src} [nominal]")
    _check_geometry(truth, f"{src} [truth]")
    from firmware.laws import LAW_NAMES
    from firmware.params import CONTROLLER_PARAMS
    ctl = dict(doc.get("controller", {}))
    per_law = {k: ctl.pop(k) for k in [k for k, v in ctl.items() if isinstance(v, dict)]}
    for law, over in per_law.items():
        if law not in LAW_NAMES:
            raise ParamError(f"{src}: [controller.{law}] is not a law (allowed: {', '.join(LAW_NAMES)})")
        validate(CONTROLLER_PARAMS, over, f"{src} [controller.{law}]")
    validate(CONTROLLER_PARAMS, ctl, f"{src} [controller]")   # names a bad key/value; gaps stay unset
    return PlantSet(path.stem, Params(nominal), Params(truth), {k: float(v) for k, v in ctl.items()},
                    {law: {k: float(v) for k, v in over.items()} for law, over in per_law.items()}, machine)


def _machine_name(sec, src: str) -> str:
    if not isinstance(sec, dict):
        raise ParamError(f"{src}: [machine] must be a table with name = \"...\"")
    extra = sorted(set(sec) - {"name"})
    if extra:
        raise ParamError(f"{src} [machine]: unknown key(s) {', '.join(extra)} (allowed: name)")
    name = sec.get("name", "")
    if not isinstance(name, str) or ("name" in sec and not name.strip()):
        raise ParamError(f"{src} [machine]: name = {name!r} must be a non-empty string")
    if len(name.encode("utf-8")) > MACHINE_NAME_MAX_BYTES:
        raise ParamError(f"{src} [machine]: name = {name!r} is {len(name.encode('utf-8'))} bytes of UTF-8 "
                         f"(allowed at most {MACHINE_NAME_MAX_BYTES})")
    return name


def areas_m2(p: Mapping[str, float]) -> tuple[float, float]:
    a1 = math.pi * p["bore_m"] ** 2 / 4.0
    return a1, a1 - math.pi * p["rod_m"] ** 2 / 4.0


TIP_MIN_M = 0.25


def nominal_calibration(nominal: Mapping[str, float]) -> dict[str, float]:
    """Controller parameters (firmware.params names) from a plant set, per model_notes §2.

    theta (eq. 14, corrected) with I_P = I1 + M d^2 and g1 at zeta = 0 (eq. 5, with eq. 1's denominator
    corrected to 2 lPQ lPR): theta1 = M g d / I_P (gravity is the only stiffness on beta; K1 of the paper is
    the series mount), theta2 = (C_aero + C_P + c_seal g1^2) / I_P, theta3 = (T_P + F_seal g1) / I_P,
    theta4 = beta_e k_u / I_P, theta5 = beta_e / I_P, theta6 = beta_e Ct / I_P.
    """
    p = nominal
    g1 = Linkage.from_params(p).g1_at_zero_m_rad()                 # eq. 1 (corrected), eq. 5 at zeta = 0
    ip = p["boom_inertia_cog_kgm2"] + p["boom_mass_kg"] * p["cog_below_p_m"] ** 2
    a1, a2 = areas_m2(p)
    s0, slen = p["stroke_at_l20_m"], p["stroke_length_m"]
    be = p["bulk_modulus_pa"]
    return {
        "theta1": p["boom_mass_kg"] * G_M_S2 * p["cog_below_p_m"] / ip,
        "theta2": (p["aero_damping_nms_rad"] + p["joint_viscous_nms_rad"] + p["seal_viscous_ns_m"] * g1 * g1) / ip,
        "theta3": (p["joint_coulomb_nm"] + p["seal_coulomb_n"] * g1) / ip,
        "theta4": be * p["ku_m3_s_v_sqrtpa"] / ip,
        "theta5": be / ip,
        "theta6": be * p["leakage_m3_s_pa"] / ip,
        "l_pq_m": p["l_pq_m"], "l_pr_m": p["l_pr_m"], "l20_m": p["l20_m"], "stroke_at_l20_m": s0,
        "a1_m2": a1, "a2_m2": a2,
        "v01_m3": p["dead_volume_a_m3"] + a1 * s0,                  # V1 = V01 + A1 xL (eq. 6), xL = 0 at l20
        "v02_m3": p["dead_volume_b_m3"] + a2 * (slen - s0),
        "ps_pa": p["supply_pressure_pa"], "pr_pa": p["return_pressure_pa"],
        "u_max_v": p["u_max_v"], "half_span_m": p["half_span_m"],
        "i_p_kgm2": ip, "stroke_max_m": slen,
        # ground clearance, explicit in every set (a calibration without it is refused): a tip reading below
        # 0.25 m is a near-contact or an echo off the boom (ultrasonics install >= 0.23 m above the ground at
        # the lowest boom position, field_knowledge.md); the lab's tips stay >= 0.61 m above its floor
        "tip_min_m": TIP_MIN_M,
    }
