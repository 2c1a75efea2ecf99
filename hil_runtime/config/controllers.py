"""The controllers by name (data only, no imports): DBC id, scenario kinds, needed inputs, classes.

The one table behind the CLI choices, scenario validation (here, in the config layer), the factory,
the runtime's required inputs and ``RUNTIME_STATUS.ControllerId``; ``control.registry`` adds the
class loading. Classes are "module:Class" paths, loaded on use.
"""
from __future__ import annotations

from dataclasses import dataclass

# logical inputs (hil_runtime.interface.catalogue) the interface map must bind for each controller
_WHEELS = ("wheel_speed_fl", "wheel_speed_fr", "wheel_speed_rl", "wheel_speed_rr")
_DRIVER = ("driver_torque", "brake_pedal", "steering_wheel_angle")


@dataclass(frozen=True)
class ControllerSpec:
    name: str
    controller_id: int                     # the status output controller_id (the DBC's value table, checked)
    kinds: tuple[str, ...]                 # scenario kinds it is made for
    needed_inputs: tuple[str, ...]         # logical inputs it cannot run without (their messages' health)
    controller_class: str                  # "module:Class"
    config_class: str | None = None        # "module:Class" of configs/controllers/<name>.yaml; None: no file


_TRACTION = ("hil_runtime.control.traction:TractionNMPC", "hil_runtime.control.traction:TractionNMPCConfig")
REGISTRY: dict[str, ControllerSpec] = {s.name: s for s in (
    ControllerSpec("passive", 0, ("traction", "braking"), _DRIVER,
                   "hil_runtime.control.passive:PassiveController"),
    ControllerSpec("nmpc", 1, ("traction",), _WHEELS + ("motor_torque",) + _DRIVER, *_TRACTION),
    ControllerSpec("pre_nmpc", 2, ("traction",), _WHEELS + ("motor_torque",) + _DRIVER, *_TRACTION),
    ControllerSpec("dt_nmpc", 3, ("braking",), _WHEELS + ("yaw_rate", "optical_vx", "optical_sideslip") + _DRIVER,
                   "hil_runtime.control.braking:BrakingNMPC", "hil_runtime.control.braking:BrakingNMPCConfig"),
)}

CONTROLLER_NAMES = tuple(REGISTRY)
CONTROLLER_KINDS = {n: s.kinds for n, s in REGISTRY.items()}
CONTROLLER_IDS = {n: s.controller_id for n, s in REGISTRY.items()}
NEEDED_INPUTS = {n: s.needed_inputs for n, s in REGISTRY.items()}

__all__ = ["ControllerSpec", "REGISTRY", "CONTROLLER_NAMES", "CONTROLLER_KINDS", "CONTROLLER_IDS", "NEEDED_INPUTS"]
