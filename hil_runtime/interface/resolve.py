"""Load an interface map (YAML) against a DBC and resolve it into bindings, with start-up checks.

A map binds logical signals (``catalogue.py``) to messages and signals of one or more DBCs (``dbc:``
a name or a list: a car's production DBC, unmodified, plus add-ons for what the car lacks)::

    inputs:                       # frames the runtime receives
      WHEEL_SPEEDS:               # a DBC message
        timeout_s: 0.05           # optional; default the DBC's TimeoutFactor (else 5) x GenMsgCycleTime
        protection: {kind: e2e_profile5, counter: WS_Counter, crc: WS_CRC, data_id: 0x1234}
        signals:
          wheel_speed_fl: {signal: WS_FL, unit: km/h}      # unit: must match the DBC's unit string
          yaw_rate: {signal: YawRate, sign: -1}            # sign and offset: value = sign * (raw + offset)
          wheel_speed_fr: WS_FR                            # short form: unit from the DBC
          driver_torque: {signal: Pedal, table: [[0, 0], [100, 250]]}   # a monotone table (DBC value -> ours)
          yaw_rate: {signal: YawAbs, sign: {signal: YawSign, negative: 1}}  # sign + magnitude
          steering_wheel_angle: {signal: Angle, valid: {signal: AngleValidity, values: [1]}}
    outputs:                      # frames the runtime sends
      TORQUE_CMD: {cycle_s: 0.01, constants: {Mode_Req: 2}, signals: {torque_request: TrqReq}}
    lockstep: {tick: {message: SYNC_TICK, signals: {...}}, ack: {...}}   # default: dbc/hil_lockstep.dbc's pair

Every check names the map file and the key: unknown messages and signals (with the closest DBC
names), units that do not convert, signals mapped twice, protections whose CRC is not where the
profile puts it, output ranges the DBC cannot carry, inputs a controller needs but the map lacks.
Drivetrains: the catalogue's ``rear_drive`` entries (awd's rear motor) are optional; resolved for a vehicle that is
not awd (``drivetrain`` fwd or rwd) their bindings are left out, and a message that carries nothing else with
them (nothing is sent or expected); ``at:`` on them converts with the rear driveline's gear ratio.
Real signal conventions: a raw value whose VAL_ name says there is no value (``invalid_names``:
SNA, INVALID, INIT, ERROR, NOT_AVAILABLE) makes that frame invalid, as does a bound validity flag
(``valid:``) that is not set; ``switch:`` reads a two-state signal (a brake light switch).
"""
from __future__ import annotations

import importlib.util
import logging
import math
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import Any, Literal

from ..canio.codec import Codec
from ..canio.monitor import RxRule
from ..canio import oem_checksums
from ..canio.protection import CHECKSUM_KINDS, CRC_LAYOUT, KINDS, NONE, Protection, signal_bits
from ..canio.protocol import MessageSpec, Protocol
from ..config.loader import ConfigError, did_you_mean, from_dict, load_yaml
from ..paths import dbc_dir, resolve_config
from ..xcp import XcpConfig
from .catalogue import INPUTS, LOCKSTEP, OUTPUTS, Quantity
from .units import DIMENSIONS, dimension_of, factor, normalise

log = logging.getLogger("hil_runtime.interface")
DEFAULT_INTERFACE = "hil_vehicle"           # configs/interfaces/<name>.yaml: the map of dbc/hil_vehicle.dbc
DEFAULT_TIMEOUT_FACTOR = 5                  # receive timeout in cycles when neither map nor DBC gives one
LOCKSTEP_DBC = "hil_lockstep.dbc"           # the sync pair a map gets when it maps none (dbc/)
INVALID_NAMES = ("SNA", "INVALID", "INIT", "ERROR", "NOT_AVAILABLE")   # VAL_ names meaning "no value"


# ---------------------------------------------------------------------------- the file's schema
@dataclass(frozen=True)
class ProtectionMap:
    kind: str = "none"                      # one of canio.protection.KINDS (OEM kinds as opendbc names them)
    counter: str | None = None              # the DBC signal of the alive counter
    crc: str | None = None                  # the DBC signal of the CRC or checksum (not for none / counter)
    data_id: int | None = None              # profile / SecOC data ID; default the DBC attribute E2EDataID
    data_id_list: tuple[int, ...] | None = None   # e2e_profile2: the DataIDList, one data ID per counter value
    function: str | None = None             # kind python: module:callable, (frame_id, signal, data) -> checksum
    freshness: str | None = None            # secoc: the DBC signal of the truncated freshness value
    mac: str | None = None                  # secoc: the DBC signal of the truncated MAC

    def validate(self):
        if self.kind not in KINDS:
            by_function = {f: k for k, f in oem_checksums.OEM_KINDS.items()}     # opendbc's function names
            hint = f" (did you mean {by_function[self.kind]!r}?)" if self.kind in by_function else \
                did_you_mean(self.kind, KINDS)
            return ("kind", f"unknown protection kind {self.kind!r}{hint}; expected one of: {', '.join(KINDS)}")


@dataclass(frozen=True)
class SignSignal:
    signal: str                             # the DBC signal that carries the sign of a magnitude
    negative: float = 1                     # its value when the quantity is negative


@dataclass(frozen=True)
class ValidFlag:
    signal: str                             # a validity / quality signal of the same message
    values: tuple[float, ...] = (1,)        # its values that mean "valid"; any other makes the frame invalid


@dataclass(frozen=True)
class Switch:
    raw: float = 1                          # the DBC signal's value when the switch is on
    value: float = 100.0                    # [the runtime's unit] the value it then stands for (else 0)


@dataclass(frozen=True)
class SignalMap:
    signal: str                             # the DBC signal
    unit: str | None = None                 # the DBC signal's unit; default its DBC unit string (a different
    #                                         one overrides the DBC's, with a warning)
    sign: Literal[1, -1] | SignSignal = 1   # -1: the DBC's positive direction is the runtime's negative
    offset: float = 0.0                     # [the signal's unit] added to the raw value before conversion
    scale: float | None = None              # runtime value = scale * (raw + offset), instead of the unit's factor
    table: tuple[tuple[float, float], ...] | None = None   # [[DBC value, runtime value], ...], monotone
    switch: Switch | None = None            # a two-state signal: raw -> value, anything else 0
    valid: ValidFlag | None = None          # a validity flag in the same message
    invalid: tuple[float, ...] | None = None   # raw values meaning "no value" (default: from the VAL_ names)
    at: Literal["motor", "wheel"] | None = None   # the shaft the DBC value is taken at (default: the runtime's):
    #                                         torques and speeds convert through the vehicle's gear ratio

    def validate(self):
        given = [k for k in ("scale", "table", "switch") if getattr(self, k) is not None]
        if len(given) > 1:
            return (given[1], f"give one of scale, table and switch, not {' and '.join(given)}")
        if self.scale is not None and not (math.isfinite(self.scale) and self.scale != 0):
            return ("scale", f"expected a finite non-zero factor, got {self.scale}")
        if self.table is not None:
            xs, ys = [p[0] for p in self.table], [p[1] for p in self.table]
            if len(self.table) < 2 or not all(math.isfinite(v) for v in xs + ys):
                return ("table", "expected at least two finite [DBC value, runtime value] pairs")
            if any(b <= a for a, b in zip(xs, xs[1:])):
                return ("table", f"the DBC values must increase strictly, got {xs}")
            dy = [b - a for a, b in zip(ys, ys[1:])]
            if not (all(d > 0 for d in dy) or all(d < 0 for d in dy)):
                return ("table", f"the runtime values must be strictly monotone (invertible), got {ys}")


@dataclass(frozen=True)
class MessageMap:
    signals: dict = field(default_factory=dict)        # logical name -> SignalMap
    protection: ProtectionMap = field(default_factory=ProtectionMap)
    cycle_s: float | None = None            # outputs: send period; default GenMsgCycleTime
    timeout_s: float | None = None          # inputs: receive timeout; default timeout_factor x cycle
    timeout_factor: float | None = None     # default the DBC's TimeoutFactor, else DEFAULT_TIMEOUT_FACTOR
    constants: dict = field(default_factory=dict)      # DBC signal -> value for signals nobody maps
    event: bool = False                     # inputs: sent on events, no timeout (default: GenMsgSendType Event)


@dataclass(frozen=True)
class SyncMap(MessageMap):
    message: str = ""


@dataclass(frozen=True)
class LockstepMap:
    tick: SyncMap
    ack: SyncMap


def default_lockstep(protocol: Protocol) -> LockstepMap | None:
    """The sync pair of ``dbc/hil_lockstep.dbc`` when ``protocol`` holds it (its two messages, their signals in
    the order of the catalogue's LOCKSTEP entries), else None. Read from that DBC, so no name is written twice."""
    pair = Protocol.load(dbc_dir() / LOCKSTEP_DBC).messages
    if any(protocol.by_id.get(m.frame_id) is None or protocol.by_id[m.frame_id].name != m.name for m in pair):
        return None
    maps = {}
    for role, spec in zip(("tick", "ack"), sorted(pair, key=lambda m: m.frame_id)):
        maps[role] = SyncMap(message=spec.name, signals={logical: SignalMap(sig.name) for logical, sig
                                                           in zip(LOCKSTEP[role], spec.signals)})
    return LockstepMap(**maps)


@dataclass(frozen=True)
class InterfaceMap:
    dbc: str | tuple[str, ...] | None = None   # the DBC(s) this map is written for (paths, or names under dbc/)
    invalid_names: tuple[str, ...] = INVALID_NAMES   # VAL_ names (case-insensitive) that mean "no value"
    description: str = ""
    inputs: dict = field(default_factory=dict)         # DBC message -> MessageMap
    outputs: dict = field(default_factory=dict)
    lockstep: LockstepMap | None = None
    xcp: XcpConfig = field(default_factory=XcpConfig)  # the XCP slave's CAN IDs (served with `hil run --xcp`)


# ---------------------------------------------------------------------------- resolved
@dataclass(frozen=True)
class Binding:
    """One logical signal in one DBC signal: ``value = scale * (raw + offset)`` in the runtime's unit, or
    through a monotone ``table`` or a ``switch``; with ``sign_signal``, the sign comes from that signal."""
    logical: str
    message: str
    signal: str
    unit: str                               # the DBC side's unit
    scale: float
    offset: float
    lo: float | None                        # DBC range of the signal [its unit]
    hi: float | None
    table: tuple | None = None              # ((DBC values...), (runtime values...)), DBC values increasing
    switch: Switch | None = None
    sign_signal: str | None = None          # sign + magnitude: the sign's DBC signal ...
    sign_negative: float = 1.0              # ... and its value for a negative quantity
    valid_signal: str | None = None         # a validity flag of the message ...
    valid_values: tuple = ()                # ... and its values that mean valid
    invalid_values: tuple = ()              # DBC values (physical) that mean "no value" (VAL_ SNA, ...)

    @property
    def plain(self) -> bool:
        """``scale * (raw + offset)`` alone (the fast path)."""
        return self.table is None and self.switch is None and self.sign_signal is None

    def to_runtime(self, raw: float, values: dict | None = None) -> float:
        """The runtime value of the DBC value ``raw``; ``values``: the frame's other signals (for the sign)."""
        if self.table is not None:            # scale: the sign and the shaft (at:) the map folds in
            v = self.scale * _interp(raw + self.offset, *self.table)
        elif self.switch is not None:
            v = self.scale * (self.switch.value if raw == self.switch.raw else 0.0)
        else:
            v = self.scale * (raw + self.offset)
        if self.sign_signal is not None and values is not None and values.get(self.sign_signal) == self.sign_negative:
            v = -v
        return v

    def to_dbc(self, value: float) -> float:
        """The DBC value of a runtime ``value`` (the magnitude where the sign is a signal of its own)."""
        if self.sign_signal is not None:
            value = abs(value)
        if self.table is not None:
            xs, ys = self.table
            y = value / self.scale
            return (_interp(y, ys, xs) if ys[0] < ys[-1] else _interp(y, ys[::-1], xs[::-1])) - self.offset
        if self.switch is not None:
            on = value / self.scale * self.switch.value > 0.0          # the same sign as the "on" value
            return self.switch.raw if on else _other_flag(self.switch.raw)
        return value / self.scale - self.offset

    def encode_into(self, out: dict, value: float) -> None:
        """``out[signal]`` (and the sign signal) for a runtime ``value``."""
        out[self.signal] = self.to_dbc(value)
        if self.sign_signal is not None:
            out[self.sign_signal] = self.sign_negative if value < 0 else _other_flag(self.sign_negative)

    def runtime_range(self) -> tuple[float, float]:
        """The DBC range in the runtime's unit (lo <= hi)."""
        if self.table is not None:
            ends = (self.scale * min(self.table[1]), self.scale * max(self.table[1]))
            return (min(ends), max(ends))
        if self.switch is not None:
            on = self.scale * self.switch.value
            return (min(0.0, on), max(0.0, on))
        a, b = self.to_runtime(self.lo if self.lo is not None else -math.inf), \
            self.to_runtime(self.hi if self.hi is not None else math.inf)
        lo, hi = min(a, b), max(a, b)
        return (min(lo, -hi), max(hi, -lo)) if self.sign_signal is not None else (lo, hi)


def _other_flag(value: float) -> float:
    """The other state of a two-state signal: 0 for any non-zero value, 1 for 0."""
    return 0.0 if value != 0 else 1.0


def _interp(x: float, xs, ys) -> float:
    """Piecewise-linear ``ys(x)`` over increasing ``xs``, held at the ends."""
    if x <= xs[0]:
        return float(ys[0])
    for i in range(1, len(xs)):
        if x <= xs[i]:
            f = (x - xs[i - 1]) / (xs[i] - xs[i - 1])
            return float(ys[i - 1] + f * (ys[i] - ys[i - 1]))
    return float(ys[-1])


@dataclass(frozen=True)
class MessageBinding:
    name: str
    frame_id: int
    role: str                               # "input", "output", "tick" or "ack"
    cycle_s: float | None
    timeout_s: float | None
    protection: Protection
    bindings: tuple[Binding, ...]
    constants: dict
    spec: MessageSpec
    key: str = ""                           # where the map defines it, e.g. "outputs.TORQUE_CMD"

    @property
    def payload_signals(self) -> tuple:
        own = set(self.protection.own_signals)
        return tuple(s for s in self.spec.signals if s.name not in own)

    def rx_rule(self) -> RxRule:
        """How the receiving node checks this message (the monitor's rule)."""
        return RxRule(self.protection, self.cycle_s, self.timeout_s,
                      invalid=tuple((b.signal, frozenset(b.invalid_values)) for b in self.bindings if b.invalid_values),
                      validity=tuple((b.valid_signal, frozenset(b.valid_values)) for b in self.bindings
                                     if b.valid_signal))


class Interface:
    """A resolved map: bindings by logical name and by message, rules for both nodes' monitors."""

    def __init__(self, source: str, protocol: Protocol, messages: list[MessageBinding], spec: InterfaceMap,
                 warnings=(), rear_left_out: bool = False):
        self.source = source
        self.rear_left_out = rear_left_out  # the rear-motor bindings were left out (a vehicle that is not awd)
        self.protocol = protocol
        self.spec = spec
        self.messages = {m.name: m for m in messages}
        self.inputs = {b.logical: b for m in messages if m.role == "input" for b in m.bindings}
        self.outputs = {b.logical: b for m in messages if m.role == "output" for b in m.bindings}
        self.xcp = spec.xcp                 # XCP CAN IDs (enabled False: a command line turns it on)
        self.tick = next((m for m in messages if m.role == "tick"), None)
        self.ack = next((m for m in messages if m.role == "ack"), None)
        # per message, for encode_values (per frame): (logical, DBC signal, scale, offset, lo, hi, binding if
        # not plain) per binding
        self._encode_rows = {m.name: tuple((b.logical, b.signal, b.scale, b.offset, b.lo, b.hi,
                                            None if b.plain else b) for b in m.bindings) for m in messages}
        self.warnings = tuple(warnings)     # what was accepted with a caveat (unit overrides, non-strict DBCs)

    # -- which node sends what
    def sent_by_runtime(self) -> list[MessageBinding]:
        return [m for m in self.messages.values() if m.role in ("output", "ack")]

    def sent_by_vehicle(self) -> list[MessageBinding]:
        return [m for m in self.messages.values() if m.role in ("input", "tick")]

    def rx_rules(self, side: str) -> dict[str, RxRule]:
        """Monitor rules of the runtime's cyclic inputs (side "runtime") or of the vehicle's view of the
        runtime's outputs (side "vehicle"); the sync pair is handled by the lockstep code."""
        role = "input" if side == "runtime" else "output"
        return {m.name: m.rx_rule() for m in self.messages.values() if m.role == role}

    def codec(self, secoc_key: bytes | None = None) -> Codec:
        """The transmit codec; ``secoc_key``: the SecOC key of the secured messages (None: they cannot be sent)."""
        return Codec(self.protocol, {n: m.protection for n, m in self.messages.items()},
                     {n: m.constants for n, m in self.messages.items()}, secoc_key=secoc_key)

    def message_of(self, logical: str) -> str | None:
        b = self.inputs.get(logical) or self.outputs.get(logical)
        return b.message if b else None

    def encode_values(self, message: str, values: dict, saturate: bool = False) -> dict:
        """DBC signal values of ``message`` from logical ``values`` (runtime units); signals of the
        message without a value are left to the codec's constants. ``saturate`` clips to the DBC range
        (a sensor does); otherwise an out-of-range value is the codec's EncodeError."""
        out = {}
        rows = self._encode_rows.get(message)
        if rows is None:
            raise KeyError(message)
        for logical, signal, scale, offset, lo, hi, special in rows:
            if logical in values:
                if special is not None:
                    special.encode_into(out, values[logical])
                    raw = out[signal]
                else:
                    raw = values[logical] / scale - offset          # Binding.to_dbc
                if saturate and lo is not None and raw == raw:
                    raw = min(max(raw, lo), hi)
                out[signal] = raw
        return out

    def check_needs(self, needed, who: str) -> None:
        """ConfigError naming the map if a logical input ``who`` needs is not mapped."""
        missing = [n for n in needed if n not in self.inputs]
        if missing:
            raise ConfigError(self.source, "inputs", f"{who} needs {', '.join(missing)}, which the map does not bind "
                              f"(add {'them' if len(missing) > 1 else 'it'} under inputs: <message>: signals:)")

    def check_output_ranges(self, given: dict[str, tuple[float, float]]) -> None:
        """Each output's value range (fixed in the catalogue or ``given``) must fit its DBC signal."""
        for m in self.messages.values():
            if m.role not in ("output", "ack", "tick"):
                continue
            table = OUTPUTS if m.role == "output" else LOCKSTEP[m.role]
            for b in m.bindings:
                want = table[b.logical].range
                if want == "given":
                    want = given.get(b.logical)
                if not isinstance(want, tuple):
                    continue
                lo, hi = b.runtime_range()
                if want[0] < lo - 1e-6 * max(1.0, abs(lo)) or want[1] > hi + 1e-6 * max(1.0, abs(hi)):
                    raise ConfigError(self.source, f"{m.key}.signals.{b.logical}",
                                      f"{b.message}.{b.signal} carries [{lo:g}, {hi:g}] {table[b.logical].unit}, "
                                      f"but the runtime sends [{want[0]:g}, {want[1]:g}]")

    def limits(self, logical: str) -> tuple[float, float]:
        """An output's DBC range in the runtime's unit (for saturating values)."""
        b = self.outputs.get(logical)
        if b is None:
            for m in (self.tick, self.ack):
                b = next((x for x in (m.bindings if m else ()) if x.logical == logical), b)
        return b.runtime_range()

    def format(self) -> str:
        """The resolved table of ``hil interface check``."""
        rows = [f"interface {self.source} on {self.protocol.path}", ""]
        for m in self.messages.values():
            p = m.protection
            prot = ("alive counter only" if p.kind == "counter" else p.kind) + \
                (f" data_id {p.data_id}" if p.data_id is not None else "") + \
                (f", counter {p.counter_signal} (mod {p.counter_modulo})" if p.counter_signal else "") + \
                (f", crc {p.crc_signal}" if p.crc_signal else "") + \
                (f", freshness {p.freshness_signal} ({p.secoc_layout[1]} bit), MAC {p.mac_signal} "
                 f"({p.secoc_layout[2]} bit, AES-128-CMAC)" if p.kind == "secoc" else "")
            timing = (f"cycle {1e3 * m.cycle_s:.0f} ms" if m.cycle_s else "event") + \
                (f", timeout {1e3 * m.timeout_s:.0f} ms" if m.timeout_s and m.role == "input" else "")
            rows.append(f"{m.role:<6} 0x{m.frame_id:03X} {m.name:<26} {timing:<28} {prot}")
            table = INPUTS if m.role == "input" else OUTPUTS if m.role == "output" else LOCKSTEP[m.role]
            for b in m.bindings:
                conv = (f"table {list(zip(*b.table))}" if b.table else
                        f"switch: {b.switch.raw:g} -> {b.switch.value:g}, else 0" if b.switch else
                        f"x {b.scale:.6g}" + (f" after {b.offset:+g}" if b.offset else "")) + \
                    (f", sign from {b.sign_signal} ({b.sign_negative:g} = negative)" if b.sign_signal else "") + \
                    (f", valid if {b.valid_signal} in {list(b.valid_values)}" if b.valid_signal else "") + \
                    (f", no value at {[round(v, 9) for v in b.invalid_values]}" if b.invalid_values else "")
                arrow = "<-" if m.role in ("input", "tick") else "->"
                rows.append(f"         {b.logical:<24} {arrow} {b.signal:<22} [{b.unit or '-'}] {conv} = "
                            f"[{table[b.logical].unit or '-'}]")
            for sig, v in m.constants.items():
                rows.append(f"         {'(constant)':<24}    {sig:<22} = {v:g}")
        unmapped = [n for n in INPUTS if n not in self.inputs and not (self.rear_left_out and INPUTS[n].rear_drive)]
        sync = f"tick {self.tick.name}, ack {self.ack.name}" if self.tick else "not mapped (real time only)"
        rows += ["", f"inputs not mapped: {', '.join(unmapped) or 'none'}", f"lockstep: {sync}"]
        if self.rear_left_out:
            rows.append("rear-motor (awd) bindings: left out, the vehicle has one motor")
        rows += [f"warning: {w}" for w in self.warnings]
        return "\n".join(rows)


# ---------------------------------------------------------------------------- loading
def vehicle_interface(map_path: str | Path | None, dbc: str | Path | None, vehicle) -> Interface:
    """``load_interface`` with a vehicle's wheel radius, gear ratios (road speeds, other shafts) and drivetrain
    (not awd: the rear-motor bindings left out)."""
    rear = vehicle.rear_driveline.gear_ratio if vehicle.drivetrain == "awd" else None
    return load_interface(map_path, dbc, wheel_radius_m=vehicle.wheel.radius_m,
                          gear_ratio=vehicle.driveline.gear_ratio, rear_gear_ratio=rear, drivetrain=vehicle.drivetrain)


def load_interface(map_path: str | Path | None = None, dbc: str | Path | None = None,
                   wheel_radius_m: float | None = None, gear_ratio: float | None = None,
                   rear_gear_ratio: float | None = None, drivetrain: str | None = None) -> Interface:
    """Read and resolve an interface map (a path, or a name under configs/interfaces/) against ``dbc``
    (default: the map's ``dbc:`` key, relative to the map file or under dbc/). Resolved once per
    (map, DBC, radius, gear ratios, drivetrain): an Interface is read-only, each node makes its own codec and
    monitor. ``drivetrain`` fwd or rwd leaves the rear-motor bindings out; None (no vehicle) keeps the map whole."""
    path = resolve_config(map_path or DEFAULT_INTERFACE, "interfaces")
    dbc_key = str(Path(dbc).resolve()) if dbc else None
    return _load(str(path), dbc_key, wheel_radius_m, gear_ratio, rear_gear_ratio, drivetrain, path.stat().st_mtime_ns)


@lru_cache(maxsize=16)
def _load(path_s: str, dbc: str | None, wheel_radius_m: float | None, gear_ratio: float | None,
          rear_gear_ratio: float | None, drivetrain: str | None, _mtime: int) -> Interface:
    path = Path(path_s)
    source = path_s
    data = load_yaml(path)
    spec = from_dict(InterfaceMap, _normalise(data, source), source=source)
    files = dbc_paths(dbc, spec.dbc, path, source)
    if spec.lockstep is None:                  # the sync pair from the project's own small DBC
        files.append(dbc_dir() / LOCKSTEP_DBC)
    try:
        protocol = Protocol.load_many(files)
    except ValueError as exc:
        hint = " (map the lockstep pair onto other IDs with a lockstep: section)" \
            if spec.lockstep is None and LOCKSTEP_DBC in str(exc) else ""
        raise ConfigError(source, "dbc", f"{exc}{hint}") from None
    return resolve(spec, protocol, source, wheel_radius_m, gear_ratio, rear_gear_ratio, drivetrain)


def dbc_paths(cli: str | Path | None, in_map, map_path: Path, source: str) -> list[Path]:
    """The map's DBC files: ``--dbc`` (replaces the map's first, the car's own), else the ``dbc:`` key."""
    names = [in_map] if isinstance(in_map, str) else list(in_map or ())
    if cli:
        p = Path(cli)
        if not p.exists():
            raise ConfigError(str(p), "", "DBC file not found")
        return [p, *[_dbc_path(n, map_path, source, f"dbc[{i + 1}]") for i, n in enumerate(names[1:])]]
    if not names:
        raise ConfigError(source, "dbc", "the map names no DBC; give one with --dbc FILE or a dbc: key")
    return [_dbc_path(n, map_path, source, "dbc" if isinstance(in_map, str) else f"dbc[{i}]")
            for i, n in enumerate(names)]


def _dbc_path(name: str, map_path: Path, source: str, key: str) -> Path:
    """One DBC of a map: next to the map, under dbc/, as given, or ``opendbc:NAME`` from the opendbc package."""
    if name.startswith("opendbc:"):
        return opendbc_dbc(name.partition(":")[2], source, key)
    for p in (map_path.parent / name, dbc_dir() / name, Path(name)):
        if p.exists():
            return p
    raise ConfigError(source, key, f"{name}: not found next to the map or under {dbc_dir()}")


def opendbc_dbc(name: str, source: str = "", key: str = "dbc") -> Path:
    """A DBC file shipped in the opendbc package (``opendbc:tesla_model3_party.dbc``)."""
    spec = importlib.util.find_spec("opendbc")
    if spec is None or not spec.submodule_search_locations:
        raise ConfigError(source, key, f"opendbc:{name} needs the opendbc package: pip install 'hil_runtime[opendbc]'")
    p = Path(next(iter(spec.submodule_search_locations))) / "dbc" / name
    if not p.exists():
        raise ConfigError(source, key, f"opendbc:{name}: no such DBC in {p.parent}")
    return p


def _normalise(data: dict, source: str) -> dict:
    """Short forms to the schema's mappings: ``logical: SIGNAL`` means ``{signal: SIGNAL}``."""
    def signals(sig: Any, where: str) -> dict:
        if not isinstance(sig, dict):
            raise ConfigError(source, where, f"expected a mapping of logical name -> DBC signal, got {sig!r}")
        return {k: from_dict(SignalMap, {"signal": v} if isinstance(v, str) else v, source=source,
                             path=f"{where}.{k}") for k, v in sig.items()}

    out = dict(data)
    for side in ("inputs", "outputs"):
        msgs = data.get(side) or {}
        if not isinstance(msgs, dict):
            raise ConfigError(source, side, f"expected a mapping of DBC message -> its map, got {msgs!r}")
        out[side] = {name: from_dict(MessageMap, {**(m or {}), "signals": signals((m or {}).get("signals", {}),
                                                                                   f"{side}.{name}.signals")},
                                     source=source, path=f"{side}.{name}") for name, m in msgs.items()}
    if isinstance(data.get("lockstep"), dict):
        ls = dict(data["lockstep"])
        for role in ("tick", "ack"):
            if isinstance(ls.get(role), dict):
                ls[role] = {**ls[role], "signals": signals(ls[role].get("signals", {}), f"lockstep.{role}.signals")}
        out["lockstep"] = ls
    return out


def resolve(spec: InterfaceMap, protocol: Protocol, source: str, wheel_radius_m: float | None = None,
            gear_ratio: float | None = None, rear_gear_ratio: float | None = None,
            drivetrain: str | None = None) -> Interface:
    ctx = _MapContext(protocol, source, (wheel_radius_m, gear_ratio, rear_gear_ratio), warnings=[*protocol.warnings],
                      drop_rear=drivetrain in ("fwd", "rwd"))
    messages = []
    for role, side in (("input", "inputs"), ("output", "outputs")):
        names = spec.invalid_names if role == "input" else ()       # "no value" names: inputs only
        for name, mm in getattr(spec, side).items():
            m = _message(name, mm, role, f"{side}.{name}", INPUTS if role == "input" else OUTPUTS,
                         replace(ctx, invalid_names=names))
            if m is not None:
                messages.append(m)
    lockstep = spec.lockstep or default_lockstep(protocol)
    if lockstep is not None:
        for role in ("tick", "ack"):
            sm = getattr(lockstep, role)
            messages.append(_message(sm.message, sm, role, f"lockstep.{role}", LOCKSTEP[role],
                                     replace(ctx, invalid_names=())))
    _check_xcp(spec.xcp, protocol, source)
    for w in ctx.warnings:
        log.warning("%s", w)
    return Interface(source, protocol, messages, spec, ctx.warnings, rear_left_out=ctx.drop_rear)


@dataclass(frozen=True)
class _MapContext:
    """What resolving one message needs beyond its own map: the DBCs, the map file, the vehicle's wheel radius
    and gear ratios, what is mapped already, the warnings so far, the "no value" names and whether the rear-motor
    bindings are left out (a vehicle that is not awd)."""
    protocol: Protocol
    source: str
    vehicle: tuple                                     # (wheel radius [m], gear ratio, awd's rear gear ratio) or Nones
    seen: dict = field(default_factory=dict)           # shared by all messages: a message or logical mapped once
    warnings: list = field(default_factory=list)       # shared
    invalid_names: tuple = INVALID_NAMES
    drop_rear: bool = False


def _check_xcp(xcp: XcpConfig, protocol: Protocol, source: str) -> None:
    """The XCP IDs are 11-bit, differ, and are no message of the DBC."""
    if xcp.enabled:
        raise ConfigError(source, "xcp.enabled", "not a map key: XCP is served with `hil run --xcp`")
    if not xcp.protected:
        raise ConfigError(source, "xcp.protected", "not a map key: `hil run --xcp-unprotected` turns seed & key off")
    for key in ("request_id", "response_id"):
        i = getattr(xcp, key)
        if not 0 <= i <= 0x7FF:
            raise ConfigError(source, f"xcp.{key}", f"0x{i:X}: expected an 11-bit CAN ID (0 .. 0x7FF)")
        if i in protocol.by_id:
            raise ConfigError(source, f"xcp.{key}", f"0x{i:X} is message {protocol.by_id[i].name} of "
                                                    f"{protocol.path}: choose another ID")
    if xcp.request_id == xcp.response_id:
        raise ConfigError(source, "xcp.response_id", "must differ from xcp.request_id")


def _message(name: str, mm: MessageMap, role: str, key: str, catalogue: dict[str, Quantity],
             ctx: _MapContext) -> MessageBinding | None:
    """The resolved message; None when it carries only rear-motor bindings and ``ctx`` leaves those out."""
    protocol, seen = ctx.protocol, ctx.seen

    def bad(sub: str, text: str):
        return ConfigError(ctx.source, f"{key}.{sub}" if sub else key, text)

    def warn(sub: str, text: str):
        ctx.warnings.append(f"{ctx.source}: {key}.{sub}: {text}")

    if name not in protocol.by_name:
        raise bad("", f"no message {name!r} in {protocol.path}{did_you_mean(name, protocol.by_name)}")
    if name in seen:
        raise bad("", f"message {name} is already mapped at {seen[name]}")
    seen[name] = key
    spec = protocol[name]
    signals = {s.name: s for s in spec.signals}
    cantools_signals = {s.name: s for s in spec.message.signals}
    protection = _protection(mm.protection, spec, cantools_signals, lambda sub, t: bad(f"protection.{sub}", t))
    used = {s: "protection" for s in protection.own_signals}
    bindings, dropped = [], []
    for logical, sm in mm.signals.items():
        where = f"signals.{logical}"
        if logical not in catalogue:
            raise bad(where, f"unknown logical signal{did_you_mean(logical, catalogue)}; "
                      f"expected one of: {', '.join(catalogue)}")
        if sm.signal not in signals:
            raise bad(f"{where}.signal", f"no signal {sm.signal!r} in message {name} of {protocol.path}"
                      f"{did_you_mean(sm.signal, signals)}")
        if sm.signal in used:
            raise bad(f"{where}.signal", f"{name}.{sm.signal} is already used by {used[sm.signal]}")
        if (role, logical) in seen:
            raise bad(where, f"{logical} is already mapped at {seen[role, logical]}")
        used[sm.signal], seen[role, logical] = logical, f"{key}.{where}"
        for sub, extra in (("sign.signal", sm.sign.signal if isinstance(sm.sign, SignSignal) else None),
                           ("valid.signal", sm.valid.signal if sm.valid is not None else None)):
            if extra is None:
                continue
            if extra not in signals:
                raise bad(f"{where}.{sub}", f"no signal {extra!r} in message {name}{did_you_mean(extra, signals)}")
            flag = signals[extra]
            wanted = list(sm.valid.values) if sub == "valid.signal" else [sm.sign.negative]
            out = [v for v in wanted if flag.minimum is not None and not flag.minimum <= v <= flag.maximum]
            if out:
                flag_key = "valid.values" if sub == "valid.signal" else "sign.negative"
                raise bad(f"{where}.{flag_key}", f"{out[0]:g} is outside {name}.{extra}'s DBC range "
                                            f"[{flag.minimum:g}, {flag.maximum:g}]")
            claim = "a validity flag" if sub == "valid.signal" else f"the sign of {logical}"
            if extra in used and not (claim == "a validity flag" == used[extra]):   # one flag may serve several
                raise bad(f"{where}.{sub}", f"{name}.{extra} is already used by {used[extra]}")
            used[extra] = claim
        if ctx.drop_rear and catalogue[logical].rear_drive:
            dropped.append(sm.signal)       # checked above, left out: its signal gets a neutral value
            continue
        bindings.append(_binding(name, logical, sm, signals[sm.signal], catalogue[logical], ctx,
                                 lambda sub, t, w=where: bad(f"{w}.{sub}", t),
                                 lambda sub, t, w=where: warn(f"{w}.{sub}", t)))
    if dropped and not bindings:
        return None
    for sig in dropped:
        del used[sig]
    for sig, value in mm.constants.items():
        if sig not in signals:
            raise bad(f"constants.{sig}", f"no signal {sig!r} in message {name}{did_you_mean(sig, signals)}")
        if sig in used:
            raise bad(f"constants.{sig}", f"{name}.{sig} is already used by {used[sig]}")
        s = signals[sig]
        if not isinstance(value, (int, float)) or not math.isfinite(value) or \
                (s.minimum is not None and not s.minimum - 1e-9 <= value <= s.maximum + 1e-9):
            raise bad(f"constants.{sig}", f"expected a number in the DBC range [{s.minimum:g}, {s.maximum:g}], "
                      f"got {value!r}")
    cycle = mm.cycle_s if mm.cycle_s is not None else spec.cycle_time_s
    timeout = None
    if role in ("input", "output"):
        tf = mm.timeout_factor or spec.timeout_factor or DEFAULT_TIMEOUT_FACTOR
        timeout = mm.timeout_s if mm.timeout_s is not None else tf * cycle if cycle else None
    if cycle is not None and cycle <= 0:
        raise bad("cycle_s", f"expected > 0 s, got {cycle}")
    if role == "output" and not cycle:
        raise bad("cycle_s", f"{name} has no GenMsgCycleTime in {protocol.path}; give the send period")
    if role == "input" and not cycle and mm.timeout_s is None and not mm.event and spec.send_type != "Event":
        raise bad("cycle_s", f"{name} has no GenMsgCycleTime in {protocol.path}: give cycle_s (its receive timeout "
                  "follows) or timeout_s, or event: true for a frame sent only on events")
    constants = dict(mm.constants)
    for b in bindings:                 # a sender sets a bound validity flag to its first "valid" value
        if b.valid_signal is not None:
            constants[b.valid_signal] = b.valid_values[0]
    free = [s for s in signals if s not in used and s not in constants]
    if free:   # every signal of a frame the runtime (or the simulated vehicle) sends must have a value
        constants.update({s: _neutral(signals[s]) for s in free})
    return MessageBinding(name, spec.frame_id, role, cycle, timeout, protection, tuple(bindings), constants, spec,
                          key)


def _binding(message: str, logical: str, sm: SignalMap, s, q: Quantity, ctx: _MapContext, bad, warn) -> Binding:
    """One logical signal on one DBC signal: the unit checked against the DBC's, its factor, sign, shaft,
    table or switch, validity flag and the raw values that mean "no value"."""
    dbc = ctx.protocol.by_name[message].source or ctx.protocol.path
    dbc_unit = normalise(s.unit)
    unit = dbc_unit if sm.unit is None else normalise(sm.unit)
    if sm.unit is not None and dbc_unit and unit != dbc_unit:
        warn("unit", f"the map's unit {sm.unit!r} overrides {s.unit!r}, which {dbc} gives {message}.{sm.signal}")
    radius, ratio, rear_ratio = ctx.vehicle
    if q.rear_drive:
        ratio = rear_ratio                  # awd's rear motor: its own gear
    sign = sm.sign if isinstance(sm.sign, int) else 1
    if sm.scale is not None or sm.table is not None or sm.switch is not None:
        scale = (sm.scale if sm.scale is not None else 1.0) * sign      # the map states the conversion itself
    else:
        try:
            scale = factor(unit, q.unit, wheel_radius_m=radius) * sign
        except ValueError as exc:
            hint = " (a road speed needs the vehicle's wheel radius)" if dimension_of(unit) == "speed" and \
                dimension_of(q.unit) == "angular_speed" and not radius else ""
            raise bad("unit", f"{message}.{sm.signal} [{unit or 'no unit'}] -> {logical} [{q.unit or 'no unit'}]: "
                      f"{exc}{hint}; or give the conversion with scale: or table:") from None
    if sm.at is not None and sm.at != q.shaft:
        if q.shaft is None:
            raise bad("at", f"{logical} is not a speed or torque of a shaft; leave at: out")
        if not ratio:
            raise bad("at", "converting between motor and wheel needs the vehicle's "
                      f"{'rear driveline' if q.rear_drive else 'gear'} ratio")
        # speeds: motor = i_g x wheel; torques: motor = wheel / i_g (no losses)
        per = ratio if dimension_of(q.unit) == "angular_speed" else 1.0 / ratio
        scale *= per if q.shaft == "motor" else 1.0 / per
    if sm.switch is not None and s.minimum is not None and not s.minimum <= sm.switch.raw <= s.maximum:
        raise bad("switch.raw", f"raw {sm.switch.raw:g} is outside {message}.{sm.signal}'s DBC range "
                            f"[{s.minimum:g}, {s.maximum:g}]")
    table = None
    if sm.table is not None:
        table = (tuple(float(p[0]) for p in sm.table), tuple(float(p[1]) for p in sm.table))
        if s.minimum is not None and (s.minimum < table[0][0] - 1e-9 or s.maximum > table[0][-1] + 1e-9):
            warn("table", f"covers {table[0][0]:g}..{table[0][-1]:g} of {message}.{sm.signal}'s DBC range "
                          f"[{s.minimum:g}, {s.maximum:g}]: values beyond are held at the ends")
    sign_signal = sm.sign if isinstance(sm.sign, SignSignal) else None
    return Binding(logical, message, sm.signal, unit, scale, float(sm.offset), s.minimum, s.maximum, table=table,
                   switch=sm.switch, sign_signal=sign_signal.signal if sign_signal else None,
                   sign_negative=float(sign_signal.negative) if sign_signal else 1.0,
                   valid_signal=sm.valid.signal if sm.valid else None,
                   valid_values=tuple(float(v) for v in sm.valid.values) if sm.valid else (),
                   invalid_values=_invalid_values(s, sm.invalid, ctx.invalid_names))


def _invalid_values(s, given, names) -> tuple:
    """The physical DBC values of signal ``s`` that mean "no value": ``given`` raw values, else those
    whose VAL_ name is one of ``names`` (case-insensitive; also as a prefix or suffix: DI_GEAR_SNA)."""
    if given is not None:
        raws = list(given)
    else:
        upper = tuple(n.upper() for n in names)
        raws = [raw for raw, name in (s.choices or {}).items()
                if any(str(name).upper() == n or str(name).upper().endswith("_" + n) or
                       str(name).upper().startswith(n + "_") for n in upper)]
    return tuple(float(raw) * s.scale + s.offset for raw in raws)


def _neutral(s) -> float:
    """0 if the DBC range holds it, else the range's lower end (an unmapped, unconstrained signal)."""
    if s.minimum is None or s.minimum <= 0 <= s.maximum:
        return 0
    return s.minimum


def _msb_position(s) -> int:
    """Bit index from the frame's first bit (MSB-first) of a big-endian signal's most significant bit."""
    return 8 * (s.start // 8) + (7 - s.start % 8)


def _secoc_protection(pm: ProtectionMap, spec: MessageSpec, signals: dict, bad) -> Protection:
    """SecOC as cantools lays it out: the payload bytes, then the freshness value, then the MAC to
    the frame's end, both big-endian (MSB first)."""
    if pm.counter or pm.crc:
        raise bad("kind", "secoc carries a freshness value and a MAC, not counter / crc; give freshness and mac")
    for key, name in (("freshness", pm.freshness), ("mac", pm.mac)):
        if name not in signals:
            what = "truncated freshness value" if key == "freshness" else "truncated MAC"
            raise bad(key, f"secoc needs the DBC signal of the {what}; {name!r} is not in {spec.name}"
                      f"{did_you_mean(name or '', signals)}")
    fr, mac = signals[pm.freshness], signals[pm.mac]
    if fr.byte_order != "big_endian" or mac.byte_order != "big_endian":
        raise bad("freshness", f"{spec.name}: SecOC freshness and MAC are big-endian (Motorola) signals "
                  "in cantools' layout")
    pos = _msb_position(fr)
    if pos % 8 or _msb_position(mac) != pos + fr.length or pos + fr.length + mac.length != 8 * spec.length:
        raise bad("mac", f"{spec.name}: expected the payload bytes, then {pm.freshness}, then {pm.mac} up to the "
                  f"frame's end (byte {spec.length}), as cantools' SecOC writes them")
    data_id = pm.data_id if pm.data_id is not None else spec.e2e_data_id
    if data_id is None or not 0 <= data_id <= 65535:
        raise bad("data_id", f"secoc needs a data ID 0..65535 (here or as the DBC attribute E2EDataID), got {data_id}")
    return Protection("secoc", data_id=data_id, frame_bytes=spec.length, freshness_signal=pm.freshness,
                      mac_signal=pm.mac, secoc_layout=(pos // 8, fr.length, mac.length))


def _protection(pm: ProtectionMap, spec: MessageSpec, signals: dict, bad) -> Protection:
    if pm.kind == "secoc":
        return _secoc_protection(pm, spec, signals, bad)
    if pm.freshness or pm.mac:
        raise bad("kind", "freshness / mac belong to kind secoc")
    if pm.function and pm.kind != "python":
        raise bad("function", "function: belongs to kind python")
    if pm.data_id_list is not None and pm.kind != "e2e_profile2":
        raise bad("data_id_list", "a DataIDList belongs to kind e2e_profile2")
    if pm.kind == "none":
        if pm.counter or pm.crc:
            raise bad("kind", "counter/crc given but kind is none; use counter, e2e_profile2 or e2e_profile5")
        return NONE
    if pm.kind in CHECKSUM_KINDS:
        return _checksum_protection(pm, spec, signals, bad)
    if not pm.counter:
        raise bad("counter", f"{pm.kind} needs the DBC signal of the alive counter")
    counter, modulo = _counter(pm, spec, signals, bad)
    crc_name, data_id, id_list = None, None, None
    if pm.kind in CRC_LAYOUT:
        if pm.crc not in signals:
            raise bad("crc", f"{pm.kind} needs the CRC signal; {pm.crc!r} is not in {spec.name}"
                      f"{did_you_mean(pm.crc or '', signals)}")
        crc = signals[pm.crc]
        start, length = CRC_LAYOUT[pm.kind]
        if (crc.start, crc.length, crc.byte_order) != (start, length, "little_endian"):
            raise bad("crc", f"{spec.name}.{pm.crc} is {crc.length} bit at start bit {crc.start} ({crc.byte_order}); "
                      f"{pm.kind} (cantools) puts the CRC in {length} bit at start bit {start}, Intel")
        if pm.kind == "e2e_profile2" and pm.counter and (counter.start, counter.length) != (8, 4):
            raise bad("counter", f"profile 2 puts the counter in the low nibble of byte 1 (start bit 8, 4 bit); "
                      f"{spec.name}.{pm.counter} starts at bit {counter.start} with {counter.length} bit")
        crc_name = pm.crc
        limit = 255 if pm.kind == "e2e_profile2" else 65535
        if pm.data_id_list is not None:
            id_list = tuple(int(i) for i in pm.data_id_list)
            if len(id_list) not in (1, 16) or not all(0 <= i <= 255 for i in id_list):
                raise bad("data_id_list", f"expected 1 or 16 data IDs 0..255 (one per counter value), got "
                                          f"{len(id_list)}: {list(id_list)}")
            if pm.data_id is not None:
                raise bad("data_id", "give data_id or data_id_list, not both")
            data_id = id_list[0]
        else:
            data_id = pm.data_id if pm.data_id is not None else spec.e2e_data_id
        if data_id is None or not 0 <= data_id <= limit:
            raise bad("data_id", f"{pm.kind} needs a data ID 0..{limit} (here, as a data_id_list, or as the DBC "
                      f"attribute E2EDataID), got {data_id}")
        if spec.length < (2 if pm.kind == "e2e_profile2" else 4):
            raise bad("kind", f"{spec.name} has {spec.length} bytes: too short for {pm.kind}")
    elif pm.crc:
        raise bad("crc", "kind counter has no CRC; use e2e_profile2, e2e_profile5 or an OEM checksum kind")
    return Protection(pm.kind, pm.counter, crc_name, data_id, modulo, signal_bits(counter, spec.length), spec.length,
                      data_id_list=id_list)


def _counter(pm: ProtectionMap, spec: MessageSpec, signals: dict, bad):
    """(the counter's cantools signal, its modulo)."""
    if pm.counter not in signals:
        raise bad("counter", f"no signal {pm.counter!r} in message {spec.name}{did_you_mean(pm.counter, signals)}")
    counter = signals[pm.counter]
    modulo = 1 << counter.length
    if counter.maximum is not None and 0 < counter.maximum + 1 < modulo:
        modulo = int(counter.maximum) + 1
    return counter, modulo


def _checksum_protection(pm: ProtectionMap, spec: MessageSpec, signals: dict, bad) -> Protection:
    """An OEM checksum (opendbc's function) or a user's (kind python) at the DBC's checksum signal, and
    the alive counter if the message has one."""
    if pm.crc not in signals:
        raise bad("crc", f"{pm.kind} needs the DBC signal of the checksum; {pm.crc!r} is not in {spec.name}"
                  f"{did_you_mean(pm.crc or '', signals)}")
    if pm.data_id is not None:
        raise bad("data_id", f"{pm.kind} has no data ID (the algorithm is opendbc's, per frame ID)")
    try:
        if pm.kind == "python":
            if not pm.function:
                raise bad("function", "kind python needs function: module:callable, called as "
                                      "(frame_id, signal, data) -> checksum")
            fn = oem_checksums.user_function(pm.function)
        else:
            fn = oem_checksums.function(pm.kind)
    except (ValueError, ImportError) as exc:
        raise bad("function" if pm.kind == "python" else "kind", str(exc)) from None
    counter, modulo = _counter(pm, spec, signals, bad) if pm.counter else (None, 16)
    crc = signals[pm.crc]
    prot = Protection(pm.kind, pm.counter, pm.crc, None, modulo,
                      signal_bits(counter, spec.length) if counter is not None else None, spec.length,
                      frame_id=spec.frame_id, checksum=fn, checksum_sig=oem_checksums.opendbc_signal(crc),
                      checksum_bits=signal_bits(crc, spec.length))
    probe = bytearray(spec.length)           # a frame it seals must verify: the checksum sits where the algorithm
    for i in range(spec.length):             # skips it (an algorithm skips one fixed byte or nibble)
        probe[i] = (37 * i + 11) & 0xFF
    prot.seal(probe, 1 if counter is not None else None)
    if not prot.crc_checker()(probe):
        raise bad("crc", f"{pm.kind} cannot verify {spec.name} with its checksum in {pm.crc} ({crc.length} bit at "
                         f"start bit {crc.start}, {crc.byte_order}): the algorithm expects it elsewhere; is the kind "
                         "right for this car?")
    return prot


__all__ = ["InterfaceMap", "Binding", "MessageBinding", "Interface", "load_interface", "vehicle_interface", "resolve",
           "DEFAULT_INTERFACE", "DIMENSIONS"]
