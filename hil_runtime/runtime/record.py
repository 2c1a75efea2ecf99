"""The runtime's per-tick record: one row per tick, the one schema that ``runtime_trace.arrows`` stores and
the recorder shows (it reads these columns, never the estimator or the gate directly).

``COLUMNS``: name -> what it is, with its unit. Controller diagnostics follow as ``info_<key>``
(``ControlOutput.info``). Wall-clock figures (solver time, slack) stay out: the trace of a lockstep
run is bit-reproducible.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

from ..control.base import SOLVER_NOT_RUN, ControlOutput
from ..estimation.estimate import DriverDemand, Estimate
from ..safety.gate import FAULTS

WHEELS = ("FL", "FR", "RL", "RR")
NAN = float("nan")

COLUMNS: dict[str, str] = {
    "tick": "tick index k [-]",
    "t_s": "tick time k * tick_s [s]",
    "speed_mps": "estimated vehicle speed V [m/s]",
    "distance_m": "estimated distance along the path S [m]",
    "x_m": "estimated position east of the scenario's GPS origin [m]",
    "y_m": "estimated position north of the scenario's GPS origin [m]",
    **{f"slip_ratio_{w}": f"estimated slip ratio {w} [-]" for w in WHEELS},
    **{f"wheel_speed_{w}_rad_s": f"measured wheel speed {w} [rad/s]" for w in WHEELS},
    "yaw_rate_rad_s": "measured yaw rate [rad/s]",
    "sideslip_rad": "estimated sideslip beta [rad]",
    "ax_mps2": "measured longitudinal acceleration [m/s^2]",
    "ay_mps2": "measured lateral acceleration [m/s^2]",
    "road_wheel_angle_rad": "driver's road-wheel angle [rad]",
    "motor_torque_actual_Nm": "motor torque the vehicle reports [Nm]",
    "brake_pressure_actual_bar": "brake pressure the vehicle reports [bar]",
    "driver_torque_Nm": "driver's motor torque demand [Nm]",
    "driver_brake_pedal_pct": "driver's brake pedal [%]",
    "controller_torque_Nm": "the controller's torque before the safety gate (NaN: none) [Nm]",
    "controller_brake_bar": "the controller's brake pressure before the safety gate (NaN: none) [bar]",
    "torque_request_Nm": "motor torque request sent [Nm]",
    "brake_request_bar": "brake pressure request sent [bar]",
    "mode": "safety mode (RUNTIME_STATUS RuntimeMode) [-]",
    "solver_status": "controller status (control.base SOLVER_*) [-]",
    "inputs_valid": "every estimator input valid [0/1]",
    "inputs_fresh": "every monitored input fresh [0/1]",
    "fault_bits": "active faults, bit i = safety.gate.FAULTS[i] [-]",
    "mu_here": "friction the runtime's map gives at S (NaN: no map) [-]",
    "mu_onboard": "on-board friction estimate, lowest over the driven wheels (estimation.friction) [-]",
    "mu_onboard_identified": "the on-board friction estimate has left its prior [0/1]",
    "mu_current": "current friction the controllers use: mu_onboard, or the road's truth in paper conditions [-]",
}
# an awd vehicle's rear motor: after COLUMNS (one-motor traces do not have them)
REAR_COLUMNS: dict[str, str] = {
    "motor_torque_rear_actual_Nm": "rear motor's actual torque (MOTOR_STATUS_REAR) [Nm]",
    "driver_torque_rear_Nm": "driver's demand to the rear motor (the vehicle's split) [Nm]",
    "controller_torque_rear_Nm": "the controller's rear-motor torque before the safety gate (NaN: none) [Nm]",
    "torque_request_rear_Nm": "rear motor torque request sent [Nm]",
}


def _finite_or_nan(x: float) -> float:
    return x if math.isfinite(x) else NAN


def tick_record(k: int, t: float, est: Estimate, driver: DriverDemand, out: ControlOutput | None, res,
                inputs_fresh: bool, mu_here: float, rear: bool = False) -> dict[str, float]:
    """The row of tick ``k``: the ``COLUMNS`` in their order, ``REAR_COLUMNS`` when ``rear`` (awd), then
    ``info_<key>`` of ``out``. ``res`` is the safety gate's result of the tick."""
    row = {"tick": k, "t_s": t, "speed_mps": est.speed_mps, "distance_m": est.distance_m,
           "x_m": est.x_m, "y_m": est.y_m}
    for i, w in enumerate(WHEELS):
        row[f"slip_ratio_{w}"] = est.slip_ratio[i]
    for i, w in enumerate(WHEELS):
        row[f"wheel_speed_{w}_rad_s"] = est.wheel_speed_rad_s[i]
    row.update(yaw_rate_rad_s=est.yaw_rate_rad_s, sideslip_rad=est.sideslip_rad, ax_mps2=est.ax_mps2,
               ay_mps2=est.ay_mps2, road_wheel_angle_rad=est.road_wheel_angle_rad,
               motor_torque_actual_Nm=est.motor_torque_Nm, brake_pressure_actual_bar=est.brake_pressure_bar,
               driver_torque_Nm=driver.motor_torque_Nm, driver_brake_pedal_pct=driver.brake_pedal_pct,
               controller_torque_Nm=_finite_or_nan(out.motor_torque_Nm) if out is not None else NAN,
               controller_brake_bar=_finite_or_nan(out.brake_pressure_bar) if out is not None else NAN,
               torque_request_Nm=res.motor_torque_Nm, brake_request_bar=res.brake_pressure_bar,
               mode=res.mode, solver_status=out.solver_status if out is not None else SOLVER_NOT_RUN,
               inputs_valid=all(est.valid.values()), inputs_fresh=inputs_fresh,
               fault_bits=sum(1 << i for i, f in enumerate(FAULTS) if res.faults[f]),
               mu_here=mu_here, mu_onboard=est.mu_onboard, mu_onboard_identified=est.mu_onboard_identified,
               mu_current=est.mu_current)
    if rear:
        row.update(motor_torque_rear_actual_Nm=est.motor_torque_rear_Nm,
                   driver_torque_rear_Nm=driver.motor_torque_rear_Nm,
                   controller_torque_rear_Nm=_finite_or_nan(out.motor_torque_rear_Nm) if out is not None else NAN,
                   torque_request_rear_Nm=res.motor_torque_rear_Nm)
    if out is not None:
        for key, value in out.info.items():
            row[f"info_{key}"] = value
    return row


@dataclass(frozen=True)
class RecorderStatic:
    """What the recorder needs of the interface, once: the status messages (outputs carrying ``mode``,
    their flags are discrete), each message's own protection signals (counter, CRC: not shown as rx
    payload) and the lockstep ack message (not shown as tx)."""
    status_messages: tuple[str, ...] = ()
    protection_signals: Mapping[str, tuple[str, ...]] = field(default_factory=dict)  # message -> counter/CRC
    ack: str | None = None

    @classmethod
    def of(cls, iface) -> RecorderStatic:
        return cls(status_messages=tuple(m.name for m in iface.messages.values()
                                         if m.role == "output" and any(b.logical == "mode" for b in m.bindings)),
                   protection_signals={n: m.protection.own_signals for n, m in iface.messages.items()},
                   ack=iface.ack.name if iface.ack else None)


@dataclass(frozen=True, slots=True)
class RecorderTick:
    """What the recorder shows of one tick: the trace ``row`` (``COLUMNS``), the
    wall-clock figures the trace leaves out, and read-only references to this tick's objects (not copied:
    the recorder reads them during the call and keeps nothing).

    est_valid: estimator input name -> valid; faults: gate fault -> active; info / prediction: the
    controller's diagnostics and predicted horizon (``ControlOutput``); driver_torque_Nm: for the
    horizon curves; solver_time_s / slack_s: wall clock of this tick (slack NaN: not real time);
    prev_tick_exec_s: execution time of the previous tick (None: none yet); overruns: count so far;
    monitor_*: the receive monitor's figures (health: message -> MessageHealth, referenced);
    last_tx: message -> values last sent (referenced); friction: the runtime's friction map (None: none),
    referenced for the lookup under the front axle."""
    t_s: float
    row: Mapping[str, float]
    est_valid: Mapping[str, bool]
    faults: Mapping[str, bool]
    info: Mapping
    prediction: Mapping | None
    driver_torque_Nm: float
    solver_time_s: float
    slack_s: float
    prev_tick_exec_s: float | None
    overruns: int
    monitor_all_valid: bool
    monitor_rejected: int
    monitor_totals: Mapping[str, int]
    health: Mapping
    last_tx: Mapping[str, Mapping]
    friction: object = None


__all__ = ["COLUMNS", "WHEELS", "RecorderStatic", "RecorderTick", "tick_record"]
