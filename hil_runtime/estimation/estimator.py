"""Estimator: decoded sensor frames -> vehicle state (V, S, slip, yaw rate, sideslip, ...).

- speed V: the optical sensor's longitudinal velocity when valid, else the mean of the
  undriven wheels' tangential speeds (rear wheels on a front-driven car and vice versa; awd: the
  slowest wheel's); while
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
        # wheels that roll free give the speed without the optical sensor; awd has none: then the
        # slowest wheel (the least slipping under drive) stands in, a lower bound while accelerating
        self.undriven = tuple(i for i in range(4) if i not in vehicle.driven_wheels)
        self.driven = vehicle.driven_wheels
        ch = vehicle.chassis
        # per driven axle: its contact patches' offset from the CoG along the path [m]
        self.driven_axle_offsets_m = tuple(ch.cog_to_front_axle_m if d.axle == "front" else -ch.cog_to_rear_axle_m
                                           for d in vehicle.drives)
        self.friction_truth = friction_truth
        self.friction = FrictionEstimator(vehicle.tyre, vehicle.wheel.radius_m, vehicle.wheel.inertia_kgm2,
                                          vehicle.wheel.rolling_resistance_coeff, self.driven, self.config.friction)
        self._carrier_inertia_kgm2 = tuple(d.motor.inertia_kgm2 * d.driveline.gear_ratio ** 2
                                           + d.driveline.differential_inertia_kgm2 for d in vehicle.drives)
        # per motor: (carrier speed [rad/s], motor torque [Nm]) of the last tick
        self._carrier_prev = [None] * len(vehicle.drives)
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
        self._carrier_prev = [None] * len(self.vehicle.drives)
        self._ax_filtered = None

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
        valid["brake_pressure_bar"] = health("brake_pressure").valid
        rear_motor = len(self.vehicle.drives) > 1
        if rear_motor:
            e.motor_torque_rear_Nm = val("motor_torque_rear")
            e.motor_speed_rear_rpm = val("motor_speed_rear")
            valid["motor_torque_rear_Nm"] = health("motor_torque_rear").valid

        dd = health("driver_torque")
        driver = DriverDemand(motor_torque_Nm=val("driver_torque"), brake_pedal_pct=val("brake_pedal"),
                              steering_wheel_angle_deg=val("steering_wheel_angle"), valid=dd.valid)
        if rear_motor:
            driver.motor_torque_rear_Nm = val("driver_torque_rear")
            driver.valid = dd.valid and health("driver_torque_rear").valid
        e.road_wheel_angle_rad = driver.steering_wheel_angle_deg * DEG / self.vehicle.steering.ratio
        valid["road_wheel_angle_rad"] = health("steering_wheel_angle").valid
        e.valid = valid
        speeds_ok = (health("motor_speed").valid,) + ((health("motor_speed_rear").valid,) if rear_motor else ())
        self._friction(e, dt_s, speeds_ok)
        self.est = e
        return e, driver

    def _friction(self, e: Estimate, dt_s: float, motor_speeds_ok: tuple[bool, ...]) -> None:
        """mu_onboard (the on-board estimate) and mu_current (what the controllers use) of this tick."""
        fe = self.friction
        ok = e.is_valid("speed_mps", "wheel_speed_rad_s", "motor_torque_Nm") and \
            (len(motor_speeds_ok) == 1 or e.is_valid("motor_torque_rear_Nm"))
        if ok:
            fe.update(dt_s, e.speed_mps, e.wheel_speed_rad_s, self._drive_torques_Nm(e, dt_s, motor_speeds_ok),
                      self._loads_N(e, dt_s))
        else:
            self._carrier_prev = [None] * len(self.vehicle.drives)
        e.mu_onboard, e.mu_onboard_identified = fe.mu_min_wheel, fe.identified
        # per driven axle: the lower of its two wheels (fe.mu is in driven-wheel order, two per axle)
        axles = tuple(min(fe.mu[2 * k:2 * k + 2]) for k in range(len(self.driven_axle_offsets_m)))
        if self.friction_truth is not None:      # paper conditions: the road's truth at the driven axle(s)
            axles = tuple(float(min(self.friction_truth(e.distance_m + off))) for off in self.driven_axle_offsets_m)
        e.mu_current_axles = axles
        e.mu_current = e.mu_onboard if self.friction_truth is None else min(axles)

    def _drive_torques_Nm(self, e: Estimate, dt_s: float, motor_speeds_ok: tuple[bool, ...]) -> list[float]:
        """Torque at each driven wheel over the last tick [Nm] (``driven`` order): per axle the side-shaft torque
        of its open differential, (i_g tau_m - J_c dw_c/dt) / 2 with tau_m the tick's mean and dw_c/dt its
        difference (carrier speed from the motor speed, else the axle's wheels' mean), less the brake torque
        opposing the wheel's rotation."""
        veh = self.vehicle
        w = e.wheel_speed_rad_s
        out = []
        taus = (e.motor_torque_Nm, e.motor_torque_rear_Nm)
        speeds = (e.motor_speed_rpm, e.motor_speed_rear_rpm)
        brake_ok = e.is_valid("brake_pressure_bar")
        for k, d in enumerate(veh.drives):
            ig = d.driveline.gear_ratio
            i, j = d.wheels
            wc = speeds[k] * RPM / ig if motor_speeds_ok[k] else 0.5 * (w[i] + w[j])
            prev, self._carrier_prev[k] = self._carrier_prev[k], (wc, taus[k])
            dwc = (wc - prev[0]) / dt_s if prev is not None and dt_s > 0 else 0.0
            tau = 0.5 * (taus[k] + prev[1]) if prev is not None else taus[k]   # over the tick
            side = 0.5 * (ig * tau - self._carrier_inertia_kgm2[k] * dwc)
            per_bar = veh.brakes.front_torque_per_bar_Nm if d.axle == "front" else veh.brakes.rear_torque_per_bar_Nm
            brake = max(e.brake_pressure_bar, 0.0) * per_bar if brake_ok else 0.0
            out += [side - math.copysign(brake, w[n]) if w[n] != 0.0 else side for n in d.wheels]
        return out

    def _loads_N(self, e: Estimate, dt_s: float) -> list[float]:
        """Each driven wheel's load [N]: half its axle's quasi-static load at the filtered measured a_x."""
        ax = e.ax_mps2 if e.is_valid("ax_mps2") else 0.0
        if self._ax_filtered is None:
            self._ax_filtered = ax
        else:
            tau = self.config.friction.load_filter_s
            gain = 1.0 - math.exp(-dt_s / tau) if tau > 0 else 1.0
            self._ax_filtered += gain * (ax - self._ax_filtered)
        front, rear = axle_loads_N(self.vehicle, self._ax_filtered)
        return [0.5 * (front if d.axle == "front" else rear) for d in self.vehicle.drives for _ in d.wheels]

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
