"""Compose a RuntimeNode from a scenario (no simulator imports)."""
from __future__ import annotations

from ..canio.protocol import Protocol
from ..config.scenario import Scenario
from ..config.vehicle import VehicleParams, load_vehicle
from ..control.factory import make_controller
from ..estimation.estimator import Estimator
from ..paths import resolve_config
from ..preview.friction import FrictionMap
from ..safety.gate import SafetyConfig, SafetyGate
from ..track.trackfile import load_track
from .node import RuntimeConfig, RuntimeNode


def scenario_vehicle(sc: Scenario) -> VehicleParams:
    return load_vehicle(resolve_config(sc.vehicle, "vehicles"))


def scenario_track(sc: Scenario, vehicle: VehicleParams):
    return load_track(resolve_config(sc.track, "tracks"), vehicle_width_m=vehicle.chassis.width_m,
                      vehicle_length_m=vehicle.chassis.wheelbase_m + 1.2)


def powertrain_delay_s(sc: Scenario, vehicle: VehicleParams) -> float:
    return vehicle.motor.pure_delay_s if sc.powertrain_delay_s is None else sc.powertrain_delay_s


def runtime_friction_map(sc: Scenario) -> FrictionMap:
    f = sc.friction
    if not f.known_to_runtime:
        return FrictionMap([(0.0, f.segments[0][1])])
    return FrictionMap(list(f.runtime_segments or f.segments))


def build_runtime(sc: Scenario, controller: str, *, bus=None, protocol: Protocol | None = None, lockstep=True,
                  buslog=None, recorder=None, vehicle: VehicleParams | None = None, track=None,
                  controller_overrides: dict | None = None, clock=None) -> RuntimeNode:
    protocol = protocol or Protocol.load()
    vehicle = vehicle or scenario_vehicle(sc)
    track = track or scenario_track(sc, vehicle)
    friction = runtime_friction_map(sc)
    overrides = dict(sc.controller_overrides)
    overrides.update(controller_overrides or {})
    ctrl = make_controller(controller, vehicle, friction, period_s=sc.tick_s,
                           delay_s=powertrain_delay_s(sc, vehicle), overrides=overrides, path=track.path,
                           source=sc.source)
    m = vehicle.motor
    gate = SafetyGate(SafetyConfig(min_motor_torque_Nm=m.min_torque_Nm, max_motor_torque_Nm=m.max_torque_Nm,
                                   max_brake_pressure_bar=vehicle.brakes.max_pressure_bar,
                                   fallback_max_motor_torque_Nm=m.max_torque_Nm,
                                   brake_bar_per_pedal_pct=vehicle.brakes.max_pressure_bar / 100.0),
                      passthrough_controller=(controller == "passive"))
    est = Estimator(vehicle, path=track.path, initial_distance_m=sc.start_s_m)
    return RuntimeNode(protocol, bus, est, ctrl, gate, friction=friction,
                       config=RuntimeConfig(tick_s=sc.tick_s, lockstep=lockstep), buslog=buslog,
                       recorder=recorder, gear_ratio=vehicle.driveline.gear_ratio, clock=clock)
