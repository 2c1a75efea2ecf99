"""Encode and decode frames by message name through cantools, with E2E protection on send.

The transmit side owns one alive counter per protected message and fills counter and CRC
itself. Values are checked before they go on the bus: non-finite or outside the DBC range
raises ``EncodeError`` naming message and signal (nothing out of range is ever sent).
Receive-side checking (counter, CRC, length, staleness) lives in ``monitor.py``.
"""
from __future__ import annotations

import math

import can

from .e2e import COUNTER_MODULO, protect
from .protocol import MessageSpec, Protocol


class EncodeError(ValueError):
    """A value cannot be encoded: names the message and the signal."""


class Codec:
    def __init__(self, protocol: Protocol):
        self.protocol = protocol
        self._counters = {m.name: 0 for m in protocol.messages if m.protected}
        # (name, minimum, maximum) per payload signal, precomputed for the hot path
        self._limits = {m.name: tuple((s.name, s.minimum, s.maximum) for s in m.payload_signals)
                        for m in protocol.messages}

    def check_values(self, spec: MessageSpec, values: dict) -> None:
        for name, lo, hi in self._limits[spec.name]:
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
        unknown = set(values) - {n for n, _, _ in self._limits[spec.name]}
        if unknown:
            raise EncodeError(f"{spec.name}.{sorted(unknown)[0]}: no such signal in {self.protocol.path}")

    def encode_payload(self, name: str, values: dict, counter: int | None = None) -> bytes:
        """8 data bytes of message ``name``; protected frames get counter and CRC."""
        spec = self.protocol[name]
        self.check_values(spec, values)
        if spec.protected:
            full = dict(values, CRC=0, Counter=0)
            data = bytearray(spec.message.encode(full, scaling=True, strict=False))
            if counter is None:
                counter = self._counters[name]
                self._counters[name] = (counter + 1) % COUNTER_MODULO
            return bytes(protect(data, spec.e2e_data_id, counter))
        return bytes(spec.message.encode(values, scaling=True, strict=False))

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
