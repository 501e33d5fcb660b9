"""``open_bus(config)``: the only place the project opens a CAN bus (always through python-can).

The config string is comma-separated ``key=value`` pairs passed to ``can.Bus`` as keyword arguments:
``"interface=virtual,channel=sil"``, ``"interface=socketcan,channel=vcan0"``,
``"interface=remote,channel=ws://127.0.0.1:54701/"``. Values that look like ints, floats or booleans are
converted. An empty string uses python-can's own configuration (``~/.canrc``, ``CAN_INTERFACE`` ...).
"""

from __future__ import annotations

import errno
import functools
import inspect

import can


class BusConfigError(ValueError):
    pass


_new = object.__new__


class Frame(can.Message):
    """A ``can.Message`` whose deep copy is a plain slot copy. python-can's virtual bus deep-copies every
    frame once per receiving handle (``Message.__deepcopy__`` goes through the validating constructor: about
    three times the cost); the copy here is equal field for field (a mutable payload is copied, an
    immutable one shared), so a receiver sees the same frame. Every frame the project sends is one."""

    __slots__ = ()

    def __deepcopy__(self, memo) -> Frame:
        c = _new(Frame)
        c.timestamp = self.timestamp
        c.arbitration_id = self.arbitration_id
        c.is_extended_id = self.is_extended_id
        c.is_remote_frame = self.is_remote_frame
        c.is_error_frame = self.is_error_frame
        c.channel = self.channel
        c.dlc = self.dlc
        d = self.data
        c.data = d if type(d) is bytes else bytearray(d)
        c.is_fd = self.is_fd
        c.is_rx = self.is_rx
        c.bitrate_switch = self.bitrate_switch
        c.error_state_indicator = self.error_state_indicator
        return c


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


# Keys python-can itself takes for every interface (can.Bus, util.load_config, BusABC), whatever the backend.
_COMMON_KEYS = frozenset({
    "interface", "channel", "config_context", "ignore_config", "bitrate", "data_bitrate", "fd", "timing",
    "can_filters", "receive_own_messages", "state", "auto_reset",
})
# Backends whose empty channel means "every interface" or "a default": a typo there must not go unnoticed.
_CHANNEL_REQUIRED = frozenset({"socketcan", "remote", "virtual"})
_EAFNOSUPPORT = 97


def _backend_keys(interface: str) -> frozenset[str] | None:
    """The keyword arguments the backend's bus class names (over its MRO); None if it cannot be imported."""
    from can.interfaces import BACKENDS
    try:
        module_name, class_name = BACKENDS[interface]
    except KeyError:
        raise BusConfigError(f"unknown CAN interface {interface!r}; python-can knows: "
                             f"{', '.join(sorted(BACKENDS))}") from None
    try:
        import importlib
        cls = getattr(importlib.import_module(module_name), class_name)
    except Exception:  # optional dependency of that backend missing: python-can reports it on open
        return None
    keys: set[str] = set()
    for klass in getattr(cls, "__mro__", (cls,)):
        init = klass.__dict__.get("__init__")
        if init is None:
            continue
        try:
            params = inspect.signature(init).parameters.values()
        except (TypeError, ValueError):
            continue
        keys.update(p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY))
    keys.discard("self")
    return frozenset(keys)


def check_config(kwargs: dict, config: str) -> None:
    """Refuse keys the chosen python-can backend would silently ignore (``chanel=sil``), naming them."""
    interface = kwargs.get("interface")
    if interface is None:  # python-can's own configuration decides (~/.canrc, CAN_INTERFACE ...)
        return
    if not isinstance(interface, str):
        raise BusConfigError(f"bad CAN interface {interface!r} in {config!r}")
    accepted = _backend_keys(interface)
    if accepted is not None:
        unknown = sorted(set(kwargs) - _COMMON_KEYS - accepted)
        if unknown:
            raise BusConfigError(
                f"CAN bus config {config!r}: {', '.join(unknown)} not accepted by python-can's "
                f"{interface!r} interface (it takes: {', '.join(sorted((accepted | _COMMON_KEYS) - {'self'}))})")
    if interface in _CHANNEL_REQUIRED and not str(kwargs.get("channel") or ""):
        raise BusConfigError(f"CAN bus config {config!r}: interface {interface!r} needs a channel "
                             f"(e.g. channel=vcan0 or channel=sil); an empty one would mean every/default channel")


def open_bus(config: str = "") -> can.BusABC:
    """Open a python-can bus from a config string; any failure is a BusConfigError with a one-line reason."""
    kwargs = parse_config(config)
    check_config(kwargs, config)
    try:
        return can.Bus(**kwargs)
    except Exception as exc:  # a backend may raise anything (a kvaser bug raises NameError): one error type
        if isinstance(exc, OSError) and exc.errno == _EAFNOSUPPORT:
            raise BusConfigError(
                f"cannot open CAN bus {config!r}: this kernel has no SocketCAN (AF_CAN, errno 97). On a Linux "
                f"box with CAN run `sudo make vcan`; without kernel CAN run the SocketCAN tests inside "
                f"user-mode Linux with `make test-vcan`, or use interface=virtual / interface=remote") from exc
        raise BusConfigError(f"cannot open CAN bus {config!r}: {type(exc).__name__}: {exc}") from exc


def accept_only(bus: can.BusABC, frame_ids) -> bool:
    """Receive only the standard ``frame_ids`` on ``bus``, filtered in the kernel where the backend can
    (SocketCAN: CAN_RAW_FILTER), as a node's CAN controller filters in hardware. For a handle that reads
    only some IDs (a device emulator, the cab terminal): a babbling node then costs its process nothing
    (inside user-mode Linux every process shares one CPU, and a flood drained in Python there takes the
    controller's). Returns False, filtering nothing, on other backends: they filter in Python, where
    ``recv(0)`` returns None at the first filtered-out frame even with more queued."""
    if type(bus).__name__ != "SocketcanBus":
        return False
    bus.set_filters([{"can_id": int(i), "can_mask": 0x7FF, "extended": False} for i in frame_ids])
    return True


def tick_io(bus: can.BusABC):
    """``(recv0, send0)`` for a 1 ms tick: ``recv0()`` -> the next received frame or None, never waiting;
    ``send0(msg)`` queues one frame at once or raises (``OSError``/``can.CanError``: a full queue).

    On SocketCAN (a kernel-filtered socket bound to one channel) each is one system call on the bus's socket,
    made non-blocking: python-can's ``recv(0)`` and ``send(timeout=0)`` ask ``select()`` first, two calls per
    frame. Inside user-mode Linux (``make test-vcan``) each trapped call costs 10-40 us of the one guest CPU,
    so under a babbling node's 2400 frames/s the ``select()``s alone took about a tenth of it (python-can's
    recv 154 us a frame there, one ``recvmsg`` 80 us, measured). The frames are python-can's own
    (``capture_message``: flags, timestamp, channel); every other bus keeps python-can's calls."""
    sock = getattr(bus, "socket", None)
    channel = getattr(bus, "channel", "")
    if (type(bus).__name__ != "SocketcanBus" or sock is None or not channel
            or not getattr(bus, "_is_filtered", False)):
        return functools.partial(bus.recv, 0), functools.partial(bus.send, timeout=0)
    from can.interfaces.socketcan.socketcan import build_can_frame, capture_message

    sock.setblocking(False)  # python-can's own calls select() first, so they are unaffected
    empty = (errno.EAGAIN, errno.EWOULDBLOCK)

    def recv0():
        try:
            msg = capture_message(sock, False)
        except can.CanOperationError as exc:
            if exc.error_code in empty:
                return None
            raise
        if msg is not None and not msg.channel:
            msg.channel = channel
        return msg

    def send0(msg: can.Message) -> None:
        sock.send(build_can_frame(msg))

    return recv0, send0
