"""Compose a RuntimeNode from a scenario (no simulator imports)."""
from __future__ import annotations

import dataclasses

from ..canio.monitor import E2EWindow
from ..config.loader import ConfigError, from_dict
from ..config.scenario import Scenario
from ..config.vehicle import VehicleParams
from ..control.factory import make_controller
from ..control.registry import CONTROLLER_IDS, NEEDED_INPUTS  # logical inputs each controller cannot run without
from ..estimation.estimator import Estimator
from ..interface import Interface, vehicle_interface
from ..interface.catalogue import MONITORED
from ..nodeio import READY_TICK
from ..preview.friction import FrictionMap
from ..safety.backup import BrakingBackup, TractionBackup, limp_torque_Nm
from ..safety.gate import MODE_NAMES, ActuatorLimits, SafetyConfig, SafetyGate
from ..scenario_parts import controller_delay_s, runtime_vehicle, scenario_track, scenario_vehicle
from ..control.base import SOLVER_FALLBACK
from ..xcp import XcpConfig
from ..xcp.server import XcpServer
from ..xcp.slave import XcpSlave
from .calibration import Calibration, LiveCalibration
from .node import RuntimeConfig, RuntimeNode



def runtime_friction_map(sc: Scenario) -> FrictionMap:
    """The runtime's map at the start: the a-priori map when the scenario programs one, else the nominal mu
    (all else comes from V2X patches on the bus)."""
    f = sc.friction
    if not f.known_to_runtime:
        return FrictionMap()
    return FrictionMap(list(f.runtime_segments or f.segments))


def safety_config(sc: Scenario) -> SafetyConfig:
    """The scenario's ``safety:`` section over the SafetyConfig defaults (validated, errors name the file)."""
    return from_dict(SafetyConfig, dict(sc.safety), source=sc.source, path="safety")


def runtime_interface(iface: Interface | None, vehicle: VehicleParams, controller: str) -> Interface:
    """The interface map (default: the project's), checked for this controller and vehicle: every input
    the controller needs is mapped and every output value fits its DBC signal."""
    iface = iface or vehicle_interface(None, None, vehicle)
    iface.check_needs(NEEDED_INPUTS.get(controller, MONITORED), f"controller {controller}")
    m = vehicle.motor
    iface.check_output_ranges({
        "torque_request": (m.min_torque_Nm, m.max_torque_Nm), "brake_request": (0.0, vehicle.brakes.max_pressure_bar),
        "mode": (0, max(MODE_NAMES)), "ack_status": (0, max(MODE_NAMES)), "solver_status": (0, SOLVER_FALLBACK),
        "controller_id": (0, CONTROLLER_IDS.get(controller, 15)), "tick_index": (0, READY_TICK)})
    return iface


def build_runtime(sc: Scenario, controller: str, *, bus=None, iface: Interface | None = None, lockstep=True,
                  buslog=None, recorder=None, vehicle: VehicleParams | None = None, track=None,
                  controller_overrides: dict | None = None, clock=None, xcp: XcpConfig | None = None,
                  xcp_bus=None, cal_file=None, cal_schedule=None, secoc_key: bytes | None = None) -> RuntimeNode:
    plant_vehicle = vehicle or scenario_vehicle(sc)
    vehicle = runtime_vehicle(sc, plant_vehicle)            # what the runtime believes (model_mismatch)
    iface = runtime_interface(iface, vehicle, controller)
    track = track or scenario_track(sc, plant_vehicle)
    friction = runtime_friction_map(sc)
    delay = controller_delay_s(sc, plant_vehicle)
    ctrl = make_controller(controller, vehicle, friction, period_s=sc.tick_s, delay_s=delay,
                           overrides=dict(sc.controller_overrides), path=track.path, source=sc.source,
                           cli_overrides=controller_overrides)
    if sc.faults:
        from ..faults.controller import FaultyController
        from ..faults.inject import parse_faults, runtime_side
        rt_faults = runtime_side(parse_faults(list(sc.faults), sc.source))
        if rt_faults:
            ctrl = FaultyController(ctrl, rt_faults, max_brake_pressure_bar=vehicle.brakes.max_pressure_bar
                                    if controller == "dt_nmpc" else None)
    scfg = safety_config(sc)
    m = vehicle.motor
    limits = ActuatorLimits(min_motor_torque_Nm=m.min_torque_Nm, max_motor_torque_Nm=m.max_torque_Nm,
                            max_brake_pressure_bar=vehicle.brakes.max_pressure_bar,
                            brake_bar_per_pedal_pct=vehicle.brakes.max_pressure_bar / 100.0)
    limp = scfg.limp_max_motor_torque_Nm
    if limp is None:
        limp = limp_torque_Nm(vehicle, scfg.limp_mu, scfg.limp_grip_margin)
    if controller in ("nmpc", "pre_nmpc"):
        backup = TractionBackup(scfg.backup, vehicle, friction, delay, preview=ctrl.cfg.preview)
    elif controller == "dt_nmpc":
        inner = getattr(ctrl, "inner", ctrl)
        backup = BrakingBackup(scfg.backup, vehicle, friction, track.path, inner.cfg.safety_factor,
                               inner.v_veh_max, inner.cfg.curvature_floor_1pm)
    else:
        backup = None
    gate = SafetyGate(scfg, limits, tick_s=sc.tick_s, limp_torque_Nm=limp, backup=backup,
                      passthrough_controller=(controller == "passive"))
    est = Estimator(vehicle, path=track.path, initial_distance_m=sc.start_s_m,
                    gps_origin_deg=sc.gps_origin_deg)
    received = list(iface.rx_rules("runtime"))
    for name in scfg.e2e_messages:
        if name not in received:
            raise ConfigError(sc.source, f"safety.e2e_messages.{name}",
                              f"not a message the runtime receives ({', '.join(received)})")
    # per-message keys over the run's window, through the loader: types checked, thresholds validated
    windows = {name: from_dict(E2EWindow, {**dataclasses.asdict(scfg.e2e), **keys}, source=sc.source,
                               path=f"safety.e2e_messages.{name}") for name, keys in scfg.e2e_messages.items()}
    cfg = RuntimeConfig(tick_s=sc.tick_s, lockstep=lockstep, required_inputs=NEEDED_INPUTS.get(controller, MONITORED),
                        e2e=scfg.e2e, e2e_messages=windows, v2x_patch_expiry_s=scfg.v2x_patch_expiry_s)
    node = RuntimeNode(iface, bus, est, ctrl, gate, friction=friction, config=cfg, buslog=buslog,
                       recorder=recorder, gear_ratio=vehicle.driveline.gear_ratio, clock=clock, secoc_key=secoc_key)
    if recorder is None and hasattr(getattr(ctrl, "inner", ctrl), "predictions"):
        getattr(ctrl, "inner", ctrl).predictions = False      # only the recorder draws the horizon
    attach_calibration(node, getattr(ctrl, "inner", ctrl), backup, iface, xcp=xcp, xcp_bus=xcp_bus,
                       cal_file=cal_file, schedule=cal_schedule)
    return node


def attach_calibration(node: RuntimeNode, controller, backup, iface: Interface, *, xcp: XcpConfig | None = None,
                       xcp_bus=None, cal_file=None, schedule=None) -> None:
    """Live calibration of ``node``: its controller's and backup's tunable values, a calibration file
    staged for the first tick, scheduled values (tick -> {name: value}) and, with ``xcp`` enabled,
    the XCP slave served on ``xcp_bus`` (a bus of its own on the runtime's channel)."""
    cal = Calibration({"controller": controller, "backup": backup}, ident=f"hil_runtime {node.controller.name}")
    if cal_file:
        cal.stage_file(cal_file)
    server, ignore = None, ()
    if xcp is not None and xcp.enabled:
        if xcp_bus is None:
            raise ValueError("XCP enabled without a bus for it")
        server = XcpServer(XcpSlave(cal.image), xcp_bus, xcp)
        ignore = (xcp.request_id, xcp.response_id)
    live = LiveCalibration(cal, server, schedule, tick_s=node.config.tick_s)
    if server is not None:
        server.slave.on_connect = live.refresh
        server.start()
    node.attach_calibration(live, ignore_ids=ignore)
