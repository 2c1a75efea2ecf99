"""Compose the simulated vehicle ECU from the vehicle side of a run plan (``scenario_parts.SimPlan``)."""
from __future__ import annotations

import logging
from dataclasses import replace

from hil_runtime.canio.secoc import KEY_ENV, KEY_FILE_ENV
from hil_runtime.config.loader import ConfigError
from hil_runtime.faults.inject import FaultyBus
from hil_runtime.nodeio import NodeWiring, RunOptions
from hil_runtime.preview.friction import FrictionMap
from hil_runtime.scenario_parts import SimPlan

from .driver import Driver
from .node import SimEcu, SimParts, WheelFriction, constant_mu
from .plant.vehicle_plant import PlantStart, VehiclePlant
from .sensors import Sensors
from .v2x_gateway import V2XGateway

log = logging.getLogger("sim_ecu")


def build_sim(plan: SimPlan, wiring: NodeWiring, options: RunOptions = RunOptions()) -> SimEcu:
    """The simulated vehicle ECU of ``plan``, attached to ``wiring``'s bus, bus log and recorder."""
    sc, vehicle, iface, path = plan.scenario, plan.plant_vehicle, plan.interface, plan.track.path
    gateway = v2x_gateway(plan, options.secoc_key)
    bus = wiring.bus
    if plan.faults and bus is not None:
        bus = FaultyBus(bus, iface, plan.faults)
    sensors = Sensors(plan.sensors, gps_origin_deg=sc.gps_origin_deg, tick_s=sc.tick_s)
    x0, y0, yaw0 = path.pose_at(sc.start_s_m)
    segments = list(sc.friction.segments)
    friction = WheelFriction(FrictionMap(segments), path, constant_mu=constant_mu(segments))
    plant = VehiclePlant(vehicle, start=PlantStart(speed_mps=sc.initial_speed_mps, x_m=float(x0), y_m=float(y0),
                                                   yaw_rad=float(yaw0)),
                         friction=friction, pure_delay_s=plan.powertrain_delay_s)
    return SimEcu(plan, SimParts(Driver(plan.driver, path), plant, sensors, gateway),
                  replace(wiring, bus=bus), options.secoc_key)


def v2x_gateway(plan: SimPlan, secoc_key: bytes | None) -> V2XGateway | None:
    """The V2X gateway of the plan's ``v2x:`` section (None when ``enabled: false``, or when its patches are
    SecOC-authenticated and there is no key: then it says so)."""
    sc, iface = plan.scenario, plan.interface
    v2x = iface.message_of("v2x_patch_id")
    if secoc_key is None and v2x and iface.messages[v2x].protection.kind == "secoc" and \
            (sc.v2x_patches or plan.v2x.enabled):
        if sc.v2x_patches:
            raise ConfigError(sc.source, "v2x_patches", f"{v2x} is SecOC-authenticated and no key is set: "
                              f"set ${KEY_ENV} (32 hex digits) or ${KEY_FILE_ENV}, the same for hil sim and hil run")
        log.warning("%s is SecOC-authenticated and no key is set ($%s or $%s, the same for hil sim and hil run): "
                    "the V2X gateway is off, the runtime gets no friction map", v2x, KEY_ENV, KEY_FILE_ENV)
        return None
    return V2XGateway(plan.v2x, list(sc.friction.segments), sc.tick_s) if plan.v2x.enabled else None


__all__ = ["build_sim", "v2x_gateway"]
