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
  from the steering-wheel angle and the steering ratio.
Each quantity has a validity flag derived from the receive monitor. Inputs are the interface
map's logical signals in runtime units (``interface.inputs.Inputs``); an input the map does not
bind is never valid.
"""
from __future__ import annotations

from dataclasses import dataclass

from ..config.scenario import GPS_ORIGIN_DEG
from ..config.vehicle import VehicleParams
from ..interface.inputs import Inputs
from ..models.geo import DEG, latlon_to_local
from .estimate import DriverDemand, Estimate


@dataclass(frozen=True)
class EstimatorConfig:
    slip_denominator_e0_m2ps2: float = 0.01   # e0 in sigma = s omega R / ((omega R)^2 + e0)
    gps_distance_gain: float = 0.2            # share of the GPS distance error corrected per fix
    use_optical_speed: bool = True


class Estimator:
    def __init__(self, vehicle: VehicleParams, config: EstimatorConfig | None = None, path=None,
                 initial_distance_m: float = 0.0, gps_origin_deg: tuple[float, float] = GPS_ORIGIN_DEG):
        self.vehicle = vehicle
        self.gps_origin_deg = gps_origin_deg      # (lat, lon) [deg]: the scenario's local frame
        self.config = config or EstimatorConfig()
        self.path = path                      # optional hil_runtime.track Path with project(x, y, s_hint)
        self.radius_m = vehicle.wheel.radius_m
        # wheels that roll free give the speed without the optical sensor; awd has none: then the
        # slowest wheel (the least slipping under drive) stands in, a lower bound while accelerating
        self.undriven = tuple(i for i in range(4) if i not in vehicle.driven_wheels)
        self.distance_m = initial_distance_m
        self._last_gps_lat = None
        self._gps_locked = False
        self.est = Estimate()

    def reset(self, distance_m: float = 0.0) -> None:
        self.distance_m = distance_m
        self._last_gps_lat = None
        self._gps_locked = False
        self.est = Estimate()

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
        undriven, undriven_ok = (wr, wr_ok) if self.undriven == (2, 3) else \
            (wf, wf_ok) if self.undriven == (0, 1) else (wf, wf_ok and wr_ok)
        if cfg.use_optical_speed and opt.valid:
            e.speed_mps = val("optical_vx") + self._extrapolation(opt, acc, t_s, val("accel_x"))
            valid["speed_mps"] = True
        elif undriven_ok:
            wheel_v = 0.5 * (w[self.undriven[0]] + w[self.undriven[1]]) * R if self.undriven else min(w) * R
            e.speed_mps = wheel_v + self._extrapolation(undriven, acc, t_s, val("accel_x"))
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
        if len(self.vehicle.drives) > 1:
            e.motor_torque_rear_Nm = val("motor_torque_rear")
            e.motor_speed_rear_rpm = val("motor_speed_rear")
            valid["motor_torque_rear_Nm"] = health("motor_torque_rear").valid
        valid["brake_pressure_bar"] = health("brake_pressure").valid

        dd = health("driver_torque")
        driver = DriverDemand(motor_torque_Nm=val("driver_torque"), brake_pedal_pct=val("brake_pedal"),
                              steering_wheel_angle_deg=val("steering_wheel_angle"), valid=dd.valid)
        if len(self.vehicle.drives) > 1:
            driver.motor_torque_rear_Nm = val("driver_torque_rear")
            driver.valid = dd.valid and health("driver_torque_rear").valid
        e.road_wheel_angle_rad = driver.steering_wheel_angle_deg * DEG / self.vehicle.steering.ratio
        valid["road_wheel_angle_rad"] = health("steering_wheel_angle").valid
        e.valid = valid
        self.est = e
        return e, driver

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
