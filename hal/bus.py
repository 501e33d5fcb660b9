"""``open_bus(config)``: the only place the project opens a CAN bus (always through python-can).

The config string is comma-separated ``key=value`` pairs passed to ``can.Bus`` as keyword arguments:
``"interface=virtual,channel=sil"``, ``"interface=socketcan,channel=vcan0"``,
``"interface=remote,channel=ws://127.0.0.1:54701/"``. Values that look like ints, floats or booleans are
converted. An empty string uses python-can's own configuration (``~/.canrc``, ``CAN_INTERFACE`` ...).
"""

from __future__ import annotations

import can


class BusConfigError(ValueError):
    pass


def _value(text: str):
    low = text.lower()
    if low in ("true", "yes", "on"):
        return True
    if low in ("false", "no", "off"):
        return False
    if low in ("none", "null"):
        return None
    try:
        return int(text, 0)
    except ValueError:
        pass
    try:
        return float(text)
    except ValueError:
        return text


def parse_config(config: str) -> dict:
    """``"a=1,b=x"`` -> ``{"a": 1, "b": "x"}``; raises BusConfigError naming the bad token."""
    out: dict = {}
    for token in config.split(","):
        token = token.strip()
        if not token:
            continue
        key, sep, val = token.partition("=")
        key = key.strip()
        if not sep or not key or not key.isidentifier():
            raise BusConfigError(f"bad bus config token {token!r} in {config!r}: expected key=value")
        if key in out:
            raise BusConfigError(f"bad bus config token {token!r} in {config!r}: {key} given twice")
        out[key] = _value(val.strip())
    if "bustype" in out:  # python-can's deprecated spelling
        out.setdefault("interface", out.pop("bustype"))
    return out


def open_bus(config: str = "") -> can.BusABC:
    kwargs = parse_config(config)
    try:
        return can.Bus(**kwargs)
    except (can.CanError, ValueError, TypeError, ImportError, OSError) as exc:
        raise BusConfigError(f"cannot open CAN bus {config!r}: {exc}") from exc
