"""Bus SPEC: ``INTERFACE:CHANNEL[,key=value...]`` opens any python-can interface.

Examples: ``socketcan:vcan0`` (Linux with vcan or an adapter), ``remote:127.0.0.1:54701``
(python-can-remote, its server started with ``python -m can_remote --interface=virtual
--channel=0 --host 127.0.0.1 --port 54701``), ``pcan:PCAN_USBBUS1,bitrate=500000``.  Values of
the options are read as int or float where they look like one.
"""

from __future__ import annotations

import can

from ..errors import BadInput

LOOPBACK = "127.0.0.1"


def parse(spec: str) -> tuple[str, str, dict]:
    interface, sep, rest = spec.partition(":")
    if not sep or not interface or not rest:
        raise BadInput(f"--bus {spec}: expected INTERFACE:CHANNEL, e.g. socketcan:vcan0 or remote:127.0.0.1:54701")
    channel, *options = rest.split(",")
    kwargs: dict[str, object] = {}
    for opt in options:
        key, eq, value = opt.partition("=")
        if not eq:
            raise BadInput(f"--bus {spec}: option {opt!r} is not key=value")
        for cast in (int, float):
            try:
                kwargs[key] = cast(value)
                break
            except ValueError:
                continue
        else:
            kwargs[key] = value
    return interface, channel, kwargs


def open_bus(spec: str) -> can.BusABC:
    """The bus, or BadInput naming the interface and why it cannot be opened (exit 2)."""
    interface, channel, kwargs = parse(spec)
    try:
        return can.Bus(interface=interface, channel=channel, **kwargs)
    except Exception as e:  # every interface fails in its own way (OSError, CanError, ImportError, ...)  # noqa: BLE001
        reason = str(e).strip() or type(e).__name__
        raise BadInput(f"--bus {spec}: cannot open interface {interface!r} on {channel!r}: {reason}") from None
