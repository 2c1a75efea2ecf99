"""Fault injection for users: ``faults:`` lists, a bus wrapper for the simulated ECU, a controller wrapper."""
from .inject import (DEFAULT_FOREIGN_IDS, KEYS, RUNTIME_TYPES, SIM_TYPES, FaultSpec, FaultyBus, FaultyController,
                     interface_down, parse_faults, runtime_side, sim_side)

__all__ = ["FaultSpec", "parse_faults", "sim_side", "runtime_side", "FaultyBus", "FaultyController",
           "interface_down", "KEYS", "SIM_TYPES", "RUNTIME_TYPES", "DEFAULT_FOREIGN_IDS"]
