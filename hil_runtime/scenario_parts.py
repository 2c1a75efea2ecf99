"""What a scenario names, loaded once for both nodes: its vehicle, its track, the powertrain's pure delay, and
the vehicle side of a run (``SimPlan``: what the simulated ECU is built from).

Layer 3 (config, paths, interface and track below it): the runtime and the simulated ECU both build on it;
``plan.resolve`` composes the whole run from it.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from .config.driver import DriverConfig
from .config.loader import from_dict
from .config.mismatch import ModelMismatch, mismatched
from .config.scenario import Scenario
from .config.sensors import SensorConfig, sensor_settings
from .config.v2x import V2XGatewayConfig
from .config.vehicle import VehicleParams, load_vehicle
from .faults.inject import FaultSpec
from .interface import Interface
from .models.handling import rear_sideslip_gradient, understeer_gradient
from .paths import resolve_config
from .track.trackfile import load_track


@dataclass(frozen=True)
class SimPlan:
    """The vehicle side of a run, resolved: what the simulated ECU is built from (no controller in it)."""
    scenario: Scenario
    plant_vehicle: VehicleParams                  # the simulated car
    track: object                                 # track.trackfile.Track
    interface: Interface                          # the map both nodes speak
    powertrain_delay_s: float                     # the plant's pure delay [s]
    sensors: SensorConfig
    driver: DriverConfig
    v2x: V2XGatewayConfig
    faults: tuple[FaultSpec, ...]                 # the faults the simulator's bus wrapper applies

    @property
    def n_ticks(self) -> int:
        return int(round(self.scenario.duration_s / self.scenario.tick_s))


def sim_plan(sc: Scenario, plant: VehicleParams, track, iface: Interface, faults=()) -> SimPlan:
    """The vehicle side of ``sc``: sensors, driver and V2X gateway typed and checked (errors name file and key)."""
    return SimPlan(scenario=sc, plant_vehicle=plant, track=track, interface=iface,
                   powertrain_delay_s=powertrain_delay_s(sc, plant), sensors=sensor_config(sc),
                   driver=driver_config(sc, plant),
                   v2x=from_dict(V2XGatewayConfig, dict(sc.v2x), source=sc.source, path="v2x"), faults=tuple(faults))


def sensor_config(sc: Scenario) -> SensorConfig:
    """The scenario's ``sensors:`` section over the realistic sensors (``perfect_sensors``: over none)."""
    return from_dict(SensorConfig, sensor_settings(sc.sensors, sc.perfect_sensors), source=sc.source, path="sensors")


def driver_config(sc: Scenario, vehicle: VehicleParams) -> DriverConfig:
    """The scenario's ``driver:`` section over the values the vehicle gives the driver."""
    base = driver_defaults(vehicle)
    fields = {f.name: getattr(base, f.name) for f in dataclasses.fields(base)}
    fields = {k: dataclasses.asdict(v) if dataclasses.is_dataclass(v) else v for k, v in fields.items()}
    return from_dict(DriverConfig, {**fields, **sc.driver}, source=sc.source, path="driver")


def driver_defaults(vehicle: VehicleParams, **overrides) -> DriverConfig:
    """The driver's vehicle-dependent fields from the vehicle, incl. the understeer gradient K_us of the
    feed-forward (linear MF cornering stiffness, static loads) and, for awd, the pedal's split of the wheel
    torque between the motors (``VehicleParams.rear_share``); ``overrides`` on top."""
    ch, st, wh = vehicle.chassis, vehicle.steering, vehicle.wheel
    br, mo, dl = vehicle.brakes, vehicle.motor, vehicle.driveline
    brake_torque_Nm = 2.0 * (br.front_torque_per_bar_Nm + br.rear_torque_per_bar_Nm) * br.max_pressure_bar
    brake_force_N = brake_torque_Nm / wh.radius_m
    base = dict(wheelbase_m=ch.wheelbase_m, steering_ratio=st.ratio,
                max_road_wheel_angle_rad=math.radians(st.max_road_wheel_angle_deg),
                understeer_gradient_rad_s2_per_m=float(understeer_gradient(vehicle)),
                sideslip_b_m=ch.cog_to_rear_axle_m, sideslip_v2_s2_per_m=float(rear_sideslip_gradient(vehicle)),
                torque_per_mps2_Nm=ch.mass_kg * wh.radius_m / dl.gear_ratio,
                max_motor_torque_Nm=mo.max_torque_Nm,
                full_pedal_decel_mps2=brake_force_N / ch.mass_kg)
    if vehicle.drivetrain == "awd":     # the pedal's wheel torque split by the vehicle's rear share
        share = vehicle.rear_share
        base.update(torque_per_mps2_Nm=ch.mass_kg * wh.radius_m * (1.0 - share) / dl.gear_ratio,
                    rear_torque_per_mps2_Nm=ch.mass_kg * wh.radius_m * share / vehicle.rear_driveline.gear_ratio,
                    max_rear_motor_torque_Nm=vehicle.rear_motor.max_torque_Nm)
    base.update(overrides)
    return DriverConfig(**base)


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
    base = plant if sc.controller_vehicle is None else load_vehicle(resolve_config(sc.controller_vehicle, "vehicles"))
    return mismatched(base, from_dict(ModelMismatch, dict(sc.model_mismatch), source=sc.source,
                                      path="model_mismatch"))
