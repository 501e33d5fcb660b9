"""Foundation checks: the core stays pure, parameter validation names the problem."""

import subprocess
import sys

import pytest

from firmware.paramspec import ParamError, ParamSpec, validate

SPECS = [ParamSpec("k1", "1/s", 100.0, 0.0, 1000.0, "position gain"),
         ParamSpec("ps_pa", "Pa", 10e6, 1e6, 35e6, "supply pressure")]


def test_validate_fills_defaults():
    assert validate(SPECS, {"k1": 5}) == {"k1": 5.0, "ps_pa": 10e6}


@pytest.mark.parametrize("values, words", [
    ({"k1": 2000.0}, ["k1", "2000.0", "0.0 .. 1000.0"]),
    ({"k1": float("nan")}, ["k1", "nan", "not finite"]),
    ({"k1": "fast"}, ["k1", "'fast'", "not a number"]),
    ({"kk1": 1.0}, ["unknown", "kk1"]),
])
def test_validate_names_key_value_and_range(values, words):
    with pytest.raises(ParamError) as e:
        validate(SPECS, values, source="cal.toml")
    for w in words:
        assert w in str(e.value)
    assert "cal.toml" in str(e.value)


def test_validate_require_all():
    with pytest.raises(ParamError, match="missing parameter ps_pa"):
        validate(SPECS, {"k1": 1.0}, require_all=True)


def test_firmware_imports_no_hardware_or_other_packages():
    code = ("import sys, pkgutil, importlib, firmware\n"
            "for m in pkgutil.walk_packages(firmware.__path__, 'firmware.'):\n"
            "    importlib.import_module(m.name)\n"
            "bad = [n for n in sys.modules if n.split('.')[0] in ('can','serial','cantools','hal','sim_target','host_tools','matplotlib')]\n"
            "print(','.join(bad))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "", f"firmware pulled in: {out}"
