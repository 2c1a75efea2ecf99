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
