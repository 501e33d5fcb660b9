"""The C99 single-precision core (``firmware/c``) behind the interface of ``firmware.core.Core``.

``CCore(params, law)`` has the attributes the project uses: ``inputs`` / ``command`` / ``telemetry``
(the Python records: the HAL writes ``inputs``, the tick copies them into the C struct and the results
back), ``tick(now_us)``, ``arm``, ``reset``, ``disarm``, ``note_overrun``, ``note_exception``,
``watchdog_ok()``, ``set_reference``, ``set_params``, ``arm_reason()``, ``param_error``, ``mode``,
``sup.mode/faults/latched/crit/press_bad/peak_*``, ``est.zeta_dot/beta/...``, ``law.set_plan`` (bench
law) and ``last_now_us``. ``make_core(params, law, core="py"|"c")`` picks one.

The C is compiled by the install (``pip install [-e] .``, ``make setup``: setup.py calls ``build``) with
the system C compiler (``$CC`` or ``cc``) into ``firmware/c/build/``, keyed by a hash of the sources,
compiler and flags, and loaded with ctypes. Sources edited since (or an install without a compiler) are
compiled on first use instead, into the same directory (or ``$XDG_CACHE_HOME/openboom`` when the package
directory is read-only). Import has no side effect; a missing compiler raises ``CCoreError`` naming what
to install. ``python -m firmware.ccore`` builds it and prints the path. Times go to C as the uint32 microsecond counter (``now_us & 0xFFFFFFFF``).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import re
import shutil
import subprocess
import tempfile
import threading

from firmware.c.gen_headers import _ctype
from firmware.laws import BENCH_LAWS, LAW_NAMES
from firmware.params import CONTROLLER_PARAMS, check, defaults
from firmware.paramspec import ParamError
from firmware.records import (
    Fault,
    Inputs,
    LiftRequest,
    LinkHealth,
    Mode,
    RefuseReason,
    Sample,
    Telemetry,
    TestStrokeResult,
    ValveCommand,
)
from firmware.reference import KINDS, Reference

C_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "c")
CORE_SOURCES = ("ob_fmath.c", "ob_params.c", "ob_linkage.c", "ob_estimation.c", "ob_reference.c", "ob_observers.c", "ob_adapt.c",
                "ob_laws.c", "ob_excitelaw.c", "ob_supervisor.c", "ob_nonce.c", "ob_core.c")
# the protocol layer (issue 24): generated DBC codecs, E2E, sbgECom parser; bound by firmware/cproto.py
PROTOCOL_SOURCES = ("ob_dbc.c", "ob_e2e.c", "ob_sbg.c")
PROTOCOL_HEADERS = ("ob_dbc.h", "ob_e2e.h", "ob_sbg.h")
BINDING_SOURCES: tuple[str, ...] = ("ob_binding.c", "ob_proto_binding.c")  # host library only (ctypes accessors)
CORE_SOURCES += PROTOCOL_SOURCES
HEADERS = ("ob_fmath.h", "ob_core.h", "ob_params.h", "ob_records.h", "ob_modes.h", "ob_linkage.h",
           "ob_estimation.h", "ob_reference.h", "ob_observers.h", "ob_adapt.h", "ob_excitelaw.h", "ob_laws.h",
           "ob_supervisor.h", "ob_nonce.h") + PROTOCOL_HEADERS
# the application around the core (issue 24): the calibration image, the drivers, the HAL schedule and
# the tick (ob_app.h); built into the same library, bound by firmware/capp.py
APP_SOURCES = ("ob_calimage.c", "ob_candrv.c", "ob_valve.c", "ob_ionode.c", "ob_ultrasonic.c", "ob_operator.c",
               "ob_sbgdrv.c", "ob_hal.c", "ob_app.c")
APP_HEADERS = ("ob_calimage.h", "ob_candrv.h", "ob_valve.h", "ob_ionode.h", "ob_ultrasonic.h", "ob_operator.h",
               "ob_sbgdrv.h", "ob_hal.h", "ob_app.h")
BINDING_SOURCES += ("ob_app_binding.c",)  # host-only accessors of the application (RAM NV, frames as bytes)
# strict IEEE binary32: no FMA contraction, no fast-math; the warning set of the issue (checked with
# -Werror by tests/test_ccore.py; the lazy build does not fail on a new compiler's new warning)
CFLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-fno-fast-math", "-Wall", "-Wextra", "-Wdouble-promotion",
          "-Wfloat-conversion", "-Wconversion", "-Wshadow")
MASK32 = 0xFFFFFFFF
LAWS = LAW_NAMES + BENCH_LAWS
_EXC_KINDS = {"prbs": 0, "chirp": 1, "ramp": 2}


class CCoreError(RuntimeError):
    """The C core cannot be built or loaded (no compiler, compile error); the message says what to do."""


_CT = {"bool": ctypes.c_bool, "uint16_t": ctypes.c_uint16, "uint32_t": ctypes.c_uint32, "float": ctypes.c_float}


def _fields(obj: object, skip: tuple[str, ...] = (), override: dict | None = None) -> list:
    return [(f, _CT[(override or {}).get(f) or _ctype(getattr(obj, f))]) for f in type(obj).__slots__
            if f not in skip]


class CSample(ctypes.Structure):
    _fields_ = _fields(Sample(), override={"status": "uint16_t"})


class CLink(ctypes.Structure):
    _fields_ = _fields(LinkHealth())


class CInputs(ctypes.Structure):
    _fields_ = [(f, CLink if f == "link" else CSample) for f in Inputs.__slots__]


class CCommand(ctypes.Structure):
    _fields_ = _fields(ValveCommand())


class CTelemetry(ctypes.Structure):
    _fields_ = _fields(Telemetry())


class CReference(ctypes.Structure):
    """ob_reference_cfg_t: reference.py Reference.set's arguments."""

    _fields_ = [("kind", ctypes.c_int16), ("amplitude_rad", ctypes.c_float), ("freq_rad_s", ctypes.c_float),
                ("phase_rad", ctypes.c_float), ("t0_us", ctypes.c_uint32), ("offset_rad", ctypes.c_float),
                ("f0_hz", ctypes.c_float), ("f1_hz", ctypes.c_float), ("duration_s", ctypes.c_float)]


class CParams(ctypes.Structure):
    _fields_ = [(s.name, ctypes.c_float) for s in CONTROLLER_PARAMS]


_SCALARS = {"float": ctypes.c_float, "bool": ctypes.c_bool, "int16_t": ctypes.c_int16, "int32_t": ctypes.c_int32,
            "uint16_t": ctypes.c_uint16, "uint32_t": ctypes.c_uint32}
_RECORDS = {"ob_params_t": CParams, "ob_inputs_t": CInputs, "ob_command_t": CCommand, "ob_telemetry_t": CTelemetry}


def _header_text(name: str, seen: set | None = None) -> str:
    """A header with its project includes inlined in the preprocessor's order, each once (the structs of
    ob_core_t live in the headers of their modules)."""
    seen = set() if seen is None else seen
    if name in seen:
        return ""
    seen.add(name)
    with open(os.path.join(C_DIR, name)) as fh:
        text = fh.read()
    return re.sub(r'#include\s+"(ob_\w+\.h)"', lambda m: _header_text(m[1], seen), text)


def _parse_structs(text: str) -> dict[str, type]:
    """ctypes mirrors of every ``typedef struct { ... } name_t;`` in a header (ob_core.h), built from the
    header itself: the one copy of the layout stays the C, and ``lib()`` checks the mirrors against
    ob_binding.c's sizeof/offsetof table. Knows the scalars of style section 12, arrays sized by a number or a
    #define, the record structs (from firmware.records) and the structs defined before."""
    text = re.sub(r"/\*.*?\*/", " ", text, flags=re.S)
    text = re.sub(r"//[^\n]*", " ", text)
    consts = {m[1]: int(m[2].rstrip("uU")) for m in re.finditer(r"#define\s+(\w+)\s+\(?(\d+[uU]?)\)?\s", text)}
    types: dict[str, type] = dict(_SCALARS, **_RECORDS)
    out: dict[str, type] = {}
    skipped: dict[str, str] = {}
    for m in re.finditer(r"typedef\s+struct\s*(?:\w+\s*)?\{(.*?)\}\s*(\w+)\s*;", text, flags=re.S):
        fields: list = []
        for decl in m[1].split(";"):
            decl = decl.strip()
            if not decl:
                continue
            tname, rest = decl.split(None, 1)
            if tname not in types:
                # not every header struct is state (ob_param_spec_t has pointers): skipped, named if used
                why = f" ({tname} is {skipped[tname]})" if tname in skipped else ""
                skipped[m[2]] = f"member type {tname!r} unknown to firmware/ccore.py{why}"
                break
            for name in rest.split(","):
                am = re.fullmatch(r"\s*(\w+)\s*(?:\[\s*(\w+)\s*\])?\s*", name)
                if am is None:
                    raise CCoreError(f"ob_core.h: struct {m[2]} declarator {name.strip()!r} not understood")
                ct = types[tname]
                if am[2]:
                    ct = ct * (int(am[2]) if am[2].isdigit() else consts[am[2]])
                fields.append((am[1], ct))
        else:
            cls = type(m[2], (ctypes.Structure,), {"_fields_": fields})
            types[m[2]] = out[m[2]] = cls
    if "ob_core_t" not in out:
        raise CCoreError(f"ob_core.h: struct ob_core_t: {skipped.get('ob_core_t', 'not found')}")
    return out


def _check_layout(L: ctypes.CDLL, structs: dict[str, type]) -> None:
    what = ctypes.c_char_p()
    i = 0
    core = structs["ob_core_t"]
    while True:
        v = L.ob_b_layout(i, ctypes.byref(what))
        if not what.value:
            break
        kind, name = what.value.decode().split(" ")
        got = (ctypes.sizeof(structs[name]) if kind == "sizeof" else
               getattr(core, name.split(".", 1)[1]).offset)
        if got != v:
            raise CCoreError(f"ctypes mirror of ob_core.h: {kind} {name} is {got}, the C says {v} "
                             "(firmware/ccore.py _parse_structs does not read ob_core.h as the compiler does)")
        i += 1
    if i == 0:
        raise CCoreError("ob_b_layout gave no entries: the library predates firmware/ccore.py")


_lib = None
_state_type: type | None = None
_lock = threading.Lock()


def core_state_type() -> type:
    """The ctypes mirror of ob_core_t (every internal state of the C core), parsed from ob_core.h and checked
    against the compiled library's layout table (ob_binding.c ob_b_layout)."""
    lib()
    assert _state_type is not None
    return _state_type


INSTALL_DIR = os.path.join(C_DIR, "build")  # where the install (setup.py) puts the library


def _cache_dir() -> str:
    d = INSTALL_DIR
    try:
        os.makedirs(d, exist_ok=True)
        if os.access(d, os.W_OK):
            return d
    except OSError:
        pass
    d = os.path.join(os.environ.get("XDG_CACHE_HOME") or os.path.expanduser("~/.cache"), "openboom")
    os.makedirs(d, exist_ok=True)
    return d


def compiler() -> str:
    cc = os.environ.get("CC") or "cc"
    path = shutil.which(cc)
    if path is None:
        raise CCoreError(f"no C compiler {cc!r} on PATH: the C core (firmware/c) is compiled with the system C "
                         "compiler at install and otherwise on first use (apt-get install gcc, or set CC)")
    return path


def library_name(cc: str) -> str:
    """libobcore-<hash>.so, the hash over the sources, the compiler's path and the flags: a library built
    from other sources (an edited .c, another compiler) is never loaded."""
    h = hashlib.sha256()
    for name in CORE_SOURCES + APP_SOURCES + BINDING_SOURCES + HEADERS + APP_HEADERS:
        with open(os.path.join(C_DIR, name), "rb") as fh:
            h.update(name.encode() + b"\0" + fh.read())
    h.update(" ".join((cc,) + CFLAGS).encode())
    return f"libobcore-{h.hexdigest()[:16]}.so"


def build(out_dir: str) -> str:
    """Compile the shared library into out_dir (atomically; kept if already there); returns its path.
    Raises CCoreError naming the missing compiler or carrying the compiler's messages."""
    cc = compiler()
    out = os.path.join(out_dir, library_name(cc))
    if os.path.exists(out):
        return out
    os.makedirs(out_dir, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".so", dir=out_dir)
    os.close(fd)
    srcs = CORE_SOURCES + APP_SOURCES + BINDING_SOURCES
    cmd = [cc, *CFLAGS, "-fPIC", "-shared", "-o", tmp, *[os.path.join(C_DIR, s) for s in srcs], "-lm"]
    try:
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode != 0:
            raise CCoreError(f"compiling the C core failed ({' '.join(cmd)}):\n{r.stderr}")
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out


def library_path() -> str:
    """The library the install built, else one built before on first use, else build it now (the
    fallback: sources edited since the install, or an install without a compiler)."""
    override = os.environ.get("OB_CCORE_LIB")  # an instrumented build (host_tools.dev.pil: coverage, sanitizers)
    if override:
        return override
    cc = compiler()
    installed = os.path.join(INSTALL_DIR, library_name(cc))
    if os.path.exists(installed):
        return installed
    return build(_cache_dir())


def lib() -> ctypes.CDLL:
    global _lib, _state_type
    with _lock:
        if _lib is None:
            L = ctypes.CDLL(library_path())
            P = ctypes.c_void_p
            sig = {
                "ob_b_sizeof_core": (ctypes.c_uint32, []), "ob_b_sizeof": (ctypes.c_uint32, [ctypes.c_int16]),
                "ob_b_inputs": (P, [P]), "ob_b_command": (P, [P]), "ob_b_telemetry": (P, [P]),
                "ob_b_params": (P, [P]), "ob_b_law": (P, [P]), "ob_b_mode": (ctypes.c_uint16, [P]), "ob_b_faults": (ctypes.c_uint32, [P]),
                "ob_b_latched": (ctypes.c_uint32, [P]), "ob_b_arm_reason": (ctypes.c_int16, [P]),
                "ob_b_gain_min_eig": (ctypes.c_float, [P]), "ob_b_u_prev": (ctypes.c_float, [P]),
                "ob_b_u_max": (ctypes.c_float, [P]), "ob_b_last_now_us": (ctypes.c_uint32, [P]),
                "ob_b_excite": (ctypes.c_int32, [P, ctypes.c_int16]),
                "ob_b_sup": (ctypes.c_double, [P, ctypes.c_int16]),
                "ob_b_apply": (ctypes.c_int32, [P, ctypes.c_uint16, ctypes.c_uint16, ctypes.c_uint32]),
                "ob_b_est": (ctypes.c_float, [P, ctypes.c_int16]),
                "ob_b_layout": (ctypes.c_uint32, [ctypes.c_int16, ctypes.POINTER(ctypes.c_char_p)]),
                "ob_core_note_exception": (None, [P, ctypes.c_uint32]),
                "ob_core_watchdog_ok": (ctypes.c_bool, [P]),
                "ob_core_set_machine": (None, [P, ctypes.c_uint32]), "ob_core_waive_test_stroke": (None, [P]),
                "ob_b_tick_n": (None, [P, P, ctypes.c_uint32, ctypes.c_uint32, P]),
                "ob_b_tick_times": (None, [P, P, ctypes.c_uint32, ctypes.c_uint32, P]),
                "ob_core_init": (None, [P, ctypes.c_int16]), "ob_core_set_params": (ctypes.c_bool, [P, P]),
                "ob_core_seed_nonce": (None, [P, ctypes.c_uint32]),
                "ob_core_set_reference": (ctypes.c_int16, [P, P]),
                "ob_core_arm": (ctypes.c_bool, [P]), "ob_core_reset": (ctypes.c_bool, [P]),
                "ob_core_disarm": (None, [P]), "ob_core_note_overrun": (None, [P, ctypes.c_uint32]),
                "ob_core_note_lateness": (None, [P, ctypes.c_uint32]),
                "ob_core_tick": (None, [P, ctypes.c_uint32]),
                "ob_core_gain_check": (ctypes.c_float, [P, ctypes.c_bool]),
                "ob_excite_set_plan": (ctypes.c_int16, [P, ctypes.c_int16] + [ctypes.c_float] * 4
                                       + [P, ctypes.c_int16] + [ctypes.c_float] * 3 + [ctypes.c_int32]
                                       + [ctypes.c_float] * 3),
            }
            for name, (res, args) in sig.items():
                f = getattr(L, name)
                f.restype = res
                f.argtypes = args
            for i, (what, ct) in enumerate((("inputs", CInputs), ("command", CCommand),
                                            ("telemetry", CTelemetry), ("params", CParams))):
                if L.ob_b_sizeof(i) != ctypes.sizeof(ct):
                    raise CCoreError(f"ctypes layout of {what} ({ctypes.sizeof(ct)} bytes) differs from the C "
                                     f"struct ({L.ob_b_sizeof(i)}): regenerate the headers")
            if L.ob_b_sizeof(4) != CInputs.link.offset or L.ob_b_sizeof(5) != CTelemetry.tick_count.offset:
                raise CCoreError("ctypes field offsets differ from the C structs: regenerate the headers")
            structs = _parse_structs(_header_text("ob_core.h"))
            _check_layout(L, structs)
            _state_type = structs["ob_core_t"]
            _lib = L
        return _lib


class _IndexedView:
    """Attributes read from the C core through one indexed accessor: FIELDS maps a name to (index, type),
    read as ``type(lib.<ACCESSOR>(core, index))`` (ob_binding.c numbers them). The ``core.sup``,
    ``core.est`` and ``core.law`` views are this with their own table."""

    __slots__ = ("_c", "_fn")
    ACCESSOR = ""
    FIELDS: dict[str, tuple[int, type]] = {}

    def __init__(self, c: CCore) -> None:
        self._c = c
        self._fn = getattr(c._lib, self.ACCESSOR)

    def __getattr__(self, name: str):
        f = type(self).FIELDS.get(name)
        if f is None:
            raise AttributeError(f"{type(self).__name__} has no field {name!r}")
        return f[1](self._fn(self._c._ptr, f[0]))


class _SupView(_IndexedView):
    """``core.sup``: the supervisor fields the tools read."""

    __slots__ = ()
    ACCESSOR = "ob_b_sup"
    FIELDS = {"crit": (0, bool), "press_bad": (1, bool), "press_lost": (2, bool), "peak_spool_err": (3, float),
              "peak_dir_us": (4, int), "peak_track_err": (5, float), "exceptions": (6, int), "degr": (7, bool),
              "trip_us": (8, int), "peak_stuck_swing": (9, float), "refuse": (10, int), "ts_result": (11, int),
              "test_ok": (12, bool), "resets": (13, int), "ts_u": (14, float), "ts_phase": (15, int),
              "crit_act": (16, bool), "peak_xt_lie": (17, float), "peak_xi": (18, float), "xt_side": (19, int)}

    @property
    def mode(self) -> int:
        return int(self._c._lib.ob_b_mode(self._c._ptr))

    @property
    def faults(self) -> int:
        return int(self._c._lib.ob_b_faults(self._c._ptr))

    @property
    def latched(self) -> int:
        return int(self._c._lib.ob_b_latched(self._c._ptr))


class _EstView(_IndexedView):
    """``core.est``: the estimator outputs the tools read."""

    __slots__ = ()
    ACCESSOR = "ob_b_est"
    FIELDS = {n: (i, float) for i, n in enumerate(("zeta_dot", "zeta", "beta", "beta_dot", "x3", "tip_l", "tip_r",
                                                   "ground_slope"))}


class _LawView(_IndexedView):
    """``core.law``: the bench law's plan and progress (``set_plan``, ``k``, ``settle``, ``run``, ``done``)."""

    __slots__ = ()
    ACCESSOR = "ob_b_excite"
    FIELDS = {"k": (0, int), "settle": (1, int), "run": (2, int), "done": (3, bool)}

    def set_plan(self, kind: str = "prbs", kp_v_rad: float = 40.0, amplitude_v: float = 1.0,
                 u_limit_v: float = 4.0, hold_rad: float = 0.0, steps_rad: tuple = (0.0,),
                 settle_s: float = 2.0, duration_s: float = 60.0, bit_s: float = 0.3, seed: int = 1,
                 f0_hz: float = 0.05, f1_hz: float = 3.0, taper_s: float = 0.5) -> None:
        if self._c.law_name != "excite":
            raise AttributeError(f"law {self._c.law_name!r} has no excitation plan")
        if kind not in _EXC_KINDS:
            raise ValueError(f"excite kind must be prbs, chirp or ramp, got {kind!r}")
        steps = tuple(float(s) for s in steps_rad)
        if not 1 <= len(steps) <= 4:
            raise ValueError(f"steps_rad needs 1..4 offsets, got {len(steps)}")
        arr = (ctypes.c_float * 4)(*(steps + (steps[-1],) * (4 - len(steps))))
        self._c._lib.ob_excite_set_plan(self._c._lawp, _EXC_KINDS[kind], kp_v_rad, amplitude_v, u_limit_v,
                                        hold_rad, arr, len(steps), settle_s, duration_s, bit_s, int(seed),
                                        f0_hz, f1_hz, taper_s)


class CCore:
    """The C core with ``firmware.core.Core``'s interface (see the module doc)."""

    def __init__(self, params: dict[str, float] | None = None, law: str = "nrcdc", float32: bool = True,
                 _at: tuple[object, int] | None = None) -> None:
        if law not in LAWS:
            raise ValueError(f"unknown law {law!r}; known: {', '.join(LAWS)}")
        self._lib = lib()
        self.law_name = law
        self.float32 = True  # always: the C core is binary32
        self._buf: object  # what keeps the core's memory alive
        if _at is None:
            self._buf = ctypes.create_string_buffer(self._lib.ob_b_sizeof_core() + 16)
            self._ptr = ctypes.cast(self._buf, ctypes.c_void_p)
            self._lib.ob_core_init(self._ptr, LAWS.index(law))
        else:  # a core initialised inside another struct (the C application, firmware/capp.py): (owner, address)
            self._buf = _at[0]
            self._ptr = ctypes.c_void_p(_at[1])
        self._cin = CInputs.from_address(self._lib.ob_b_inputs(self._ptr))
        self._ccmd = CCommand.from_address(self._lib.ob_b_command(self._ptr))
        self._ctm = CTelemetry.from_address(self._lib.ob_b_telemetry(self._ptr))
        self._lawp = ctypes.c_void_p(self._lib.ob_b_law(self._ptr))
        self.inputs = Inputs()
        self.command = ValveCommand()
        self.telemetry = Telemetry()
        self.sup = _SupView(self)
        self.est = _EstView(self)
        self.law = _LawView(self)
        self._refcheck = Reference(defaults())
        self.param_error = ""
        self.p: dict[str, float] = defaults()
        self._last_now = 0
        self._samples = tuple((getattr(self.inputs, n), getattr(self._cin, n)) for n in Inputs.__slots__
                              if n != "link")
        self._link_names = tuple(f for f, _ in CLink._fields_)
        self.set_params(params if params is not None else {})

    # -- configuration ---------------------------------------------------------------------------------
    def set_params(self, params: dict[str, float]) -> bool:
        m = self.mode
        if m == Mode.ACTIVE or m == Mode.DEGRADED:
            raise RuntimeError("set_params refused while ACTIVE/DEGRADED")
        cp = CParams()
        try:
            p = check(dict(params), source="core params")  # the table and the linkage cross-check
            self.param_error = ""
            for k, v in p.items():
                setattr(cp, k, v)
        except ParamError as e:
            p = defaults()
            self.param_error = str(e)
            for k, v in p.items():
                setattr(cp, k, v)
            cp.theta1 = float("nan")  # the C core refuses the set: defaults kept, ACTIVE refused
        self.p = p
        self._refcheck = Reference(p)
        return bool(self._lib.ob_core_set_params(self._ptr, ctypes.byref(cp)))

    @property
    def state(self):
        """A live view of the whole C core struct (``core_state_type()``): ``state.est.zeta``, ``state.obs.z4``,
        ``state.adapt.a4``, ``state.sup.osc_amp``...: host_tools/dev/state_equiv.py compares them with the
        Python core's attributes of the same names."""
        return core_state_type().from_address(self._ptr.value)

    @property
    def gain_min_eig(self) -> float:
        return float(self._lib.ob_b_gain_min_eig(self._ptr))

    def gain_check(self, paper_form: bool = False) -> float:
        return float(self._lib.ob_core_gain_check(self._ptr, paper_form))

    def gain_report(self) -> str:
        from firmware.core import gain_report_text
        return gain_report_text(self.gain_min_eig, self.p)

    def set_reference(self, kind: str, **args: float) -> None:
        self._refcheck.set(kind, **args)  # the Python checks and messages (ValueError)
        r = self._refcheck
        cfg = CReference(KINDS[kind], r.amp, r.w, r.phase, r.t0_us & MASK32, r.offset, r.f0, r.f1, r.dur)
        rc = self._lib.ob_core_set_reference(self._ptr, ctypes.byref(cfg))
        if rc != 0:
            raise ValueError(f"C core refused reference {kind!r} {args!r} (code {rc})")

    # -- operator requests ----------------------------------------------------------------------------
    def arm(self) -> bool:
        return bool(self._lib.ob_core_arm(self._ptr))

    def reset(self) -> bool:
        return bool(self._lib.ob_core_reset(self._ptr))

    def disarm(self) -> None:
        self._lib.ob_core_disarm(self._ptr)

    def note_overrun(self, missed_cycles: int = 1) -> None:
        self._lib.ob_core_note_overrun(self._ptr, int(missed_cycles) & MASK32)

    def note_lateness(self, late_us: int) -> None:
        self._lib.ob_core_note_lateness(self._ptr, max(0, int(late_us)) & MASK32)

    def note_exception(self, now_us: int) -> None:
        """As ``Core.note_exception``: SAFE (TICK_EXCEPTION), the outgoing command neutral, enable dropped."""
        self._lib.ob_core_note_exception(self._ptr, now_us & MASK32)
        c = self._ccmd
        cmd = self.command
        cmd.u_v = c.u_v
        cmd.enable = c.enable
        cmd.lift = LiftRequest(c.lift)
        cmd.t_us = now_us
        t = self._ctm
        tm = self.telemetry
        tm.t_us = now_us
        tm.mode = Mode(t.mode)
        tm.faults = t.faults
        tm.u_law_v = t.u_law_v
        self._last_now = now_us

    def watchdog_ok(self) -> bool:
        """As ``Core.watchdog_ok``: STANDBY/ACTIVE/DEGRADED/TEST with no critical monitor red."""
        return bool(self._lib.ob_core_watchdog_ok(self._ptr))

    def set_machine(self, machine_id: int) -> None:
        """As ``Core.set_machine``."""
        self._lib.ob_core_set_machine(self._ptr, int(machine_id) & MASK32)

    def waive_test_stroke(self) -> None:
        """As ``Core.waive_test_stroke`` (in-process rigs only)."""
        self._lib.ob_core_waive_test_stroke(self._ptr)

    def arm_reason(self) -> str:
        why = int(self._lib.ob_b_arm_reason(self._ptr))
        if why == 1:
            return f"arm refused: mode is {Mode(self.sup.mode).name}"
        if why == 2:
            return f"arm refused: faults {Fault(self.sup.faults)!r}"
        if why == 3:
            return f"reset refused: faults {Fault(self.sup.faults)!r}"
        if why == 4:
            return f"arm refused: invalid parameters: {self.param_error}"
        if why == 5:
            return "arm refused: " + self.gain_report()
        if why in (6, 7):
            return (f"{'arm' if why == 6 else 'reset'} refused: operator nonce {int(self.inputs.op_nonce.value)} is "
                    "not the current one (stale, reused, or from another power cycle)")
        if why == 8:
            r = RefuseReason(self.sup.refuse)
            if r == RefuseReason.HEALING:
                return f"refused: every monitor must be green for {self.p['heal_us'] / 1000:.0f} ms first (HEALING)"
            return f"refused: {r.name}"
        return ""

    def seed_nonce(self, seed: int) -> None:
        """As ``Core.seed_nonce``: start the operator nonce sequence from ``seed``."""
        self._lib.ob_core_seed_nonce(self._ptr, int(seed) & MASK32)

    @property
    def mode(self) -> Mode:
        return Mode(self._lib.ob_b_mode(self._ptr))

    @property
    def u_max(self) -> float:
        return float(self._lib.ob_b_u_max(self._ptr))

    @property
    def u_prev(self) -> float:
        return float(self._lib.ob_b_u_prev(self._ptr))

    @property
    def last_now_us(self) -> int:
        return self._last_now

    # -- the tick -----------------------------------------------------------------------------------------
    def tick(self, now_us: int) -> ValveCommand:
        for s, cs in self._samples:
            cs.value = s.value
            cs.t_us = s.t_us & MASK32
            cs.status = s.status
            cs.count = s.count & MASK32
        lk = self.inputs.link
        cl = self._cin.link
        cl.bus_off = lk.bus_off
        cl.error_frames = lk.error_frames & MASK32
        cl.send_failures = lk.send_failures & MASK32
        cl.e2e_errors = lk.e2e_errors & MASK32
        cl.serial_crc_errors = lk.serial_crc_errors & MASK32
        cl.valve_fault = lk.valve_fault
        cl.machine_id = lk.machine_id & MASK32
        cl.foreign_sender = lk.foreign_sender
        cl.valve_echo_fault = lk.valve_echo_fault
        self._lib.ob_core_tick(self._ptr, now_us & MASK32)
        return self._outputs(now_us)

    def _outputs(self, now_us: int) -> ValveCommand:
        """The C tick's command and telemetry into the Python records."""
        c = self._ccmd
        cmd = self.command
        cmd.u_v = c.u_v
        cmd.enable = c.enable
        cmd.lift = LiftRequest(c.lift)
        cmd.t_us = now_us
        t = self._ctm
        tm = self.telemetry
        tm.t_us = now_us
        tm.mode = Mode(t.mode)
        tm.faults = t.faults
        tm.beta_rad = t.beta_rad
        tm.vartheta_rad = t.vartheta_rad
        tm.zeta_rad = t.zeta_rad
        tm.zeta_dot_rad_s = t.zeta_dot_rad_s
        tm.x1d_rad = t.x1d_rad
        tm.x3_n_kgm2 = t.x3_n_kgm2
        tm.d1_hat_rad_s2 = t.d1_hat_rad_s2
        tm.d2_hat_n_kgm2_s = t.d2_hat_n_kgm2_s
        tm.u_law_v = t.u_law_v
        tm.saturated = t.saturated
        tm.ground_angle_rad = t.ground_angle_rad
        tm.tick_count = t.tick_count
        tm.op_refused = t.op_refused
        tm.refuse_reason = RefuseReason(t.refuse_reason)
        tm.test_stroke = TestStrokeResult(t.test_stroke)
        tm.op_nonce = t.op_nonce
        tm.nonce_refusals = t.nonce_refusals
        self._last_now = now_us
        return cmd


def make_core(params: dict[str, float] | None = None, law: str = "nrcdc", core: str = "py",
              float32: bool = False):
    """``Core`` (core="py") or ``CCore`` (core="c") with the same interface."""
    if core == "c":
        return CCore(params, law=law)
    if core == "py":
        from firmware.core import Core
        return Core(params, law=law, float32=float32)
    raise ValueError(f"--core must be py or c, got {core!r}")


if __name__ == "__main__":
    import sys
    try:
        print(library_path())
    except CCoreError as e:
        sys.exit(f"firmware.ccore: {e}")
