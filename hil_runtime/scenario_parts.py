"""What a scenario names, loaded once for both nodes: its vehicle, its track, the powertrain's pure delay.

Layer 3 (config, paths and track below it): the runtime and the simulated ECU both build on it.
"""
from __future__ import annotations

from .config.scenario import Scenario
from .config.vehicle import VehicleParams, load_vehicle
from .paths import resolve_config
from .track.trackfile import load_track


def scenario_vehicle(sc: Scenario) -> VehicleParams:
    return load_vehicle(resolve_config(sc.vehicle, "vehicles"))


def scenario_track(sc: Scenario, vehicle: VehicleParams):
    return load_track(resolve_config(sc.track, "tracks"), vehicle_width_m=vehicle.chassis.width_m,
                      vehicle_length_m=vehicle.chassis.length_m)


def powertrain_delay_s(sc: Scenario, vehicle: VehicleParams) -> float:
    """The scenario's powertrain delay [s] when set, else the vehicle's motor pure delay."""
    return vehicle.motor.pure_delay_s if sc.powertrain_delay_s is None else sc.powertrain_delay_s


def controller_delay_s(sc: Scenario, vehicle: VehicleParams) -> float:
    """The delay [s] the runtime assumes: the scenario's ``controller_delay_s``, else the powertrain's."""
    return powertrain_delay_s(sc, vehicle) if sc.controller_delay_s is None else sc.controller_delay_s


def runtime_vehicle(sc: Scenario, plant: VehicleParams) -> VehicleParams:
    """The runtime's vehicle: ``controller_vehicle`` (else the plant's) scaled by ``model_mismatch``
    (errors name the scenario file and the key)."""
    from .config.loader import from_dict
    from .config.mismatch import ModelMismatch, mismatched
    base = plant if sc.controller_vehicle is None else load_vehicle(resolve_config(sc.controller_vehicle, "vehicles"))
    return mismatched(base, from_dict(ModelMismatch, dict(sc.model_mismatch), source=sc.source,
                                      path="model_mismatch"))
