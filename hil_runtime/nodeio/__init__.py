"""What both CAN nodes (the runtime and the simulated ECU) build on: bus I/O that survives the
interface, the lockstep handshake constants, and the rules for ending a run (signals, exit codes,
run files that are always written)."""
from .exits import EXIT_CODES, RunEnd, Terminated, exit_code, handle_signals, run_loop
from .io import node_io, open_resilient
from .lockstep import READY_TICK
from .options import NodeWiring, ProcessOptions, RunOptions

__all__ = ["EXIT_CODES", "RunEnd", "Terminated", "exit_code", "handle_signals", "run_loop", "node_io", "open_resilient",
           "READY_TICK", "NodeWiring", "ProcessOptions", "RunOptions"]
