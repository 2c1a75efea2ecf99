"""Encode and decode frames by message name through cantools, with counter and CRC on send.

The transmit side owns one alive counter per message that has one (its ``Protection``) and
fills counter and CRC itself. Values are checked before they go on the bus: non-finite or
outside the DBC range raises ``EncodeError`` naming message and signal (nothing out of range is
ever sent); signals not given take the message's constants. Receive-side checking (counter, CRC,
length, staleness) lives in ``monitor.py``.
"""
from __future__ import annotations

import math
from collections.abc import Mapping

import can

from .protection import NONE, Protection
from .protocol import MessageSpec, Protocol


class EncodeError(ValueError):
    """A value cannot be encoded: names the message and the signal."""


class Codec:
    """``protections``: message name -> Protection (others: none); ``constants``: message name ->
    {signal: value} for signals the caller does not set."""

    def __init__(self, protocol: Protocol, protections: Mapping[str, Protection] | None = None,
                 constants: Mapping[str, Mapping[str, float]] | None = None):
        self.protocol = protocol
        self.protections = dict(protections or {})
        self.constants = {k: dict(v) for k, v in (constants or {}).items()}
        self._counters = {name: 0 for name, p in self.protections.items() if p.has_counter}
        self._limits: dict[str, tuple] = {}

    def _payload_limits(self, spec: MessageSpec) -> tuple:
        lim = self._limits.get(spec.name)
        if lim is None:
            own = set(self.protections.get(spec.name, NONE).own_signals)
            lim = self._limits[spec.name] = tuple((s.name, s.minimum, s.maximum) for s in spec.signals
                                                  if s.name not in own)
        return lim

    def check_values(self, spec: MessageSpec, values: dict) -> None:
        limits = self._payload_limits(spec)
        for name, lo, hi in limits:
            if name not in values:
                raise EncodeError(f"{spec.name}.{name}: missing value")
            v = values[name]
            try:
                fv = float(v)
            except (TypeError, ValueError):
                raise EncodeError(f"{spec.name}.{name}: expected a number, got {v!r}") from None
            if not math.isfinite(fv):
                raise EncodeError(f"{spec.name}.{name}: non-finite value {v!r}")
            if (lo is not None and fv < lo - 1e-9) or (hi is not None and fv > hi + 1e-9):
                raise EncodeError(f"{spec.name}.{name}: {fv:g} outside the DBC range [{lo:g}, {hi:g}]")
        if len(values) != len(limits):
            unknown = set(values) - {n for n, _, _ in limits}
            if unknown:
                raise EncodeError(f"{spec.name}.{sorted(unknown)[0]}: no such signal in {self.protocol.path}")

    def encode_payload(self, name: str, values: dict, counter: int | None = None) -> bytes:
        """The data bytes of message ``name``; counter and CRC filled in by its protection."""
        spec = self.protocol[name]
        const = self.constants.get(name)
        if const:
            values = {**const, **values}
        self.check_values(spec, values)
        prot = self.protections.get(name, NONE)
        if prot.kind == "none":
            return bytes(spec.message.encode(values, scaling=True, strict=False))
        full = dict(values)
        for s in prot.own_signals:
            full[s] = 0
        data = bytearray(spec.message.encode(full, scaling=True, strict=False))
        if prot.has_counter and counter is None:
            counter = self._counters[name]
            self._counters[name] = (counter + 1) % prot.counter_modulo
        return bytes(prot.seal(data, counter))

    def encode(self, name: str, values: dict, timestamp: float = 0.0, counter: int | None = None) -> can.Message:
        """A python-can Message ready to send."""
        spec = self.protocol[name]
        data = self.encode_payload(name, values, counter)
        return can.Message(arbitration_id=spec.frame_id, is_extended_id=spec.message.is_extended_frame,
                           data=data, dlc=spec.length, timestamp=timestamp, is_fd=False)

    def decode(self, msg: can.Message) -> tuple[str, dict]:
        """Unchecked decode (for logs and tools): (message name, physical values)."""
        spec = self.protocol.by_id[msg.arbitration_id]
        return spec.name, spec.message.decode(bytes(msg.data), decode_choices=False, scaling=True)
