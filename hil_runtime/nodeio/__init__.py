"""What both CAN nodes (the runtime and the simulated ECU) build on: bus I/O that survives the
interface, the lockstep handshake constants, and the rules for ending a run (signals, exit codes,
run files that are always written)."""
from .exits import EXIT_CODES, RunEnd, Terminated, exit_code, handle_signals, run_loop
from .io import node_io, open_resilient, receive_filters
from .lockstep import DRAIN_MAX_S, READY_TICK, drain
from .options import NodeWiring, ProcessOptions, RunOptions

__all__ = ["EXIT_CODES", "RunEnd", "Terminated", "exit_code", "handle_signals", "run_loop", "node_io", "open_resilient",
           "receive_filters", "DRAIN_MAX_S", "READY_TICK", "drain", "NodeWiring", "ProcessOptions", "RunOptions"]
