"""The runtime's logical signals: name, unit, meaning. An interface map binds each to a DBC signal.

``INPUTS`` the runtime receives (the vehicle sends); ``OUTPUTS`` it sends (requests and status);
``LOCKSTEP`` the sync pair of lockstep runs (``tick`` from the simulator, ``ack`` from the runtime).
``range`` is what the runtime puts into an output, checked against the DBC range at start-up:
a fixed (lo, hi); "given" (the composing code passes it: actuator limits, mode and status codes);
"saturate" (clipped to the signal's range).
Drivetrains: ``motor_*``, ``driver_torque`` and ``torque_request*`` are the only motor's (fwd, rwd) or the front
motor's (awd); the ``_rear`` entries (``rear_drive``) are a dual-motor awd vehicle's rear motor. A map may bind
them or not; for a vehicle that is not awd ``vehicle_interface`` leaves their bindings out (nothing is sent),
their shaft conversions (``at:``) use the rear driveline's gear ratio.
"""
from __future__ import annotations

from dataclasses import dataclass

# the runtime's fault flags (safety.gate reports them; RUNTIME_STATUS carries one bit each)
FAULT_FLAGS = ("rx_timeout", "rx_e2e", "bad_value", "solver", "overrun", "bus_error", "lockstep", "config",
               "vehicle_fallback", "controller")


@dataclass(frozen=True)
class Quantity:
    unit: str                    # the runtime's unit ("" = dimensionless or a code)
    meaning: str
    range: tuple | str | None = None   # outputs: (lo, hi), "given" or "saturate"; inputs: None
    shaft: str | None = None     # "motor" or "wheel": where a speed or torque is taken (a map's ``at:``)
    rear_drive: bool = False     # awd's rear motor: bound only for awd vehicles, converted with its gear ratio


_WHEEL = "angular wheel speed, positive forward"
INPUTS: dict[str, Quantity] = {
    "wheel_speed_fl": Quantity("rad/s", f"front-left {_WHEEL}", shaft="wheel"),
    "wheel_speed_fr": Quantity("rad/s", f"front-right {_WHEEL}", shaft="wheel"),
    "wheel_speed_rl": Quantity("rad/s", f"rear-left {_WHEEL}", shaft="wheel"),
    "wheel_speed_rr": Quantity("rad/s", f"rear-right {_WHEEL}", shaft="wheel"),
    "accel_x": Quantity("m/s^2", "longitudinal acceleration at the CoG, forward positive"),
    "accel_y": Quantity("m/s^2", "lateral acceleration at the CoG, left positive"),
    "accel_z": Quantity("m/s^2", "vertical acceleration (simulator only; the runtime ignores it)"),
    "yaw_rate": Quantity("rad/s", "yaw rate, counter-clockwise positive (ISO 8855)"),
    "roll_rate": Quantity("rad/s", "roll rate (simulator only)"),
    "pitch_rate": Quantity("rad/s", "pitch rate (simulator only)"),
    "gps_latitude": Quantity("deg", "GNSS latitude, north positive"),
    "gps_longitude": Quantity("deg", "GNSS longitude, east positive"),
    "gps_fix": Quantity("", "GNSS fix type (0 none, 1 2D, 2 3D, 3 DGPS, 4 RTK float, 5 RTK fixed); >= 2 is used"),
    "gps_satellites": Quantity("", "satellites in view (simulator only)"),
    "gps_speed": Quantity("m/s", "speed over ground"),
    "gps_heading": Quantity("deg", "course over ground, compass (clockwise from north)"),
    "gps_hdop": Quantity("", "horizontal dilution of precision (simulator only)"),
    "optical_vx": Quantity("m/s", "optical sensor longitudinal velocity at the CoG"),
    "optical_vy": Quantity("m/s", "optical sensor lateral velocity at the CoG, left positive"),
    "optical_sideslip": Quantity("rad", "body sideslip angle at the CoG, counter-clockwise positive"),
    "driver_torque": Quantity("Nm", "driver's motor torque demand (motor shaft, pedal map)", shaft="motor"),
    "brake_pedal": Quantity("%", "brake pedal travel"),
    "steering_wheel_angle": Quantity("deg", "steering-wheel angle, left positive"),
    "motor_torque": Quantity("Nm", "actual motor torque (motor shaft)", shaft="motor"),
    "motor_speed": Quantity("rpm", "motor speed", shaft="motor"),
    "brake_pressure": Quantity("bar", "master-cylinder pressure"),
    "motor_fallback": Quantity("", "1 = the motor follows the driver, not the runtime"),
    "brake_fallback": Quantity("", "1 = the brakes follow the driver, not the runtime"),
    "motor_torque_rear": Quantity("Nm", "awd: actual torque of the rear motor (its shaft)", shaft="motor",
                                  rear_drive=True),
    "motor_speed_rear": Quantity("rpm", "awd: rear motor speed", shaft="motor", rear_drive=True),
    "driver_torque_rear": Quantity("Nm", "awd: driver's torque demand to the rear motor (its shaft; the vehicle's "
                                   "pedal map and front/rear split)", shaft="motor", rear_drive=True),
    "motor_fallback_rear": Quantity("", "awd: 1 = the rear motor follows the driver, not the runtime",
                                    rear_drive=True),
    "v2x_patch_id": Quantity("", "V2X friction patch id (a known id replaces the patch)"),
    "v2x_start": Quantity("m", "patch start along the path"),
    "v2x_length": Quantity("m", "patch length (0 removes the patch)"),
    "v2x_mu": Quantity("", "friction coefficient of the patch"),
}

OUTPUTS: dict[str, Quantity] = {
    "torque_request": Quantity("Nm", "motor torque request (motor shaft)", "given", shaft="motor"),
    "torque_request_active": Quantity("", "1 = the controller modified the driver's request", (0, 1)),
    "torque_request_rear": Quantity("Nm", "awd: rear motor torque request (its shaft)", "given", shaft="motor",
                                    rear_drive=True),
    "torque_request_rear_active": Quantity("", "awd: 1 = the controller modified the driver's rear request", (0, 1),
                                           rear_drive=True),
    "brake_request": Quantity("bar", "master-cylinder pressure request", "given"),
    "brake_request_active": Quantity("", "1 = a pressure is requested", (0, 1)),
    "mode": Quantity("", "safety tier (the values of safety.gate MODE_NAMES)", "given"),
    "solver_time": Quantity("us", "wall time of the last controller step (0 in lockstep)", "saturate"),
    "solver_status": Quantity("", "status of the last controller step (nmpc SOLVER_* codes)", "given"),
    "controller_id": Quantity("", "the running controller (registry id; 15 = unknown)", "given"),
    "overrun_count": Quantity("", "scheduler overruns since start", "saturate"),
    **{f"fault_{f}": Quantity("", f"fault flag {f}", (0, 1)) for f in FAULT_FLAGS},
}

LOCKSTEP: dict[str, dict[str, Quantity]] = {
    "tick": {"tick_index": Quantity("", "the simulator finished this tick", "given"),
             "sim_time": Quantity("s", "simulated time of the tick", "saturate")},
    "ack": {"tick_index": Quantity("", "the runtime processed this tick (nodeio.READY_TICK: up, waiting)", "given"),
            "ack_status": Quantity("", "runtime mode after the tick", "given"),
            "frames_received": Quantity("", "frames accepted during the tick", "saturate")},
}

REAR_DRIVE = tuple(n for t in (INPUTS, OUTPUTS) for n, q in t.items() if q.rear_drive)   # awd's rear motor

# inputs the estimator uses for the health of the control path (stale ones make DEGRADED)
MONITORED = ("wheel_speed_fl", "wheel_speed_fr", "wheel_speed_rl", "wheel_speed_rr", "accel_x", "yaw_rate",
             "optical_vx", "driver_torque", "motor_torque", "brake_pressure")

# what an awd vehicle's runtime needs besides a controller's inputs: the rear motor's status and demand
REAR_INPUTS = ("motor_torque_rear", "driver_torque_rear")
