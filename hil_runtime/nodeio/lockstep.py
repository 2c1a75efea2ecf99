"""The lockstep handshake on the bus (SIM_TICK / RUNTIME_ACK, see the DBC)."""

READY_TICK = 0xFFFFFFFF   # RUNTIME_ACK with this TickIndex: "runtime up, waiting for SIM_TICK 0"
