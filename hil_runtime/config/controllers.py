"""The controllers by name (data only, no imports): DBC id, scenario kinds, needed inputs, classes.

The one table behind the CLI choices, scenario validation (here, in the config layer), the factory,
the runtime's required inputs and ``RUNTIME_STATUS.ControllerId``; ``control.registry`` adds the
class loading. Classes are "module:Class" paths, loaded on use.
"""
from __future__ import annotations

from dataclasses import dataclass

_WHEELS = ("WHEEL_SPEEDS_FRONT", "WHEEL_SPEEDS_REAR")


@dataclass(frozen=True)
class ControllerSpec:
    name: str
    controller_id: int                     # DBC value table RUNTIME_STATUS.ControllerId
    kinds: tuple[str, ...]                 # scenario kinds it is made for
    needed_inputs: tuple[str, ...]         # messages it cannot run without (the others: DEGRADED)
    controller_class: str                  # "module:Class"
    config_class: str | None = None        # "module:Class" of configs/controllers/<name>.yaml; None: no file


_TRACTION = ("hil_runtime.control.traction:TractionNMPC", "hil_runtime.control.traction:TractionNMPCConfig")
REGISTRY: dict[str, ControllerSpec] = {s.name: s for s in (
    ControllerSpec("passive", 0, ("traction", "braking"), ("DRIVER_DEMAND",),
                   "hil_runtime.control.passive:PassiveController"),
    ControllerSpec("nmpc", 1, ("traction",), _WHEELS + ("MOTOR_STATUS", "DRIVER_DEMAND"), *_TRACTION),
    ControllerSpec("pre_nmpc", 2, ("traction",), _WHEELS + ("MOTOR_STATUS", "DRIVER_DEMAND"), *_TRACTION),
    ControllerSpec("dt_nmpc", 3, ("braking",), _WHEELS + ("IMU_RATES", "OPTICAL_SENSOR", "DRIVER_DEMAND"),
                   "hil_runtime.control.braking:BrakingNMPC", "hil_runtime.control.braking:BrakingNMPCConfig"),
)}

CONTROLLER_NAMES = tuple(REGISTRY)
CONTROLLER_KINDS = {n: s.kinds for n, s in REGISTRY.items()}
CONTROLLER_IDS = {n: s.controller_id for n, s in REGISTRY.items()}
NEEDED_INPUTS = {n: s.needed_inputs for n, s in REGISTRY.items()}

__all__ = ["ControllerSpec", "REGISTRY", "CONTROLLER_NAMES", "CONTROLLER_KINDS", "CONTROLLER_IDS", "NEEDED_INPUTS"]
