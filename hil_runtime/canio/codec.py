"""Encode and decode frames by message name through cantools, with counter and CRC on send.

The transmit side owns one alive counter per message that has one (its ``Protection``) and
fills counter and CRC itself. Values are checked before they go on the bus: non-finite or
outside the DBC range raises ``EncodeError`` naming message and signal (nothing out of range is
ever sent); signals not given take the message's constants. Receive-side checking (counter, CRC,
length, staleness) lives in ``monitor.py``.
"""
from __future__ import annotations

import math
import sys
from collections.abc import Mapping

import can

from .protection import NONE, Protection
from .protocol import MessageSpec, Protocol
from .secoc import KEY_ENV, KEY_FILE_ENV, SecOCSender, attach_properties


class EncodeError(ValueError):
    """A value cannot be encoded: names the message and the signal."""


class Codec:
    """``protections``: message name -> Protection (others: none); ``constants``: message name ->
    {signal: value} for signals the caller does not set."""

    def __init__(self, protocol: Protocol, protections: Mapping[str, Protection] | None = None,
                 constants: Mapping[str, Mapping[str, float]] | None = None, secoc_key: bytes | None = None):
        self.protocol = protocol
        self.secoc_key = secoc_key
        self._secoc: dict[str, object] = {}            # message name -> SecOCSender (built on first send)
        self.protections = dict(protections or {})
        self.constants = {k: dict(v) for k, v in (constants or {}).items()}
        self._counters = {name: 0 for name, p in self.protections.items() if p.has_counter}
        self._limits: dict[str, tuple] = {}
        self._entries: dict[str, tuple] = {}

    def _payload_limits(self, spec: MessageSpec) -> tuple:
        lim = self._limits.get(spec.name)
        if lim is None:
            own = set(self.protections.get(spec.name, NONE).own_signals)
            lim = self._limits[spec.name] = tuple((s.name, s.minimum, s.maximum) for s in spec.signals
                                                  if s.name not in own)
        return lim

    def _entry(self, name: str) -> tuple:
        """Per message, built on first use: (spec, constants or None, protection, payload limits,
        cantools encode, frame ID, extended ID, the limits' accept bounds for ``_check``, CAN FD)."""
        e = self._entries.get(name)
        if e is None:
            spec = self.protocol[name]
            limits = self._payload_limits(spec)
            e = self._entries[name] = (spec, self.constants.get(name) or None, self.protections.get(name, NONE),
                                       limits, spec.message.encode, spec.frame_id,
                                       spec.message.is_extended_frame, _fast_limits(limits), spec.message.is_fd)
        return e

    def encode_payload(self, name: str, values: dict, counter: int | None = None) -> bytes:
        """The data bytes of message ``name``; counter and CRC filled in by its protection."""
        return self._payload(self._entry(name), values, counter)

    def _payload(self, entry: tuple, values: dict, counter: int | None) -> bytes:
        spec, const, prot, limits, encode = entry[:5]
        if const:
            values = {**const, **values}
        _check(spec.name, limits, values, self.protocol.path, entry[7])
        if prot.kind == "none":
            return bytes(encode(values, scaling=True, strict=False))
        full = dict(values)
        for s in prot.own_signals:
            full[s] = 0
        data = bytearray(encode(full, scaling=True, strict=False))
        if prot.kind == "secoc":
            return self._secoc_sender(spec, prot).seal(data, counter)
        if prot.has_counter and counter is None:
            name = spec.name
            counter = self._counters[name]
            self._counters[name] = (counter + 1) % prot.counter_modulo
        return bytes(prot.seal(data, counter))

    def _secoc_sender(self, spec: MessageSpec, prot: Protection):
        sender = self._secoc.get(spec.name)
        if sender is None:
            if self.secoc_key is None:
                raise EncodeError(f"{spec.name}: a SecOC message needs a key; set ${KEY_ENV} (32 hex digits) or "
                                  f"${KEY_FILE_ENV} for both nodes")
            attach_properties(spec.message, prot.data_id, prot.secoc_layout)
            sender = self._secoc[spec.name] = SecOCSender(spec.message, self.secoc_key)
        return sender

    def encode(self, name: str, values: dict, timestamp: float = 0.0, counter: int | None = None) -> can.Message:
        """A python-can Message ready to send."""
        entry = self._entry(name)
        data = self._payload(entry, values, counter)
        return can.Message(arbitration_id=entry[5], is_extended_id=entry[6], data=data, dlc=entry[0].length,
                           timestamp=timestamp, is_fd=entry[8])

    def decode(self, msg: can.Message) -> tuple[str, dict]:
        """Unchecked decode (for logs and tools): (message name, physical values)."""
        spec = self.protocol.by_id[msg.arbitration_id]
        return spec.name, spec.message.decode(bytes(msg.data), decode_choices=False, scaling=True)


_MISSING = object()
_FMAX = sys.float_info.max


def _accept_bounds(lo: float | None, hi: float | None) -> tuple[float, float]:
    """The interval [a, b] of the values ``_check`` accepts for a signal with DBC range [lo, hi] (None: open):
    the range widened by 1e-9 and clipped to the finite floats, so that ``a <= v <= b`` alone also rejects
    NaN and infinities. A NaN bound limits nothing, as in the full check's comparisons."""
    a = -_FMAX if lo is None else (lo - 1e-9 if lo - 1e-9 > -_FMAX else -_FMAX)
    b = _FMAX if hi is None else (hi + 1e-9 if hi + 1e-9 < _FMAX else _FMAX)
    return a, b


def _fast_limits(limits: tuple) -> tuple:
    """``limits`` ((name, lo, hi) each) as (name, a, b) of ``_accept_bounds`` each, for ``_check``."""
    return tuple((name, *_accept_bounds(lo, hi)) for name, lo, hi in limits)


def _check(message: str, limits: tuple, values: dict, dbc: str, fast: tuple | None = None) -> None:
    """EncodeError naming ``message`` and the signal unless ``values`` has exactly the payload signals of
    ``limits`` ((name, lo, hi) each), every one a finite number inside [lo, hi] (1e-9 tolerance).
    ``fast``: ``_fast_limits(limits)``; values inside those bounds pass with one comparison each, anything
    else goes through the full check below (which raises, or accepts what the bounds could not decide)."""
    if fast is not None and len(values) == len(fast):
        try:
            for name, a, b in fast:
                if not a <= float(values[name]) <= b:
                    break
            else:
                return
        except (KeyError, TypeError, ValueError):
            pass
    for name, lo, hi in limits:
        v = values.get(name, _MISSING)
        if v is _MISSING:
            raise EncodeError(f"{message}.{name}: missing value")
        try:
            fv = float(v)
        except (TypeError, ValueError):
            raise EncodeError(f"{message}.{name}: expected a number, got {v!r}") from None
        if not math.isfinite(fv):
            raise EncodeError(f"{message}.{name}: non-finite value {v!r}")
        if (lo is not None and fv < lo - 1e-9) or (hi is not None and fv > hi + 1e-9):
            raise EncodeError(f"{message}.{name}: {fv:g} outside the DBC range [{lo:g}, {hi:g}]")
    if len(values) != len(limits):
        unknown = set(values) - {n for n, _, _ in limits}
        if unknown:
            raise EncodeError(f"{message}.{sorted(unknown)[0]}: no such signal in {dbc}")
