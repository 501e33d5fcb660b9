"""``open_bus``: a config string python-can would misread is refused with a reason naming the bad part."""

from __future__ import annotations

import errno
import socket

import pytest

from hal.bus import BusConfigError, open_bus


@pytest.mark.parametrize("config,fragment", [
    ("interface=virtual,chanel=sil", "chanel"),                 # a typo python-can would ignore
    ("interface=socketcan", "needs a channel"),                 # empty = every interface
    ("interface=socketcan,channel=", "needs a channel"),
    ("interface=nosuchbus,channel=x", "unknown CAN interface 'nosuchbus'"),
    ("interface=virtual,channel=x,bitrat=500000", "bitrat"),
    ("interface", "expected key=value"),
])
def test_bad_config_is_refused_by_name(config, fragment):
    with pytest.raises(BusConfigError, match=fragment.replace("(", r"\(")):
        open_bus(config)


def test_good_config_opens_and_common_keys_pass():
    bus = open_bus("interface=virtual,channel=cfg-ok,bitrate=500000,receive_own_messages=false")
    try:
        assert bus.channel_info
    finally:
        bus.shutdown()


def test_backend_exception_becomes_bus_config_error():
    # python-can-remote to a closed port raises ConnectionRefusedError deep in its backend
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with pytest.raises(BusConfigError, match="cannot open CAN bus"):
        open_bus(f"interface=remote,channel=ws://127.0.0.1:{port}/")


def test_no_kernel_can_points_to_make_vcan():
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
    except OSError as exc:
        if exc.errno != errno.EAFNOSUPPORT:
            pytest.skip(f"AF_CAN fails otherwise here: {exc}")
    else:
        s.close()
        pytest.skip("this kernel has SocketCAN: the errno-97 message cannot be shown here")
    with pytest.raises(BusConfigError, match="make test-vcan"):
        open_bus("interface=socketcan,channel=vcan0")
