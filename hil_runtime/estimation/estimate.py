"""The estimator's output: what every controller sees about the vehicle, each with a validity flag."""
from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class Estimate:
    """Vehicle state estimate at one tick. SI units; wheel tuples are ordered FL, FR, RL, RR."""
    t_s: float = 0.0
    speed_mps: float = 0.0               # V, longitudinal speed of the CoG
    distance_m: float = 0.0              # S, travelled distance along the path
    wheel_speed_rad_s: tuple = (0.0, 0.0, 0.0, 0.0)
    slip_ratio: tuple = (0.0, 0.0, 0.0, 0.0)   # sigma = (omega R - V) / (omega R), regularised
    yaw_rate_rad_s: float = 0.0
    sideslip_rad: float = 0.0            # beta at the CoG
    ax_mps2: float = 0.0
    ay_mps2: float = 0.0
    road_wheel_angle_rad: float = 0.0    # from the steering-wheel angle / steering ratio
    motor_torque_Nm: float = 0.0         # actual, from MOTOR_STATUS (awd: the front motor)
    motor_speed_rpm: float = 0.0
    motor_torque_rear_Nm: float = 0.0    # awd: the rear motor's actual torque (MOTOR_STATUS_REAR)
    motor_speed_rear_rpm: float = 0.0
    brake_pressure_bar: float = 0.0      # actual master-cylinder pressure
    x_m: float = 0.0                     # position in the local track frame (from GPS), if known
    y_m: float = 0.0
    mu_onboard: float = 1.0              # on-board friction estimate, lowest driven wheel (estimation.friction)
    mu_onboard_identified: bool = False  # the tyres have been excited enough to move it from its prior
    mu_current: float = 1.0              # current friction at the driven wheels the controllers use: mu_onboard,
    #                                      or in paper conditions the road's true mu there (the idealised baseline)
    mu_current_axles: tuple = ()         # the same per driven axle (vehicle.drives order; awd: front, rear)
    valid: dict = field(default_factory=dict)  # name -> bool, e.g. valid["speed_mps"]

    def is_valid(self, *names: str) -> bool:
        return all(self.valid.get(n, False) for n in names)


@dataclass
class DriverDemand:
    """The driver's request (from DRIVER_DEMAND)."""
    motor_torque_Nm: float = 0.0         # tau_m,driver (motor side); awd: the front motor's share
    motor_torque_rear_Nm: float = 0.0    # awd: the rear motor's share of the driver's demand (the car's split)
    brake_pedal_pct: float = 0.0
    steering_wheel_angle_deg: float = 0.0
    valid: bool = False
