"""The simulated driver's settings (a scenario's ``driver:`` section over the vehicle's values): path
tracking gains, the longitudinal mode and its reference speed; ``sim_ecu.driver`` drives with them.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np


@dataclass(frozen=True)
class SpeedProfile:
    """Reference speed V_ref [m/s] over ``over`` ('s': path distance [m], 't': time [s]),
    linear between breakpoints, held beyond them."""
    breakpoints: tuple[float, ...] = (0.0,)
    speeds_mps: tuple[float, ...] = (10.0,)
    over: Literal["s", "t"] = "s"

    @staticmethod
    def constant(speed_mps: float) -> "SpeedProfile":
        return SpeedProfile((0.0,), (float(speed_mps),), "s")

    def at(self, s_m: float, t_s: float) -> float:
        q = s_m if self.over == "s" else t_s
        return float(np.interp(q, self.breakpoints, self.speeds_mps))

    def validate(self):
        if len(self.breakpoints) != len(self.speeds_mps) or not self.breakpoints:
            return ("speeds_mps", "expected as many speeds as breakpoints (>= 1)")
        if np.any(np.diff(self.breakpoints) <= 0):
            return ("breakpoints", "expected strictly increasing breakpoints")
        return None


@dataclass(frozen=True)
class DriverConfig:
    # vehicle
    wheelbase_m: float = 2.6
    steering_ratio: float = 16.0                 # steering-wheel / road-wheel angle
    max_road_wheel_angle_rad: float = 0.6
    max_road_wheel_rate_rad_s: float = 1.5       # steering rate limit (road wheel)
    understeer_gradient_rad_s2_per_m: float = 0.0  # K_us: delta = L k + K_us a_y [rad per m/s^2]
    # path tracking
    preview_time_s: float = 0.1                  # feed-forward curvature taken V * t ahead ...
    preview_distance_m: float = 0.0              # ... plus this [m]
    kp_lateral_rad_per_m: float = 0.15           # (ISO 3888-2 scenario: 2.4 / 3.6 + sideslip feed-forward,
    ki_lateral_rad_per_ms: float = 0.05          # [rad / (m s)]   tracking < 0.1 m in the ~53 km/h lane
    kp_heading: float = 0.9                      # [rad / rad]     changes, 0.25-0.3 m with these defaults)
    sideslip_feedforward: bool = False           # heading error e_psi + beta_ss (driver_defaults fills the two:)
    sideslip_b_m: float = 0.0                    # [m] b (CoG to rear axle): kinematic beta_ss = k b
    sideslip_v2_s2_per_m: float = 0.0            # [s^2/m] m a / (L C_R): beta_ss = k (b - this V^2)
    lateral_integral_limit_ms: float = 1.0       # |int e dt| <= this [m s]
    lateral_integral_band_m: float = 0.25        # integrate only while |e| < this
    schedule_speed_mps: float = 8.0              # gains scaled down above this speed (0: off)
    projection_window_m: float = 5.0
    # speed control
    mode: Literal["speed_pi", "full_throttle", "hold_then_zero"] = "speed_pi"
    speed_profile: SpeedProfile = field(default_factory=SpeedProfile)
    kp_speed_mps2_per_mps: float = 1.0           # [1/s]
    ki_speed_mps2_per_m: float = 0.3             # [1/s^2]
    speed_integral_limit_m: float = 5.0          # |int (V_ref - V) dt| <= this [m]
    speed_integral_band_mps: float = 1.0         # integrate only while |V_ref - V| < this
    torque_per_mps2_Nm: float = 50.0             # motor torque per m/s^2 (~ m R / gear; awd: x the front share)
    max_motor_torque_Nm: float = 100.0          # fwd, rwd: the motor's; awd: the front motor's
    rear_torque_per_mps2_Nm: float = 0.0         # awd: the rear motor's torque per m/s^2 (0: no rear motor)
    max_rear_motor_torque_Nm: float = 0.0        # awd: the rear motor's maximum
    full_pedal_decel_mps2: float = 8.0           # deceleration at 100 % pedal (for scaling)
    brake_deadband_mps2: float = 0.2             # no brake for demands above -this (coast instead)
    throttle_start_s: float = 0.0                # full_throttle
    release_x_m: float = 0.0                     # hold_then_zero


__all__ = ["DriverConfig", "SpeedProfile"]
