"""Automated driver of the simulated vehicle (paper section 4.3): path tracking + speed control.

(a) Steering: feed-forward from the path curvature at a small preview distance
    delta_ff = atan(L k) + K_us V^2 k  (kinematic + understeer gradient),
    plus feedback delta_fb = -(kp_e e + ki_e int(e) dt + kp_h e_psi) on the lateral error e (left +)
    and heading error e_psi = wrap(yaw - path heading); gains optionally scheduled above
    ``schedule_speed_mps`` (kp_e ~ 1/V^2, kp_h ~ 1/V, keeping the kinematic loop's damping).
    Sideslip feed-forward on the heading reference (``sideslip_b_m``, ``sideslip_v2_s2_per_m``): a
    car on the line has the yaw error -beta, so the feedback uses e_psi + beta_ss with the linear
    steady-state sideslip beta_ss = k (b - m a V^2 / (L C_R)) at the car's curvature k (Kapania and
    Gerdes' feedback-feedforward tracker). Without it the heading term steers out of the turn by
    kp_h beta_ss (ISO 3888-2 at 14 m/s: the car runs 0.1-0.16 m wide after the second turn);
    deviations of beta from beta_ss are still counter-steered (the yaw damping of the feedback).
    Road-wheel angle clipped to the maximum and rate-limited; steering-wheel = ratio * road [deg].
(b) Longitudinal, ``mode``:
    'speed_pi'       PI on (V_ref - V) -> acceleration demand a (integrating only inside a band
                     and when not saturated); a >= 0: motor torque
                     a * torque_per_mps2_Nm (<= max), a < 0: brake pedal -a / full_pedal_decel * 100 %.
    'full_throttle'  0 torque before ``throttle_start_s``, max_motor_torque_Nm from then on.
    'hold_then_zero' speed PI until the car's x >= ``release_x_m`` (ISO 3888-2: X = 0), then zero
                     torque and no brake, for good.
The driver sees the plant's true pose and speed (it is part of the simulator). ``driver_step`` is
a pure function of (config, path, state, t, dt, observation); ``Driver`` only holds the state.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, Optional

import numpy as np

from hil_runtime.track.path import Path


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
    sideslip_feedforward: bool = False           # heading error e_psi + beta_ss (from_vehicle fills the two:)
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
    torque_per_mps2_Nm: float = 50.0             # motor torque per m/s^2 (~ m R / gear)
    max_motor_torque_Nm: float = 100.0
    full_pedal_decel_mps2: float = 8.0           # deceleration at 100 % pedal (for scaling)
    brake_deadband_mps2: float = 0.2             # no brake for demands above -this (coast instead)
    throttle_start_s: float = 0.0                # full_throttle
    release_x_m: float = 0.0                     # hold_then_zero

    @staticmethod
    def from_vehicle(vehicle, **overrides) -> "DriverConfig":
        """Fill the vehicle-dependent fields from a hil_runtime.config.vehicle.VehicleParams, incl. the
        understeer gradient K_us of the feed-forward (linear MF cornering stiffness, static loads)."""
        ch, st, wh = vehicle.chassis, vehicle.steering, vehicle.wheel
        br, mo, dl = vehicle.brakes, vehicle.motor, vehicle.driveline
        from hil_runtime.models.handling import rear_sideslip_gradient, understeer_gradient
        brake_torque_Nm = 2.0 * (br.front_torque_per_bar_Nm + br.rear_torque_per_bar_Nm) * br.max_pressure_bar
        brake_force_N = brake_torque_Nm / wh.radius_m
        base = dict(wheelbase_m=ch.wheelbase_m, steering_ratio=st.ratio,
                    max_road_wheel_angle_rad=math.radians(st.max_road_wheel_angle_deg),
                    understeer_gradient_rad_s2_per_m=float(understeer_gradient(vehicle)),
                    sideslip_b_m=ch.cog_to_rear_axle_m, sideslip_v2_s2_per_m=float(rear_sideslip_gradient(vehicle)),
                    torque_per_mps2_Nm=ch.mass_kg * wh.radius_m / dl.gear_ratio,
                    max_motor_torque_Nm=mo.max_torque_Nm,
                    full_pedal_decel_mps2=brake_force_N / ch.mass_kg)
        base.update(overrides)
        return DriverConfig(**base)


@dataclass(frozen=True)
class DriverObservation:
    """True plant state seen by the driver (track frame, ISO 8855)."""
    x_m: float
    y_m: float
    yaw_rad: float
    speed_mps: float
    yaw_rate_rad_s: float = 0.0


@dataclass(frozen=True)
class DriverState:
    s_m: Optional[float] = None                  # last projection (None: global search next)
    lateral_integral_ms: float = 0.0
    speed_integral_m: float = 0.0
    road_wheel_angle_rad: float = 0.0            # last output (for the rate limit)
    released: bool = False                       # hold_then_zero: past release_x_m


@dataclass(frozen=True)
class DriverCommand:
    road_wheel_angle_rad: float
    steering_wheel_angle_deg: float
    motor_torque_Nm: float                       # driver's motor torque demand (>= 0)
    brake_pedal_pct: float                       # 0..100
    # diagnostics
    s_m: float = 0.0
    lateral_error_m: float = 0.0
    heading_error_rad: float = 0.0
    speed_ref_mps: float = 0.0
    accel_demand_mps2: float = 0.0


def _clip(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


def driver_step(cfg: DriverConfig, path: Path, state: DriverState, t_s: float, dt_s: float,
                obs: DriverObservation) -> tuple[DriverCommand, DriverState]:
    """One driver tick: (command, next state). Deterministic, no side effects."""
    v = max(obs.speed_mps, 0.0)
    proj = path.project(obs.x_m, obs.y_m, s_hint=state.s_m, yaw_rad=obs.yaw_rad,
                        window_m=cfg.projection_window_m)
    s, e, epsi = proj.s_m, proj.lateral_offset_m, proj.heading_error_rad
    if cfg.sideslip_feedforward:
        epsi += float(path.curvature_at(s)) * (cfg.sideslip_b_m - cfg.sideslip_v2_s2_per_m * v * v)   # + beta_ss

    # ---- steering
    k = path.curvature_at(s + cfg.preview_distance_m + cfg.preview_time_s * v)
    delta_ff = math.atan(cfg.wheelbase_m * k) + cfg.understeer_gradient_rad_s2_per_m * v * v * k
    sched = 1.0
    if cfg.schedule_speed_mps > 0.0 and v > cfg.schedule_speed_mps:
        sched = cfg.schedule_speed_mps / v
    i_lat = state.lateral_integral_ms
    if abs(e) < cfg.lateral_integral_band_m:
        i_lat = _clip(i_lat + e * dt_s, -cfg.lateral_integral_limit_ms, cfg.lateral_integral_limit_ms)
    delta_fb = -(cfg.kp_lateral_rad_per_m * sched * sched * e + cfg.ki_lateral_rad_per_ms * sched * sched * i_lat
                 + cfg.kp_heading * sched * epsi)
    delta_max = cfg.max_road_wheel_angle_rad
    delta_cmd = _clip(delta_ff + delta_fb, -delta_max, delta_max)
    if abs(delta_ff + delta_fb) > delta_max and (delta_ff + delta_fb) * e < 0:
        i_lat = state.lateral_integral_ms            # anti-windup: hold the integrator when saturated
    step = cfg.max_road_wheel_rate_rad_s * dt_s
    delta = _clip(delta_cmd, state.road_wheel_angle_rad - step, state.road_wheel_angle_rad + step)

    # ---- longitudinal
    v_ref = cfg.speed_profile.at(s, t_s)
    released = state.released or (cfg.mode == "hold_then_zero" and obs.x_m >= cfg.release_x_m)
    i_spd = state.speed_integral_m
    a_dem = 0.0
    if cfg.mode == "full_throttle":
        torque = cfg.max_motor_torque_Nm if t_s >= cfg.throttle_start_s else 0.0
        pedal = 0.0
    elif released:
        torque, pedal = 0.0, 0.0
    else:
        err = v_ref - v
        i_try = _clip(i_spd + err * dt_s, -cfg.speed_integral_limit_m, cfg.speed_integral_limit_m)
        a_dem = cfg.kp_speed_mps2_per_mps * err + cfg.ki_speed_mps2_per_m * i_try
        torque = a_dem * cfg.torque_per_mps2_Nm if a_dem > 0 else 0.0
        pedal = (-a_dem - cfg.brake_deadband_mps2) / cfg.full_pedal_decel_mps2 * 100.0 \
            if a_dem < -cfg.brake_deadband_mps2 else 0.0
        sat = torque > cfg.max_motor_torque_Nm or pedal > 100.0
        torque = min(torque, cfg.max_motor_torque_Nm)
        pedal = min(pedal, 100.0)
        if abs(err) < cfg.speed_integral_band_mps and not (sat and abs(i_try) > abs(i_spd)):
            i_spd = i_try                             # conditional integration (anti-windup)

    cmd = DriverCommand(
        road_wheel_angle_rad=delta,
        steering_wheel_angle_deg=math.degrees(delta * cfg.steering_ratio),
        motor_torque_Nm=float(torque), brake_pedal_pct=float(pedal),
        s_m=s, lateral_error_m=e, heading_error_rad=epsi, speed_ref_mps=v_ref, accel_demand_mps2=a_dem)
    return cmd, DriverState(s, i_lat, i_spd, delta, released)


class Driver:
    """Stateful wrapper: ``step(t_s, dt_s, obs) -> DriverCommand``; ``reset()``."""

    def __init__(self, cfg: DriverConfig, path: Path, initial_road_wheel_angle_rad: float = 0.0):
        self.cfg, self.path = cfg, path
        self._init = DriverState(road_wheel_angle_rad=initial_road_wheel_angle_rad)
        self.state = self._init

    def reset(self) -> None:
        self.state = self._init

    def step(self, t_s: float, dt_s: float, obs: DriverObservation) -> DriverCommand:
        cmd, self.state = driver_step(self.cfg, self.path, self.state, t_s, dt_s, obs)
        return cmd


__all__ = ["SpeedProfile", "DriverConfig", "DriverObservation", "DriverState", "DriverCommand",
           "driver_step", "Driver"]
