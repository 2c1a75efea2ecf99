"""Open any python-can bus: from CLI arguments, from a YAML bus section, or from python-can's
own configuration (``~/.canrc`` / ``can.ini``, ``CAN_INTERFACE`` / ``CAN_CHANNEL`` /
``CAN_BITRATE``).

CLI arguments are python-can's own (``can.cli.add_bus_arguments``): ``--interface``,
``--channel``, ``--bitrate``, ``--fd``, ``--data-bitrate``, ``--timing``, ``--bus-kwargs``, and
the bus is made by python-can's ``can.cli.create_bus_from_namespace``, so ``hil`` reads like
``can.logger``. Precedence: explicit arguments > YAML bus section > python-can config/environment.
A bus that cannot be opened raises :class:`BusOpenError`: one line with the arguments and a hint.
"""
from __future__ import annotations

import argparse
import errno
import socket
from dataclasses import dataclass, field
from typing import Any, Iterable

import can
import can.cli

# a private IPv4 group for udp_multicast; only ever used inside a network namespace or on
# loopback routes the user made (see docs/buses.md)
UDP_MULTICAST_GROUP_V4 = "239.74.163.2"

# the namespace attributes can.cli.create_bus_from_namespace reads (python-can 4.6)
NS_KEYS = ("channel", "interface", "bitrate", "fd", "data_bitrate", "can_filters", "timing", "bus_kwargs")

VCAN_SETUP = "sudo modprobe vcan && sudo ip link add dev {ch} type vcan && sudo ip link set up {ch}"

# what each hardware interface needs besides python-can (shown when opening fails)
DRIVERS = {
    "kvaser": "Kvaser CANlib (linuxcan / Kvaser drivers)", "pcan": "PEAK PCAN-Basic (libpcanbasic)",
    "vector": "Vector XL Driver Library (Windows only)", "ixxat": "IXXAT VCI driver",
    "neovi": "python-ics (pip install python-ics)", "slcan": "pyserial (pip install pyserial)",
    "serial": "pyserial (pip install pyserial)", "robotell": "pyserial (pip install pyserial)",
    "seeedstudio": "pyserial (pip install pyserial)", "gs_usb": "pyusb and gs_usb (pip install gs_usb)",
    "cantact": "cantact (pip install cantact)", "nican": "NI-CAN (Windows only)",
    "nixnet": "NI-XNET (Windows only)", "canalystii": "canalystii (pip install canalystii)",
    "systec": "SYS TEC USB-CANmodul driver (Windows)", "etas": "ETAS BOA", "usb2can": "8devices usb2can driver",
}


class BusOpenError(ConnectionError):
    """The bus could not be opened; the message is one line: the arguments, the cause, a hint."""


@dataclass(frozen=True)
class BusConfig:
    """The ``bus:`` section of a run file."""
    interface: str | None = None      # socketcan, virtual, udp_multicast, pcan, kvaser, vector, ...
    channel: str | None = None        # vcan0, can0, a virtual channel name, a multicast group
    bitrate: int | None = 500_000
    kwargs: dict[str, Any] = field(default_factory=dict)  # passed to can.Bus as keyword arguments


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    """python-can's bus arguments; ``-i`` shows INTERFACE in the usage line (choices still enforced)."""
    can.cli.add_bus_arguments(parser, filter_arg=False)
    for action in parser._actions:
        if action.dest == "interface" and action.choices:
            action.metavar = "INTERFACE"
            action.help = " ".join(action.help.split()) + " One of: " + ", ".join(action.choices) + "."


def bus_call(cfg: BusConfig | None = None, ns: argparse.Namespace | None = None) -> tuple[argparse.Namespace, dict]:
    """(namespace, keyword arguments) for ``can.cli.create_bus_from_namespace``.

    The namespace holds only the bus arguments given (not None); the keyword arguments are the YAML
    bus section plus the udp_multicast defaults (private IPv4 group) and CAN FD on socketcan and
    udp_multicast (the V2X patch is a CAN FD frame). python-can
    lets the namespace win over the keywords, and its config file / environment fill the rest."""
    given = {k: getattr(ns, k) for k in NS_KEYS if ns is not None and getattr(ns, k, None) is not None}
    base: dict[str, Any] = {}
    if cfg is not None:
        base.update({k: v for k, v in (("interface", cfg.interface), ("channel", cfg.channel),
                                        ("bitrate", cfg.bitrate)) if v})
        base.update(cfg.kwargs)
    interface = given.get("interface") or given.get("bus_kwargs", {}).get("interface") or base.get("interface")
    if interface == "udp_multicast":
        base.setdefault("channel", UDP_MULTICAST_GROUP_V4)
        base.setdefault("fd", True)   # the V2X patch is a CAN FD frame
        base.pop("bitrate", None)     # the run file's default bit rate means nothing to a UDP socket
    elif interface == "socketcan":
        base.setdefault("fd", True)   # CAN_RAW_FD_FRAMES: the V2X patch is a CAN FD frame (vcan: MTU 72)
    elif interface == "virtual":
        base.pop("bitrate", None)
    return argparse.Namespace(**given), base


def bus_kwargs(cfg: BusConfig | None = None, ns: argparse.Namespace | None = None) -> dict:
    """The keyword arguments ``can.Bus`` gets from :func:`open_bus` (before python-can's config/env)."""
    space, base = bus_call(cfg, ns)
    kw: dict[str, Any] = {"single_handle": True, **base}   # as create_bus_from_namespace builds it
    for key, value in vars(space).items():
        kw.update(value) if key == "bus_kwargs" else kw.__setitem__(key, value)
    return kw


def open_bus(cfg: BusConfig | None = None, ns: argparse.Namespace | None = None) -> can.BusABC:
    """Open the bus; with nothing given, python-can's own config file / environment decides."""
    space, base = bus_call(cfg, ns)
    try:
        return can.cli.create_bus_from_namespace(space, **base)
    except argparse.ArgumentError as exc:     # python-can wraps the interface's own error
        cause = exc.__cause__ or exc
        raise BusOpenError(describe_failure(bus_kwargs(cfg, ns), cause)) from cause


def _resolved(kw: dict) -> dict:
    """``kw`` completed by python-can's config file / environment, as can.Bus would see it."""
    try:
        return dict(can.util.load_config(config={k: v for k, v in kw.items() if k != "single_handle"}))
    except Exception:  # noqa: BLE001 - only for the error message: a broken python-can config must not hide the error
        return kw


def describe_failure(kw: dict, exc: BaseException) -> str:
    """One line: what was tried, what failed, what to do."""
    full = _resolved(kw)
    iface, ch = full.get("interface"), full.get("channel")
    shown = ", ".join(f"{k}={v!r}" for k, v in full.items() if k != "single_handle" and v is not None) or \
        "no arguments (python-can config file / environment)"
    text = " ".join(str(exc).split()) or type(exc).__name__
    if not iface:
        hint = (f"no CAN interface given{f' for channel {ch}' if ch else ''}: add -i/--interface "
                "(e.g. -i socketcan -c vcan0), or set CAN_INTERFACE or python-can's config file")
    elif isinstance(exc, TypeError) and "required positional argument" in text and "channel" in text:
        hint = f"-i {iface} needs a channel: add -c/--channel"
    elif isinstance(exc, TypeError) and "unexpected keyword argument" in text:
        hint = f"interface {iface} does not take that argument (--bus-kwargs or the run file's bus section)"
    elif iface == "socketcan" and isinstance(exc, OSError) and exc.errno == errno.EAFNOSUPPORT:
        hint = ("this kernel has no SocketCAN; use `hil demo` (virtual bus), or udp_multicast inside a "
                "network namespace (docs/buses.md)")
    elif iface == "socketcan":
        c = ch or "vcan0"
        hint = f"no CAN device {c}? a virtual one: {VCAN_SETUP.format(ch=c)}"
    elif iface in DRIVERS:
        hint = f"the {iface} driver/library is missing or no device is connected: needs {DRIVERS[iface]}"
    else:
        hint = f"check the {iface} interface's arguments in python-can's documentation"
    cause = "" if not iface else f"{type(exc).__name__}: {text}; "
    return f"cannot open CAN bus ({shown}): {cause}{hint}"


STANDARD_MASK, EXTENDED_MASK = 0x7FF, 0x1FFFFFFF


def accept_filters(frames: Iterable[tuple[int, bool]]) -> list[dict]:
    """python-can acceptance filters (``can_filters`` / ``set_filters``) that pass exactly these
    (arbitration ID, extended) frames: one exact-match filter per ID, sorted, duplicates once. SocketCAN
    puts them in the kernel (``CAN_RAW_FILTER``), interfaces with acceptance filters in the hardware,
    the rest filter in python-can's ``recv`` before anything is decoded."""
    return [{"can_id": i, "can_mask": EXTENDED_MASK if ext else STANDARD_MASK, "extended": ext}
            for i, ext in sorted(set((int(i), bool(e)) for i, e in frames))]


def describe_bus(bus: can.BusABC) -> str:
    """'<interface> <channel>' for messages (python-can's channel_info is 'unknown' for some)."""
    info = getattr(bus, "channel_info", "") or ""
    if info and info != "unknown":
        return info
    iface = type(bus).__module__.split(".")[-2] if "interfaces" in type(bus).__module__ else type(bus).__name__
    return f"{iface} {getattr(bus, 'channel', '') or ''}".strip()


def set_socketcan_rcvbuf(bus: can.BusABC, size_bytes: int = 4 * 1024 * 1024) -> bool:
    """Raise a socketcan socket's receive buffer (SO_RCVBUFFORCE, 33 on Linux) so bursts are not dropped."""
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
