"""Compose a RuntimeNode from a scenario (no simulator imports)."""
from __future__ import annotations

from ..config.scenario import Scenario
from ..config.vehicle import VehicleParams
from ..control.factory import make_controller
from ..control.registry import NEEDED_INPUTS  # logical inputs each controller cannot run without
from ..estimation.estimator import Estimator
from ..faults.controller import FaultyController
from ..interface import Interface
from ..interface.catalogue import MONITORED, REAR_INPUTS
from ..nodeio import NodeWiring, RunOptions
from ..plan import RunPlan
from ..preview.friction import FrictionMap
from ..safety.backup import BrakingBackup, TractionBackup, limp_torque_Nm
from ..safety.gate import ActuatorLimits, SafetyGate
from ..xcp import XcpConfig
from ..xcp.server import XcpServer
from ..xcp.slave import XcpSlave
from .calibration import Calibration, LiveCalibration
from .node import Pipeline, RuntimeConfig, RuntimeNode



def runtime_friction_map(sc: Scenario) -> FrictionMap:
    """The runtime's map at the start: the a-priori map when the scenario programs one, else the nominal mu
    (all else comes from V2X patches on the bus)."""
    f = sc.friction
    if not f.known_to_runtime:
        return FrictionMap()
    return FrictionMap(list(f.runtime_segments or f.segments))


def paper_friction_truth(sc: Scenario):
    """The road's own mu(s) (its segments, never a stale ``runtime_segments``) when the scenario runs in paper
    conditions (``friction.current_mu_truth``: the paper's idealised reactive baseline), else None (the
    runtime then knows the current friction only from its on-board estimate)."""
    return FrictionMap(list(sc.friction.segments)).mu_at if sc.friction.current_mu_truth else None


def build_runtime(plan: RunPlan, wiring: NodeWiring, options: RunOptions = RunOptions()) -> RuntimeNode:
    """The runtime node of ``plan``, attached to ``wiring``'s bus, bus log, recorder and clock."""
    sc, vehicle, controller = plan.scenario, plan.runtime_vehicle, plan.controller
    friction = runtime_friction_map(sc)
    ctrl = make_controller(controller, plan.controller_config, vehicle, friction, period_s=sc.tick_s,
                           path=plan.track.path)
    if plan.runtime_faults:
        ctrl = FaultyController(ctrl, plan.runtime_faults, max_brake_pressure_bar=vehicle.brakes.max_pressure_bar
                                if controller == "dt_nmpc" else None)
    backup = make_backup(plan, ctrl, friction)
    gate = SafetyGate(plan.safety, actuator_limits(vehicle), tick_s=sc.tick_s, limp_torque_Nm=limp_torque(plan),
                      limp_torque_rear_Nm=limp_torque(plan, 1),
                      backup=backup, passthrough_controller=(controller == "passive"))
    est = Estimator(vehicle, path=plan.track.path, initial_distance_m=sc.start_s_m, gps_origin_deg=sc.gps_origin_deg,
                    friction_truth=paper_friction_truth(sc))
    cfg = RuntimeConfig(tick_s=sc.tick_s, lockstep=wiring.lockstep,
                        required_inputs=required_inputs(controller, vehicle),
                        e2e=plan.safety.e2e, e2e_messages=plan.e2e_windows,
                        v2x_patch_expiry_s=plan.safety.v2x_patch_expiry_s)
    node = RuntimeNode(plan.interface, Pipeline(est, ctrl, gate, friction, vehicle.driveline.gear_ratio), cfg,
                       wiring, options.secoc_key)
    inner = getattr(ctrl, "inner", ctrl)
    if wiring.recorder is None and hasattr(inner, "predictions"):
        inner.predictions = False      # only the recorder draws the horizon
    attach_calibration(node, inner, backup, plan.interface, xcp=options.xcp, xcp_bus=wiring.xcp_bus,
                       cal_file=options.cal_file, schedule=options.cal_schedule, xcp_key=options.xcp_key)
    return node


def required_inputs(controller: str, vehicle: VehicleParams) -> tuple[str, ...]:
    """The inputs without which ``controller`` cannot run on ``vehicle`` (awd: the rear motor's too)."""
    needed = tuple(NEEDED_INPUTS.get(controller, MONITORED))
    return needed + REAR_INPUTS if vehicle.rear_motor is not None else needed


def actuator_limits(vehicle: VehicleParams) -> ActuatorLimits:
    m, r = vehicle.motor, vehicle.rear_motor
    return ActuatorLimits(min_motor_torque_Nm=m.min_torque_Nm, max_motor_torque_Nm=m.max_torque_Nm,
                          max_brake_pressure_bar=vehicle.brakes.max_pressure_bar,
                          brake_bar_per_pedal_pct=vehicle.brakes.max_pressure_bar / 100.0,
                          rear_motor_torque_Nm=(r.min_torque_Nm, r.max_torque_Nm) if r is not None else None)


def limp_torque(plan: RunPlan, k: int = 0) -> float:
    """LIMP's torque cap [Nm] of motor ``k`` (0: front or only; 1: awd's rear): the safety section's,
    else the grip-limited torque of that axle at its limp mu."""
    s = plan.safety
    if s.limp_max_motor_torque_Nm is not None:
        return s.limp_max_motor_torque_Nm
    drives = plan.runtime_vehicle.drives
    if k >= len(drives):
        return 0.0
    return limp_torque_Nm(plan.runtime_vehicle, s.limp_mu, s.limp_grip_margin, drives[k])


def make_backup(plan: RunPlan, ctrl, friction: FrictionMap):
    """BACKUP's controller for the traction or braking NMPC (none for passive)."""
    if plan.controller in ("nmpc", "pre_nmpc"):
        return TractionBackup(plan.safety.backup, plan.runtime_vehicle, friction, plan.controller_delay_s,
                              preview=ctrl.cfg.preview)
    if plan.controller == "dt_nmpc":
        inner = getattr(ctrl, "inner", ctrl)
        return BrakingBackup(plan.safety.backup, plan.runtime_vehicle, friction, plan.track.path,
                             inner.cfg.safety_factor, inner.v_veh_max, inner.cfg.curvature_floor_1pm)
    return None


def attach_calibration(node: RuntimeNode, controller, backup, iface: Interface, *, xcp: XcpConfig | None = None,
                       xcp_bus=None, cal_file=None, schedule=None, xcp_key: bytes | None = None) -> None:
    """Live calibration of ``node``: its controller's and backup's tunable values, a calibration file
    staged for the first tick, scheduled values (tick -> {name: value}) and, with ``xcp`` enabled,
    the XCP slave served on ``xcp_bus`` (a bus of its own on the runtime's channel), unlocked with
    ``xcp_key`` (default: $HIL_XCP_KEY / $HIL_XCP_KEY_FILE) when protected."""
    cal = Calibration({"controller": controller, "backup": backup}, ident=f"hil_runtime {node.controller.name}")
    if cal_file:
        cal.stage_file(cal_file)
    server, ignore = None, ()
    if xcp is not None and xcp.enabled:
        if xcp_bus is None:
            raise ValueError("XCP enabled without a bus for it")
        tick_s = node.config.tick_s
        server = XcpServer(XcpSlave(cal.image, xcp, key=xcp_key, event_rate_hz=1.0 / tick_s), xcp_bus, xcp, tick_s)
        ignore = (xcp.request_id, xcp.response_id)
    live = LiveCalibration(cal, server, schedule, tick_s=node.config.tick_s)
    if server is not None:
        server.slave.on_connect = live.refresh
        server.start()
    node.attach_calibration(live, ignore_ids=ignore)
