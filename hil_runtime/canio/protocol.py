"""The CAN protocol as a DBC describes it: messages, signals, cycle times, attributes, bus load.

Cycle times come from ``GenMsgCycleTime``, the send type from ``GenMsgSendType`` (default
Cyclic), an AUTOSAR E2E data ID from the optional attribute ``E2EDataID`` (-1 or absent: none)
and the receive-timeout multiple from the optional ``TimeoutFactor``. Which signals carry what,
and how each message is protected, is the interface map's business (``hil_runtime.interface``).

``Protocol.load_many`` joins several DBC files into one protocol (each message's attributes read
with its own file's definitions; an ID two files define alike is kept once). A file that fails
cantools' strict check (overlapping signals, a signal past the frame end) loads non-strict with
one line per problem in ``Protocol.warnings``.
"""
from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import cantools

from ..paths import DEFAULT_DBC, dbc_dir

BITRATE_BPS = 500_000
_log = logging.getLogger("hil_runtime.canio.protocol")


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
    source: str = ""                # the DBC file the message came from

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


def _message_specs(db: cantools.database.Database, source: str) -> list[MessageSpec]:
    """The messages of one DBC file, attributes read with that file's definitions."""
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
            message=m, source=source))
    return specs


class Protocol:
    """All messages of one or several DBC files, by name and by frame ID.

    ``paths`` are the files; ``path`` is the one file, or the files joined with " + " (for messages).
    ``db`` is the (first) file's cantools database: look messages up with ``by_id``/``by_name``.
    ``warnings`` has one line per layout problem of a file that loaded non-strict.
    """

    def __init__(self, db: cantools.database.Database, path: str = "<dbc>", warnings: Sequence[str] = ()):
        self._setup(db, (str(path),), _message_specs(db, str(path)), warnings)

    def _setup(self, db, paths: tuple[str, ...], specs: list[MessageSpec], warnings: Sequence[str]) -> None:
        self.db = db
        self.paths = paths
        self.path = " + ".join(paths)
        self.warnings: tuple[str, ...] = tuple(warnings)
        self.messages: tuple[MessageSpec, ...] = tuple(sorted(specs, key=lambda s: s.frame_id))
        self.by_name = {s.name: s for s in self.messages}
        self.by_id = {s.frame_id: s for s in self.messages}

    @classmethod
    def load(cls, path: str | Path | None = None) -> "Protocol":
        p = Path(path) if path else default_dbc_path()
        return _load_cached(str(p.resolve()))

    @classmethod
    def load_many(cls, paths: Sequence[str | Path]) -> "Protocol":
        """One Protocol of several DBC files (cached); one path is ``Protocol.load(path)``.

        ValueError when two files give one frame ID different layouts or one name to two IDs.
        """
        if isinstance(paths, (str, Path)):
            paths = [paths]
        key = tuple(dict.fromkeys(str(Path(p).resolve()) for p in paths))
        if not key:
            raise ValueError("Protocol.load_many: no DBC file given")
        return _load_cached(key[0]) if len(key) == 1 else _load_many_cached(key)

    @classmethod
    def merged(cls, parts: Sequence["Protocol"]) -> "Protocol":
        """One Protocol with the messages of ``parts`` in order (the first keeps a shared ID); ``db`` is the
        first part's."""
        if not parts:
            raise ValueError("Protocol.merged: no protocol given")
        if len(parts) == 1:
            return parts[0]
        merged = cls.__new__(cls)
        merged._setup(parts[0].db, tuple(p for part in parts for p in part.paths), _merge_specs(parts),
                      [w for part in parts for w in part.warnings])
        return merged

    def __getitem__(self, name: str) -> MessageSpec:
        try:
            return self.by_name[name]
        except KeyError:
            raise KeyError(f"{self.path}: no message named {name!r}") from None


def _merge_specs(parts: Sequence[Protocol]) -> list[MessageSpec]:
    """The messages of all parts, an ID defined alike twice kept once; ValueError on a clash."""
    by_id: dict[int, MessageSpec] = {}
    by_name: dict[str, MessageSpec] = {}
    for spec in (s for part in parts for s in part.messages):
        kept = by_id.get(spec.frame_id)
        if kept is not None:
            diff = _layout_difference(kept, spec)
            if diff:
                raise ValueError(f"0x{spec.frame_id:X}: {kept.name} in {kept.source} and {spec.name} in "
                                 f"{spec.source} differ ({diff}); a frame ID must mean one layout")
            continue
        clash = by_name.get(spec.name)
        if clash is not None:
            raise ValueError(f"{spec.name}: 0x{clash.frame_id:X} in {clash.source} and 0x{spec.frame_id:X} in "
                             f"{spec.source}; a message name must name one frame ID")
        by_id[spec.frame_id] = by_name[spec.name] = spec
    return list(by_id.values())


def _layout_difference(a: MessageSpec, b: MessageSpec) -> str | None:
    """The first difference of two frames' layouts (e.g. "length 8 vs 4"); None when they are the same."""
    ma, mb = a.message, b.message
    if ma.length != mb.length:
        return f"length {ma.length} vs {mb.length}"
    if ma.is_extended_frame != mb.is_extended_frame:
        return " vs ".join("extended" if m.is_extended_frame else "standard" for m in (ma, mb)) + " frame"
    sa, sb = _signal_layouts(ma), _signal_layouts(mb)
    if sa != sb:
        name = min(n for n in sa.keys() | sb.keys() if sa.get(n) != sb.get(n))
        return f"signal {name}: {sa.get(name, 'absent')} vs {sb.get(name, 'absent')}"
    if a.name != b.name:
        return f"name {a.name} vs {b.name}"
    return None


def _signal_layouts(m: cantools.database.Message) -> dict[str, str]:
    """Signal name -> its layout in DBC notation, ``start|length@order sign (scale,offset)``."""
    return {s.name: f"{s.start}|{s.length}@{1 if s.byte_order == 'little_endian' else 0}"
                    f"{'-' if s.is_signed else '+'} ({float(s.scale):g},{float(s.offset):g})" for s in m.signals}


def _occupied_bits(sig) -> set[int]:
    """The DBC bit positions (8 * byte + bit, bit 0 the byte's LSB) a cantools signal occupies.

    Intel signals count up from their LSB ``start``; a Motorola ``start`` is the MSB and the signal runs
    MSB-first in cantools' linear numbering (``start_bit()``: 8 * byte + 7 - bit).
    """
    if sig.byte_order == "little_endian":
        return set(range(sig.start, sig.start + sig.length))
    msb = 8 * (sig.start // 8) + 7 - sig.start % 8
    return {8 * (n // 8) + 7 - n % 8 for n in range(msb, msb + sig.length)}


def _mux_conditions(sig, by_name: dict) -> dict[str, frozenset]:
    """Multiplexer signal name -> the IDs it must show for ``sig`` to be present (nested ones too)."""
    conditions: dict[str, frozenset] = {}
    while sig is not None and sig.multiplexer_ids and sig.multiplexer_signal not in conditions:
        conditions[sig.multiplexer_signal] = frozenset(sig.multiplexer_ids)
        sig = by_name.get(sig.multiplexer_signal)
    return conditions


def _exclusive(a: dict, b: dict) -> bool:
    """True when two multiplex conditions can never hold together (one multiplexer, disjoint IDs)."""
    return any(not a[k] & b[k] for k in a.keys() & b.keys())


def _ranges(bits) -> str:
    """Sorted bit positions as ranges: ``36-42, 48``."""
    out: list[list[int]] = []
    for b in sorted(bits):
        if out and b == out[-1][1] + 1:
            out[-1][1] = b
        else:
            out.append([b, b])
    return ", ".join(str(lo) if lo == hi else f"{lo}-{hi}" for lo, hi in out)


def _layout_problems(db: cantools.database.Database, path: str) -> list[tuple[str, bool, str]]:
    """(message, is_overlap, line) per signal past its frame's end and per overlapping signal pair
    (multiplexed signals that are never present together excepted): what cantools' strict load refuses."""
    problems = []
    for m in db.messages:
        where = f"{path}: {m.name} (0x{m.frame_id:X})"
        by_name = {s.name: s for s in m.signals}
        bits = {s.name: _occupied_bits(s) for s in m.signals}
        mux = {s.name: _mux_conditions(s, by_name) for s in m.signals}
        for s in m.signals:
            outside = {b for b in bits[s.name] if b >= 8 * m.length}
            if outside:
                problems.append((m.name, False, f"{where}: signal {s.name} does not fit in {m.length} bytes "
                                                f"(bits {_ranges(outside)})"))
        for i, a in enumerate(m.signals):
            for b in m.signals[i + 1:]:
                common = bits[a.name] & bits[b.name]
                if common and not _exclusive(mux[a.name], mux[b.name]):
                    problems.append((m.name, True, f"{where}: signals {a.name} and {b.name} overlap "
                                                   f"(bits {_ranges(common)})"))
    return problems


def _parse(path: str, strict: bool) -> cantools.database.Database:
    try:
        return cantools.database.load_file(path, strict=strict)
    except FileNotFoundError:
        raise
    except Exception as exc:  # cantools raises several parse error types
        raise ValueError(f"{path}: cannot load DBC: {exc}") from None


def _load_db(path: str) -> tuple[cantools.database.Database, tuple[str, ...]]:
    """One DBC file: strict; if only the strict check fails, non-strict with one warning per layout problem.

    strict=True adds nothing to the load but cantools' signal layout check, so a file that loads
    non-strict after a strict failure failed that check; one that fails both raises ValueError (path).
    """
    try:
        return _parse(path, strict=True), ()
    except ValueError as exc:
        strict_error = str(exc)
    db = _parse(path, strict=False)
    problems = _layout_problems(db, path)
    overlaps = sum(is_overlap for _, is_overlap, _ in problems)
    _log.warning("%s: loaded non-strict: %d overlapping signal pairs and %d signals past the frame end "
                 "in %d messages", path, overlaps, len(problems) - overlaps, len({m for m, _, _ in problems}))
    return db, tuple(line for _, _, line in problems) or (strict_error,)


@lru_cache(maxsize=8)
def _load_cached(path: str) -> Protocol:
    db, warnings = _load_db(path)
    try:
        return Protocol(db, path, warnings)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


@lru_cache(maxsize=8)
def _load_many_cached(paths: tuple[str, ...]) -> Protocol:
    return Protocol.merged([_load_cached(p) for p in paths])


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
