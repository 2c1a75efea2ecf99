"""A run resolved once: the scenario (with its run file's and the command line's overrides) becomes one typed,
frozen ``RunPlan`` before anything is built or compiled; the optional parts of a run are ``RunOptions`` (``nodeio``).

``resolve`` loads and checks everything a run needs, each error naming the file and the key: the plant's
and the runtime's vehicles (``model_mismatch``), the track, the interface map (checked for the controller
and the vehicle), the delays, the controller and its overrides, the safety section and its E2E windows,
the faults of both sides, and the simulator's sensors, driver and V2X gateway. The builders
(``runtime.build.build_runtime``, ``sim_ecu.build.build_sim``, the lockstep harness) take the plan and
read no raw YAML section again: a new scenario key is a field of its section's dataclass, nothing more.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from .canio.monitor import E2EWindow
from .config.loader import ConfigError, from_dict
from .config.scenario import Scenario
from .config.vehicle import VehicleParams
from .control.base import SOLVER_FALLBACK
from .control.factory import check_controller, resolve_controller_config
from .control.registry import CONTROLLER_IDS, NEEDED_INPUTS   # the inputs each controller cannot run without
from .faults.inject import FaultSpec, parse_faults, runtime_side, sim_side
from .interface import Interface, vehicle_interface
from .interface.catalogue import MONITORED, REAR_INPUTS
from .nodeio import READY_TICK, NodeWiring, RunOptions
from .safety.gate import MODE_NAMES, SafetyConfig
from .scenario_parts import (SimPlan, controller_delay_s, runtime_vehicle, scenario_track, scenario_vehicle,
                             sim_plan)


@dataclass(frozen=True)
class RunPlan:
    """Everything a run is, resolved and checked; both nodes and the harness are built from it."""
    scenario: Scenario
    controller: str
    sim: SimPlan                                  # the vehicle side: plant, track, map, sensors, driver, V2X
    runtime_vehicle: VehicleParams                # what the runtime believes (``model_mismatch``)
    controller_delay_s: float                     # the delay the runtime compensates [s]
    safety: SafetyConfig
    e2e_windows: dict                             # message -> E2EWindow (the safety section's per-message keys)
    runtime_faults: tuple[FaultSpec, ...]
    controller_config: object = None              # the controller's resolved config (None: passive)
    cli_overrides: dict | None = None             # ``--set KEY=VALUE`` on top (the controller file's keys)

    @property
    def interface(self) -> Interface:
        return self.sim.interface

    @property
    def track(self):
        return self.sim.track

    @property
    def plant_vehicle(self) -> VehicleParams:
        return self.sim.plant_vehicle

    @property
    def n_ticks(self) -> int:
        return self.sim.n_ticks


def resolve(sc: Scenario, controller: str | None = None, *, interface: str | Path | None = None,
            dbc: str | Path | None = None, cli_overrides: dict | None = None) -> RunPlan:
    """The plan of running ``sc`` with ``controller`` (default: the scenario's) over the interface map
    ``interface``/``dbc`` (default: the project's); ConfigError naming file and key on any problem."""
    controller = controller or sc.controller
    check_controller(controller, sc.kind, dict(sc.controller_overrides), source=sc.source)
    plant = scenario_vehicle(sc)
    vehicle = runtime_vehicle(sc, plant)
    iface = checked_interface(vehicle_interface(interface, dbc, plant), vehicle, controller)
    safety = from_dict(SafetyConfig, dict(sc.safety), source=sc.source, path="safety")
    faults = parse_faults(list(sc.faults), sc.source, iface=iface) if sc.faults else ()
    delay = controller_delay_s(sc, plant)
    config = None if controller == "passive" else resolve_controller_config(
        controller, vehicle=vehicle, delay_s=delay, overrides=dict(sc.controller_overrides), source=sc.source,
        cli_overrides=cli_overrides, cli_source="controller_overrides argument").config
    return RunPlan(scenario=sc, controller=controller,
                   sim=sim_plan(sc, plant, scenario_track(sc, plant), iface, sim_side(faults)),
                   runtime_vehicle=vehicle, controller_delay_s=delay, safety=safety,
                   e2e_windows=e2e_windows(sc, safety, iface), runtime_faults=runtime_side(faults),
                   controller_config=config, cli_overrides=cli_overrides)


def checked_interface(iface: Interface, vehicle: VehicleParams, controller: str) -> Interface:
    """``iface`` checked for ``controller`` and ``vehicle``: every input the controller needs is mapped and every
    output value fits its DBC signal."""
    iface.check_needs(NEEDED_INPUTS.get(controller, MONITORED), f"controller {controller}")
    m = vehicle.motor
    rear = {}
    if vehicle.rear_motor is not None:       # awd: the rear motor's status, demand and request are needed too
        iface.check_needs(REAR_INPUTS, f"drivetrain awd of vehicle {vehicle.name}")
        if "torque_request_rear" not in iface.outputs:
            raise ConfigError(iface.source, "outputs", f"drivetrain awd of vehicle {vehicle.name} needs the output "
                              "torque_request_rear (the rear motor's torque request) mapped to a DBC signal")
        rear = {"torque_request_rear": (vehicle.rear_motor.min_torque_Nm, vehicle.rear_motor.max_torque_Nm)}
    iface.check_output_ranges({
        **rear,
        "torque_request": (m.min_torque_Nm, m.max_torque_Nm), "brake_request": (0.0, vehicle.brakes.max_pressure_bar),
        "mode": (0, max(MODE_NAMES)), "ack_status": (0, max(MODE_NAMES)), "solver_status": (0, SOLVER_FALLBACK),
        "controller_id": (0, CONTROLLER_IDS.get(controller, 15)), "tick_index": (0, READY_TICK)})
    return iface


def e2e_windows(sc: Scenario, safety: SafetyConfig, iface: Interface) -> dict:
    """The safety section's per-message E2E windows over its default window, each a message the runtime receives."""
    received = list(iface.rx_rules("runtime"))
    for name in safety.e2e_messages:
        if name not in received:
            raise ConfigError(sc.source, f"safety.e2e_messages.{name}",
                              f"not a message the runtime receives ({', '.join(received)})")
    return {name: from_dict(E2EWindow, {**dataclasses.asdict(safety.e2e), **keys}, source=sc.source,
                            path=f"safety.e2e_messages.{name}") for name, keys in safety.e2e_messages.items()}


__all__ = ["NodeWiring", "RunOptions", "RunPlan", "SimPlan", "checked_interface", "e2e_windows", "resolve"]
