"""Estimator: decoded sensor frames -> vehicle state (V, S, slip, yaw rate, sideslip, ...).

- speed V: the optical sensor's longitudinal velocity when valid, else the mean of the
  undriven wheels' tangential speeds (rear wheels on a front-driven car and vice versa); while
  its frames are briefly missing (held within the E2E window) extrapolated with the measured a_x;
- distance S: integration of V over the base tick (deterministic); where a path and GPS are
  available, the first fix sets S to the GPS position projected onto the path, and every later
  fix corrects S towards it with a small gain;
- slip ratios sigma = (omega R - V) / (omega R), with the smoothed denominator
  (omega R)^2 + e0 so it stays finite at standstill;
- yaw rate, accelerations from the IMU; sideslip from the optical sensor; road-wheel angle
  from the steering-wheel angle and the steering ratio;
- friction under the driven wheels (``estimation.friction``, docs/friction-estimate.md): each driven
  wheel's drive torque from the measured motor torque and speed through the gear and the open
  differential (side torque (i_g tau_m - J_c dw_c/dt) / 2, J_c the carrier inertia) less the brake
  torque, its load from the filtered a_x; ``mu_current`` is that estimate, or, only when the plan
  gives a ``friction_truth`` (paper conditions, the idealised baseline), the road's mu at the
  driven axle's along-path position S + a (front) or S - b (rear).
Each quantity has a validity flag derived from the receive monitor. Inputs are the interface
map's logical signals in runtime units (``interface.inputs.Inputs``); an input the map does not
bind is never valid.
"""
from __future__ import annotations

from dataclasses import dataclass

import math
from typing import Callable

from ..config.scenario import GPS_ORIGIN_DEG
from ..config.vehicle import VehicleParams
from ..interface.inputs import Inputs
from ..models.geo import DEG, latlon_to_local
from ..models.loads import axle_loads_N
from .estimate import DriverDemand, Estimate
from .friction import FrictionEstimateConfig, FrictionEstimator

RPM = 2.0 * math.pi / 60.0   # rad/s per rpm


@dataclass(frozen=True)
class EstimatorConfig:
    slip_denominator_e0_m2ps2: float = 0.01   # e0 in sigma = s omega R / ((omega R)^2 + e0)
    gps_distance_gain: float = 0.2            # share of the GPS distance error corrected per fix
    use_optical_speed: bool = True
    friction: FrictionEstimateConfig = FrictionEstimateConfig()


class Estimator:
    def __init__(self, vehicle: VehicleParams, config: EstimatorConfig | None = None, path=None,
                 initial_distance_m: float = 0.0, gps_origin_deg: tuple[float, float] = GPS_ORIGIN_DEG,
                 friction_truth: Callable | None = None):
        """``friction_truth``: paper conditions only, s [m] (array) -> the road's mu there (the idealised
        baseline: ``mu_current`` is then the truth at the driven wheels, not the on-board estimate)."""
        self.vehicle = vehicle
        self.gps_origin_deg = gps_origin_deg      # (lat, lon) [deg]: the scenario's local frame
        self.config = config or EstimatorConfig()
        self.path = path                      # optional hil_runtime.track Path with project(x, y, s_hint)
        self.radius_m = vehicle.wheel.radius_m
        self.undriven = (2, 3) if vehicle.driveline.driven_axle == "front" else (0, 1)
        self.driven = (0, 1) if vehicle.driveline.driven_axle == "front" else (2, 3)
        ch = vehicle.chassis
        self.driven_axle_offset_m = ch.cog_to_front_axle_m if self.driven == (0, 1) else -ch.cog_to_rear_axle_m
        self.friction_truth = friction_truth
        self.friction = FrictionEstimator(vehicle.tyre, vehicle.wheel.radius_m, vehicle.wheel.inertia_kgm2,
                                          vehicle.wheel.rolling_resistance_coeff, self.driven, self.config.friction)
        d = vehicle.driveline
        self._carrier_inertia_kgm2 = vehicle.motor.inertia_kgm2 * d.gear_ratio ** 2 + d.differential_inertia_kgm2
        self._carrier_prev = None            # (carrier speed [rad/s], motor torque [Nm]) of the last tick
        self._ax_filtered = None             # a_x through the load-transfer filter [m/s^2]
        self.distance_m = initial_distance_m
        self._last_gps_lat = None
        self._gps_locked = False
        self.est = Estimate()

    def reset(self, distance_m: float = 0.0) -> None:
        self.distance_m = distance_m
        self._last_gps_lat = None
        self._gps_locked = False
        self.est = Estimate()
        self.friction.reset()
        self._carrier_prev = self._ax_filtered = None

    def update(self, t_s: float, dt_s: float, inp: Inputs) -> tuple[Estimate, DriverDemand]:
        cfg = self.config
        valid = {}
        e = Estimate(t_s=t_s)
        R = self.radius_m
        val, health = inp.value, inp.health

        wf, wr = health("wheel_speed_fl"), health("wheel_speed_rl")
        wf_ok = wf.valid and health("wheel_speed_fr").valid
        wr_ok = wr.valid and health("wheel_speed_rr").valid
        w = (val("wheel_speed_fl"), val("wheel_speed_fr"), val("wheel_speed_rl"), val("wheel_speed_rr"))
        e.wheel_speed_rad_s = w
        valid["wheel_speed_front"], valid["wheel_speed_rear"] = wf_ok, wr_ok
        valid["wheel_speed_rad_s"] = wf_ok and wr_ok

        opt = health("optical_vx")
        acc = health("accel_x")
        undriven, undriven_ok = (wr, wr_ok) if self.undriven == (2, 3) else (wf, wf_ok)
        if cfg.use_optical_speed and opt.valid:
            e.speed_mps = val("optical_vx") + self._extrapolation(opt, acc, t_s, val("accel_x"))
            valid["speed_mps"] = True
        elif undriven_ok:
            e.speed_mps = (0.5 * (w[self.undriven[0]] + w[self.undriven[1]]) * R
                           + self._extrapolation(undriven, acc, t_s, val("accel_x")))
            valid["speed_mps"] = True
        else:
            e.speed_mps = self.est.speed_mps   # hold the last value, flagged invalid
            valid["speed_mps"] = False
        e.sideslip_rad = val("optical_sideslip")
        valid["sideslip_rad"] = health("optical_sideslip").valid

        # distance: integrate the speed over the tick (a held speed still integrates, flagged)
        self.distance_m += e.speed_mps * dt_s
        self._gps_correction(inp, valid, e)
        e.distance_m = self.distance_m
        valid["distance_m"] = valid["speed_mps"]

        e0 = cfg.slip_denominator_e0_m2ps2
        V = e.speed_mps
        e.slip_ratio = tuple((wi * R - V) * (wi * R) / ((wi * R) ** 2 + e0) for wi in w)
        valid["slip_ratio"] = valid["speed_mps"] and wf_ok and wr_ok

        e.yaw_rate_rad_s = val("yaw_rate")
        e.ax_mps2 = val("accel_x")
        e.ay_mps2 = val("accel_y")
        valid["yaw_rate_rad_s"] = health("yaw_rate").valid
        valid["ax_mps2"] = acc.valid
        valid["ay_mps2"] = health("accel_y").valid

        e.motor_torque_Nm = val("motor_torque")
        e.motor_speed_rpm = val("motor_speed")
        e.brake_pressure_bar = val("brake_pressure")
        valid["motor_torque_Nm"] = health("motor_torque").valid
        valid["brake_pressure_bar"] = health("brake_pressure").valid

        dd = health("driver_torque")
        driver = DriverDemand(motor_torque_Nm=val("driver_torque"), brake_pedal_pct=val("brake_pedal"),
                              steering_wheel_angle_deg=val("steering_wheel_angle"), valid=dd.valid)
        e.road_wheel_angle_rad = driver.steering_wheel_angle_deg * DEG / self.vehicle.steering.ratio
        valid["road_wheel_angle_rad"] = health("steering_wheel_angle").valid
        e.valid = valid
        self._friction(e, dt_s, health("motor_speed").valid)
        self.est = e
        return e, driver

    def _friction(self, e: Estimate, dt_s: float, motor_speed_ok: bool) -> None:
        """mu_onboard (the on-board estimate) and mu_current (what the controllers use) of this tick."""
        fe = self.friction
        ok = e.is_valid("speed_mps", "wheel_speed_rad_s", "motor_torque_Nm")
        if ok:
            fe.update(dt_s, e.speed_mps, e.wheel_speed_rad_s, self._drive_torques_Nm(e, dt_s, motor_speed_ok),
                      self._loads_N(e, dt_s))
        else:
            self._carrier_prev = None
        e.mu_onboard, e.mu_onboard_identified = fe.mu_min_wheel, fe.identified
        e.mu_current = e.mu_onboard
        if self.friction_truth is not None:      # paper conditions: the road's truth at the driven axle
            e.mu_current = float(min(self.friction_truth(e.distance_m + self.driven_axle_offset_m)))

    def _drive_torques_Nm(self, e: Estimate, dt_s: float, motor_speed_ok: bool) -> list[float]:
        """Torque at each driven wheel over the last tick [Nm]: the side-shaft torque of the open differential,
        (i_g tau_m - J_c dw_c/dt) / 2 with tau_m the tick's mean and dw_c/dt its difference (carrier speed from
        the motor speed, else the driven wheels' mean), less the brake torque opposing the wheel's rotation."""
        veh = self.vehicle
        ig = veh.driveline.gear_ratio
        w = e.wheel_speed_rad_s
        wc = e.motor_speed_rpm * RPM / ig if motor_speed_ok else 0.5 * (w[self.driven[0]] + w[self.driven[1]])
        prev, self._carrier_prev = self._carrier_prev, (wc, e.motor_torque_Nm)
        dwc = (wc - prev[0]) / dt_s if prev is not None and dt_s > 0 else 0.0
        tau = 0.5 * (e.motor_torque_Nm + prev[1]) if prev is not None else e.motor_torque_Nm   # over the tick
        side = 0.5 * (ig * tau - self._carrier_inertia_kgm2 * dwc)
        per_bar = veh.brakes.front_torque_per_bar_Nm if self.driven == (0, 1) else veh.brakes.rear_torque_per_bar_Nm
        brake = max(e.brake_pressure_bar, 0.0) * per_bar if e.is_valid("brake_pressure_bar") else 0.0
        return [side - math.copysign(brake, w[i]) if w[i] != 0.0 else side for i in self.driven]

    def _loads_N(self, e: Estimate, dt_s: float) -> list[float]:
        """Each driven wheel's load [N]: half its axle's quasi-static load at the filtered measured a_x."""
        ax = e.ax_mps2 if e.is_valid("ax_mps2") else 0.0
        if self._ax_filtered is None:
            self._ax_filtered = ax
        else:
            tau = self.config.friction.load_filter_s
            self._ax_filtered += (1.0 - math.exp(-dt_s / tau)) * (ax - self._ax_filtered) if tau > 0 else ax - self._ax_filtered
        front, rear = axle_loads_N(self.vehicle, self._ax_filtered)
        axle = front if self.driven == (0, 1) else rear
        return [0.5 * axle] * len(self.driven)

    @staticmethod
    def _extrapolation(src, acc, t_s: float, ax_mps2: float) -> float:
        """Speed change [m/s] since a held speed source's last frame, from the measured a_x (DEGRADED:
        frames briefly missing); 0 while the source is fresh."""
        if not src.held(t_s) or not acc.valid:
            return 0.0
        return ax_mps2 * src.age_s(t_s)

    def _gps_correction(self, inp: Inputs, valid, e: Estimate) -> None:
        fix_ok = inp.value("gps_fix", 2) >= 2 if inp.mapped("gps_fix") else True
        valid["position"] = inp.health("gps_latitude").valid and inp.health("gps_longitude").valid and \
            (inp.health("gps_fix").valid if inp.mapped("gps_fix") else True) and fix_ok
        if not valid["position"]:
            return
        lat, lon = inp.value("gps_latitude"), inp.value("gps_longitude")
        cfg = self.config
        e.x_m, e.y_m = latlon_to_local(lat, lon, *self.gps_origin_deg)
        if self.path is None or lat == self._last_gps_lat:
            return
        self._last_gps_lat = lat
        if not self._gps_locked:
            # first fix: take the map-matched position as it is (the runtime may start while the
            # car is already moving), then blend the integrated speed with each new fix
            self.distance_m = self.path.project(e.x_m, e.y_m)[0]
            self._gps_locked = True
            return
        s_gps = self.path.project(e.x_m, e.y_m, s_hint=self.distance_m)[0]
        self.distance_m += cfg.gps_distance_gain * (s_gps - self.distance_m)
