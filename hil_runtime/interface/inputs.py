"""The runtime's logical inputs read from the receive monitor: values in runtime units, health per input."""
from __future__ import annotations

from ..canio.monitor import MessageHealth, ReceiveMonitor
from .resolve import Interface

_UNMAPPED = MessageHealth("(not mapped)", None, None)     # never valid: an input the map does not bind


class Inputs:
    """``value(name)`` converts the latest accepted frame's signal; ``health(name)`` is its message's health."""

    def __init__(self, iface: Interface, monitor: ReceiveMonitor):
        self._rows = {n: (monitor.health[b.message], b.signal, b.scale, b.offset, None if b.plain else b)
                      for n, b in iface.inputs.items() if b.message in monitor.health}

    def mapped(self, name: str) -> bool:
        return name in self._rows

    def health(self, name: str) -> MessageHealth:
        row = self._rows.get(name)
        return row[0] if row is not None else _UNMAPPED

    def value(self, name: str, default: float = 0.0) -> float:
        row = self._rows.get(name)
        if row is None:
            return default
        values = row[0].values
        raw = values.get(row[1])
        if raw is None:
            return default
        return row[2] * (raw + row[3]) if row[4] is None else row[4].to_runtime(raw, values)
