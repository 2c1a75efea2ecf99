"""The CAN protocol as a DBC describes it: messages, signals, cycle times, attributes, bus load.

Cycle times come from ``GenMsgCycleTime``, the send type from ``GenMsgSendType`` (default
Cyclic), an AUTOSAR E2E data ID from the optional attribute ``E2EDataID`` (-1 or absent: none)
and the receive-timeout multiple from the optional ``TimeoutFactor``. Which signals carry what,
and how each message is protected, is the interface map's business (``hil_runtime.interface``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import cantools

from ..paths import DEFAULT_DBC, dbc_dir

BITRATE_BPS = 500_000


def default_dbc_path() -> Path:
    """The repository's ``dbc/hil_vehicle.dbc`` (installed as ``hil_runtime/dbc``)."""
    p = dbc_dir() / DEFAULT_DBC
    if not p.exists():
        raise FileNotFoundError(f"{p}: the protocol DBC is missing")
    return p


@dataclass(frozen=True)
class SignalSpec:
    name: str
    unit: str
    minimum: float | None
    maximum: float | None
    scale: float
    offset: float
    is_signed: bool
    length: int
    choices: dict | None


@dataclass(frozen=True)
class MessageSpec:
    name: str
    frame_id: int
    length: int
    cycle_time_s: float | None      # None for event frames
    send_type: str                  # "Cyclic", "Event" or "LockstepOnly"
    e2e_data_id: int | None         # the DBC's E2EDataID attribute; None = absent or -1
    timeout_factor: int | None      # the DBC's TimeoutFactor attribute; None = absent
    senders: tuple[str, ...]
    receivers: tuple[str, ...]
    signals: tuple[SignalSpec, ...]
    message: cantools.database.Message

    def signal(self, name: str) -> SignalSpec | None:
        return next((s for s in self.signals if s.name == name), None)


def _attr(msg, name, definitions, default=None):
    attrs = msg.dbc.attributes if msg.dbc else {}
    if name in attrs:
        value = attrs[name].value
    elif name in definitions:
        value = definitions[name].default_value
    else:
        return default
    definition = definitions.get(name)
    if definition is not None and definition.type_name == "ENUM" and isinstance(value, int):
        value = definition.choices[value]
    return value


class Protocol:
    """All messages of one DBC, by name and by frame ID."""

    def __init__(self, db: cantools.database.Database, path: str = "<dbc>"):
        self.db = db
        self.path = str(path)
        defs = db.dbc.attribute_definitions if db.dbc else {}
        specs = []
        for m in db.messages:
            cycle = m.cycle_time
            data_id = int(_attr(m, "E2EDataID", defs, -1))
            factor = _attr(m, "TimeoutFactor", defs)
            specs.append(MessageSpec(
                name=m.name, frame_id=m.frame_id, length=m.length,
                cycle_time_s=(cycle / 1000.0) if cycle else None,
                send_type=str(_attr(m, "GenMsgSendType", defs, "Cyclic")),
                e2e_data_id=None if data_id < 0 else data_id,
                timeout_factor=None if factor is None else int(factor),
                senders=tuple(m.senders),
                receivers=tuple(sorted({r for s in m.signals for r in s.receivers})),
                signals=tuple(SignalSpec(s.name, s.unit or "", s.minimum, s.maximum, float(s.scale),
                                         float(s.offset), s.is_signed, s.length,
                                         dict(s.choices) if s.choices else None) for s in m.signals),
                message=m))
        self.messages: tuple[MessageSpec, ...] = tuple(sorted(specs, key=lambda s: s.frame_id))
        self.by_name = {s.name: s for s in self.messages}
        self.by_id = {s.frame_id: s for s in self.messages}

    @classmethod
    def load(cls, path: str | Path | None = None) -> "Protocol":
        p = Path(path) if path else default_dbc_path()
        return _load_cached(str(p.resolve()))

    def __getitem__(self, name: str) -> MessageSpec:
        try:
            return self.by_name[name]
        except KeyError:
            raise KeyError(f"{self.path}: no message named {name!r}") from None

    def sent_by(self, node: str) -> tuple[MessageSpec, ...]:
        return tuple(m for m in self.messages if node in m.senders)


@lru_cache(maxsize=8)
def _load_cached(path: str) -> Protocol:
    try:
        db = cantools.database.load_file(path, strict=True)
    except FileNotFoundError:
        raise
    except Exception as exc:  # cantools raises several parse error types
        raise ValueError(f"{path}: cannot load DBC: {exc}") from None
    try:
        return Protocol(db, path)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def frame_bits_worst_case(dlc: int, extended: bool = False) -> int:
    """Bits on the wire of a classic CAN data frame, worst-case bit stuffing (Davis et al. 2007).

    Standard ID: 8n + 47 + floor((34 + 8n - 1) / 4); extended: 8n + 67 + floor((54 + 8n - 1) / 4).
    Includes the 3-bit interframe space.
    """
    if extended:
        return 8 * dlc + 67 + (54 + 8 * dlc - 1) // 4
    return 8 * dlc + 47 + (34 + 8 * dlc - 1) // 4


def fd_frame_bits_worst_case(n_bytes: int, extended: bool = False) -> int:
    """Bits of a CAN FD data frame sent without bit-rate switch (all at the nominal rate), worst-case
    stuffing (ISO 11898-1:2015): header SOF..DLC (22 bits standard ID, 41 extended) and data stuffed
    dynamically (one bit per 4), the stuff count and CRC (17 bits up to 16 bytes, else 21) with one
    fixed stuff bit per 4, CRC delimiter, ACK, EOF and the 3-bit interframe space."""
    head = 41 if extended else 22
    dynamic = head + 8 * n_bytes
    crc = 4 + (17 if n_bytes <= 16 else 21)
    return dynamic + (dynamic - 1) // 4 + crc + -(-crc // 4) + 1 + 2 + 7 + 3


@dataclass(frozen=True)
class LoadLine:
    name: str
    frame_id: int
    cycle_time_s: float | None
    bits: int
    bits_per_s: float


def bus_load(protocol: Protocol, bitrate_bps: int = BITRATE_BPS,
             include_lockstep: bool = True) -> tuple[list[LoadLine], float]:
    """Per-message load and the total bus load as a fraction of ``bitrate_bps``.

    Event frames count zero (they are sporadic); lockstep sync frames count at their cycle
    time when ``include_lockstep`` (they are on the bus in lockstep runs only).
    """
    lines = []
    for m in protocol.messages:
        bits = (fd_frame_bits_worst_case if m.message.is_fd else frame_bits_worst_case)(
            m.length, m.message.is_extended_frame)
        cyclic = m.cycle_time_s and (m.send_type == "Cyclic" or (include_lockstep and m.send_type == "LockstepOnly"))
        rate = bits / m.cycle_time_s if cyclic else 0.0
        lines.append(LoadLine(m.name, m.frame_id, m.cycle_time_s, bits, rate))
    total = sum(line.bits_per_s for line in lines) / bitrate_bps
    return lines, total


def format_report(protocol: Protocol, bitrate_bps: int = BITRATE_BPS) -> str:
    """The `hil dbc` report: messages, IDs, senders, cycle times, signals and the bus load."""
    lines, total = bus_load(protocol, bitrate_bps)
    _, total_rt = bus_load(protocol, bitrate_bps, include_lockstep=False)
    load_by_name = {line.name: line for line in lines}
    fd = [m.name for m in protocol.messages if m.message.is_fd]
    out = [f"DBC {protocol.path}: {len(protocol.messages)} messages, classic CAN at {bitrate_bps / 1000:.0f} kbit/s"
           + (f" (CAN FD without bit-rate switch: {', '.join(fd)})" if fd else ""),
           ""]
    for m in protocol.messages:
        cyc = f"{m.cycle_time_s * 1000:.0f} ms" if m.cycle_time_s else "event"
        e2e = f"E2EDataID {m.e2e_data_id}" if m.e2e_data_id is not None else ""
        load = load_by_name[m.name]
        out.append(f"0x{m.frame_id:03X} {m.name:<24} {'/'.join(m.senders):<12} -> {','.join(m.receivers):<12} "
                   f"{cyc:>7} {m.send_type:<12} {e2e:<14} {load.bits:>3} bit "
                   f"{100 * load.bits_per_s / bitrate_bps:5.2f} %")
        for s in m.signals:
            rng = "" if s.minimum is None else f"[{_fmt(s.minimum)} .. {_fmt(s.maximum)}]"
            extra = f" {s.choices}" if s.choices else ""
            out.append(f"      {s.name:<24} {s.length:>2} bit x {_fmt(s.scale):<8} {s.unit:<6} {rng}{extra}")
    out += ["", f"Bus load (worst-case stuffing, cyclic frames at GenMsgCycleTime): {100 * total:.1f} % "
                f"in lockstep runs, {100 * total_rt:.1f} % in real-time runs (limit 35 %)"]
    return "\n".join(out)


def _fmt(x) -> str:
    if x is None:
        return "-"
    return f"{x:g}" if math.isfinite(x) else str(x)
