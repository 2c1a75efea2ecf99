"""Compose the simulated vehicle ECU from a scenario."""
from __future__ import annotations

import logging

from hil_runtime.config.loader import ConfigError, from_dict
from hil_runtime.interface import Interface, vehicle_interface
from hil_runtime.config.scenario import Scenario
from hil_runtime.preview.friction import FrictionMap
from hil_runtime.scenario_parts import powertrain_delay_s, scenario_track, scenario_vehicle

from .driver import Driver, DriverConfig
from .node import SimEcu, WheelFriction, constant_mu
from .plant.vehicle_plant import VehiclePlant
from .sensors import SensorConfig, Sensors, sensor_settings
from .v2x_gateway import V2XGateway, V2XGatewayConfig

log = logging.getLogger("sim_ecu")


def build_sim(sc: Scenario, *, bus=None, iface: Interface | None = None, lockstep=True, buslog=None,
              recorder=None, vehicle=None, track=None, secoc_key: bytes | None = None) -> SimEcu:
    vehicle = vehicle or scenario_vehicle(sc)
    iface = iface or vehicle_interface(None, None, vehicle)
    v2x = iface.message_of("v2x_patch_id")
    gateway = v2x_gateway(sc)
    if secoc_key is None and v2x and iface.messages[v2x].protection.kind == "secoc" and (sc.v2x_patches or gateway):
        from hil_runtime.canio.secoc import KEY_ENV, KEY_FILE_ENV
        if not sc.v2x_patches:
            log.warning("%s is SecOC-authenticated and no key is set ($%s or $%s, the same for hil sim and hil run): "
                        "the V2X gateway is off, the runtime gets no friction map", v2x, KEY_ENV, KEY_FILE_ENV)
            gateway = None
        else:
            raise ConfigError(sc.source, "v2x_patches", f"{v2x} is SecOC-authenticated and no key is set: "
                              f"set ${KEY_ENV} (32 hex digits) or ${KEY_FILE_ENV}, the same for hil sim and hil run")
    if sc.faults and bus is not None:
        from hil_runtime.faults.inject import FaultyBus, parse_faults, sim_side
        faults = sim_side(parse_faults(list(sc.faults), sc.source, iface=iface))
        if faults:
            bus = FaultyBus(bus, iface, faults)
    track = track or scenario_track(sc, vehicle)
    path = track.path
    driver_cfg = DriverConfig.from_vehicle(vehicle)
    driver_cfg = from_dict(DriverConfig, {**_config_dict(driver_cfg), **sc.driver}, source=sc.source, path="driver")
    sensors = Sensors(sensor_config(sc), gps_origin_deg=sc.gps_origin_deg, tick_s=sc.tick_s)
    x0, y0, yaw0 = path.pose_at(sc.start_s_m)
    segments = list(sc.friction.segments)
    friction = WheelFriction(FrictionMap(segments), path, constant_mu=constant_mu(segments))
    plant = VehiclePlant(vehicle, speed0_mps=sc.initial_speed_mps, x0_m=float(x0), y0_m=float(y0),
                         yaw0_rad=float(yaw0), friction=friction, pure_delay_s=powertrain_delay_s(sc, vehicle))
    return SimEcu(iface, bus, sc, vehicle, track, Driver(driver_cfg, path), plant, sensors, secoc_key=secoc_key,
                  gateway=gateway,
                  lockstep=lockstep, buslog=buslog, recorder=recorder)


def sensor_config(sc: Scenario) -> SensorConfig:
    """The scenario's ``sensors:`` section over the realistic sensors (``perfect_sensors``: over none),
    validated; errors name the file and key."""
    return from_dict(SensorConfig, sensor_settings(sc.sensors, sc.perfect_sensors), source=sc.source, path="sensors")


def v2x_gateway(sc: Scenario) -> V2XGateway | None:
    """The V2X gateway of the scenario's ``v2x:`` section (None when ``enabled: false``), validated."""
    cfg = from_dict(V2XGatewayConfig, sc.v2x, source=sc.source, path="v2x")
    return V2XGateway(cfg, list(sc.friction.segments), sc.tick_s) if cfg.enabled else None


def _config_dict(cfg) -> dict:
    """Top-level fields of a dataclass as a dict (nested dataclasses stay objects -> re-dicted)."""
    import dataclasses
    out = {}
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        out[f.name] = dataclasses.asdict(v) if dataclasses.is_dataclass(v) else v
    return out


__all__ = ["build_sim"]
