"""Open any python-can bus: from CLI arguments, from a YAML bus section, or from python-can's
own configuration (``~/.canrc`` / ``can.ini``, ``CAN_INTERFACE`` / ``CAN_CHANNEL`` /
``CAN_BITRATE``).

CLI arguments are python-can's own (``can.cli.add_bus_arguments``): ``--interface``,
``--channel``, ``--bitrate``, ``--bus-kwargs`` …, so ``hil`` reads like ``can.logger``.
Precedence: explicit arguments > YAML bus section > python-can config/environment.
"""
from __future__ import annotations

import argparse
import contextlib
from dataclasses import dataclass, field
from typing import Any

import can
import can.cli

from ..config.loader import ConfigError

# a private IPv4 group for udp_multicast; only ever used inside a network namespace or on
# loopback routes the user made (see README)
UDP_MULTICAST_GROUP_V4 = "239.74.163.2"


@dataclass(frozen=True)
class BusConfig:
    """The ``bus:`` section of a run file."""
    interface: str | None = None      # socketcan, virtual, udp_multicast, pcan, kvaser, vector, ...
    channel: str | None = None        # vcan0, can0, a virtual channel name, a multicast group
    bitrate: int | None = 500_000
    kwargs: dict[str, Any] = field(default_factory=dict)  # passed to can.Bus as keyword arguments


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    can.cli.add_bus_arguments(parser, filter_arg=False)


def _namespace_has_bus(ns: argparse.Namespace) -> bool:
    return bool(getattr(ns, "interface", None) or getattr(ns, "channel", None) or getattr(ns, "bus_kwargs", None))


def bus_kwargs(cfg: BusConfig | None = None, ns: argparse.Namespace | None = None) -> dict:
    """The keyword arguments for ``can.Bus`` after applying the precedence rules."""
    kw: dict[str, Any] = {}
    if cfg is not None:
        if cfg.interface:
            kw["interface"] = cfg.interface
        if cfg.channel:
            kw["channel"] = cfg.channel
        if cfg.bitrate:
            kw["bitrate"] = cfg.bitrate
        kw.update(cfg.kwargs)
    if ns is not None and _namespace_has_bus(ns):
        if ns.interface:
            kw["interface"] = ns.interface
        if ns.channel:
            kw["channel"] = ns.channel
        if getattr(ns, "bitrate", None):
            kw["bitrate"] = ns.bitrate
        kw.update(getattr(ns, "bus_kwargs", None) or {})
    if kw.get("interface") == "udp_multicast":
        kw.setdefault("channel", UDP_MULTICAST_GROUP_V4)
        kw.pop("bitrate", None)  # not a CAN controller
        kw.setdefault("fd", False)
    if kw.get("interface") == "virtual":
        kw.pop("bitrate", None)
    return kw


def open_bus(cfg: BusConfig | None = None, ns: argparse.Namespace | None = None) -> can.BusABC:
    """Open the bus; with nothing given, python-can's own config file / environment decides."""
    kw = bus_kwargs(cfg, ns)   # no interface given: python-can reads its config file / environment
    try:
        return can.Bus(**kw)
    except (can.CanError, OSError, ValueError, ImportError, NotImplementedError) as exc:
        desc = ", ".join(f"{k}={v!r}" for k, v in kw.items()) or "python-can defaults (config file / environment)"
        raise ConnectionError(f"cannot open CAN bus ({desc}): {exc}") from exc


def describe_bus(bus: can.BusABC) -> str:
    """'<interface> <channel>' for messages (python-can's channel_info is 'unknown' for some)."""
    info = getattr(bus, "channel_info", "") or ""
    if info and info != "unknown":
        return info
    iface = type(bus).__module__.split(".")[-2] if "interfaces" in type(bus).__module__ else type(bus).__name__
    return f"{iface} {getattr(bus, 'channel', '') or ''}".strip()


def bus_config_from_dict(data: dict, source: str, path: str = "bus") -> BusConfig:
    from ..config.loader import from_dict
    if not isinstance(data, dict):
        raise ConfigError(source, path, f"expected a mapping (BusConfig), got {data!r}")
    return from_dict(BusConfig, data, source=source, path=path)


@contextlib.contextmanager
def opened_bus(cfg: BusConfig | None = None, ns: argparse.Namespace | None = None):
    """Context manager that always shuts the bus down (no 'not properly shut down' warnings)."""
    bus = open_bus(cfg, ns)
    try:
        yield bus
    finally:
        bus.shutdown()


def set_socketcan_rcvbuf(bus: can.BusABC, size_bytes: int = 4 * 1024 * 1024) -> bool:
    """Raise a socketcan socket's receive buffer (SO_RCVBUFFORCE, 33 on Linux) so bursts are not dropped."""
    import socket
    sock = getattr(bus, "socket", None)
    if sock is None:
        return False
    opt = getattr(socket, "SO_RCVBUFFORCE", 33)
    try:
        sock.setsockopt(socket.SOL_SOCKET, opt, size_bytes)
        return True
    except OSError:
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, size_bytes)
            return True
        except OSError:
            return False
