"""XCP on CAN (ASAM MCD-1 XCP 1.x): live calibration and measurement of the runtime.

``image`` (the memory a master reads and writes), ``slave`` (the protocol), ``protection`` (seed &
key), ``server`` (CAN transport on a thread), ``a2l`` (the description file a master opens).
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class XcpConfig:
    """The XCP slave's CAN identifiers (11-bit), protection, DAQ budget and whether it runs: the one
    place these defaults live. The key is never here (``RunOptions.xcp_key`` or the environment)."""
    request_id: int = 0x7F0       # master -> slave (CMD) [CAN ID]
    response_id: int = 0x7F1      # slave -> master (RES, ERR and DAQ DTOs) [CAN ID]
    enabled: bool = False         # serve XCP from the runtime node
    protected: bool = True        # CAL/PAG and DAQ locked at CONNECT (GET_SEED/UNLOCK; `--xcp-unprotected`: off)
    # DAQ: the most DTO frames/s the slave agrees to send (ALLOC_ODT beyond it is refused): 1000 frames/s
    # of 8 bytes are 27 % of a 500 kbit/s bus at worst-case stuffing (135 bit/frame)
    dto_budget_frames_per_s: float = 1000.0
    write_max_speed_mps: float | None = None   # refuse calibration writes above this estimated |speed| (None: any)


__all__ = ["XcpConfig"]
