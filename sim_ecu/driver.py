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
    A dual-motor (awd) car's pedal gives each motor its share: the rear one rear_torque_per_mps2_Nm per m/s^2
    (<= max_rear_motor_torque_Nm), full throttle both maxima (``driver_defaults`` splits the wheel torque
    by the vehicle's rear share); with one motor the rear demand is 0.
    'hold_then_zero' speed PI until the car's x >= ``release_x_m`` (ISO 3888-2: X = 0), then zero
                     torque and no brake, for good.
The driver sees the plant's true pose and speed (it is part of the simulator). ``driver_step`` is
a pure function of (config, path, state, t, dt, observation); ``Driver`` only holds the state.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional


from hil_runtime.config.driver import DriverConfig, SpeedProfile
from hil_runtime.track.path import Path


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
    motor_torque_Nm: float                       # driver's motor torque demand (>= 0; awd: the front motor's)
    brake_pedal_pct: float                       # 0..100
    # diagnostics
    s_m: float = 0.0
    lateral_error_m: float = 0.0
    heading_error_rad: float = 0.0
    speed_ref_mps: float = 0.0
    accel_demand_mps2: float = 0.0
    motor_torque_rear_Nm: float = 0.0            # awd: the driver's rear motor torque demand (>= 0)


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
    rear = 0.0
    if cfg.mode == "full_throttle":
        torque = cfg.max_motor_torque_Nm if t_s >= cfg.throttle_start_s else 0.0
        rear = cfg.max_rear_motor_torque_Nm if t_s >= cfg.throttle_start_s else 0.0
        pedal = 0.0
    elif released:
        torque, pedal = 0.0, 0.0
    else:
        err = v_ref - v
        i_try = _clip(i_spd + err * dt_s, -cfg.speed_integral_limit_m, cfg.speed_integral_limit_m)
        a_dem = cfg.kp_speed_mps2_per_mps * err + cfg.ki_speed_mps2_per_m * i_try
        torque = a_dem * cfg.torque_per_mps2_Nm if a_dem > 0 else 0.0
        rear = a_dem * cfg.rear_torque_per_mps2_Nm if a_dem > 0 else 0.0
        pedal = (-a_dem - cfg.brake_deadband_mps2) / cfg.full_pedal_decel_mps2 * 100.0 \
            if a_dem < -cfg.brake_deadband_mps2 else 0.0
        sat = torque > cfg.max_motor_torque_Nm or pedal > 100.0 or rear > cfg.max_rear_motor_torque_Nm
        torque = min(torque, cfg.max_motor_torque_Nm)
        rear = min(rear, cfg.max_rear_motor_torque_Nm)
        pedal = min(pedal, 100.0)
        if abs(err) < cfg.speed_integral_band_mps and not (sat and abs(i_try) > abs(i_spd)):
            i_spd = i_try                             # conditional integration (anti-windup)

    cmd = DriverCommand(
        road_wheel_angle_rad=delta,
        steering_wheel_angle_deg=math.degrees(delta * cfg.steering_ratio),
        motor_torque_Nm=float(torque), brake_pedal_pct=float(pedal),
        s_m=s, lateral_error_m=e, heading_error_rad=epsi, speed_ref_mps=v_ref, accel_demand_mps2=a_dem,
        motor_torque_rear_Nm=float(rear))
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
