"""XCP on CAN (ASAM MCD-1 XCP 1.x): live calibration and measurement of the runtime.

``image`` (the memory a master reads and writes), ``slave`` (the protocol), ``server`` (CAN
transport on a thread), ``a2l`` (the description file a master opens).
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class XcpConfig:
    """The XCP slave's CAN identifiers (11-bit) and whether it runs: the one place these defaults live."""
    request_id: int = 0x7F0       # master -> slave (CMD) [CAN ID]
    response_id: int = 0x7F1      # slave -> master (RES, ERR and DAQ DTOs) [CAN ID]
    enabled: bool = False         # serve XCP from the runtime node


__all__ = ["XcpConfig"]
