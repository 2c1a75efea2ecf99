"""Automated driver (sim_ecu/driver.py): closed loop with a kinematic bicycle written here, and
(if available) with the real plant (sim_ecu.plant.VehiclePlant)."""
import math
from dataclasses import replace
from pathlib import Path as FsPath

import numpy as np
import pytest

from hil_runtime.track.courses import straight, u_turn
from hil_runtime.track.judge import judge
from hil_runtime.config.driver import DriverConfig, SpeedProfile
from hil_runtime.scenario_parts import driver_defaults
from sim_ecu.driver import Driver, DriverObservation

REPO = FsPath(__file__).resolve().parents[1]
G = 9.81


def kinematic_run(cfg, path, v0, T, dt=0.01, steer_lag_s=0.0, steer_bias_rad=0.0, x0=0.0, y0=0.0, yaw0=0.0):
    """Kinematic bicycle + point-mass longitudinal model. The longitudinal model uses the driver's
    own scaling (torque_per_mps2_Nm, full_pedal_decel) and 1.5 % rolling resistance. Logged
    states are the ones the driver saw when it issued the logged command."""
    d = Driver(cfg, path)
    L = cfg.wheelbase_m
    x, y, psi, v, delta = x0, y0, yaw0, v0, 0.0
    log = {k: [] for k in ("t", "x", "y", "yaw", "v", "e", "s", "tq", "brk", "delta")}
    for i in range(int(round(T / dt))):
        t = i * dt
        cmd = d.step(t, dt, DriverObservation(x, y, psi, v, v * math.tan(delta) / L))
        for k, val in zip(log, (t, x, y, psi, v, cmd.lateral_error_m, cmd.s_m, cmd.motor_torque_Nm,
                                cmd.brake_pedal_pct, cmd.road_wheel_angle_rad)):
            log[k].append(val)
        target = cmd.road_wheel_angle_rad + steer_bias_rad
        delta += (target - delta) * (min(1.0, dt / steer_lag_s) if steer_lag_s else 1.0)
        a = cmd.motor_torque_Nm / cfg.torque_per_mps2_Nm - cmd.brake_pedal_pct / 100 * cfg.full_pedal_decel_mps2 \
            - 0.015 * G * (v > 0)
        v = max(0.0, v + a * dt)
        x += v * math.cos(psi) * dt
        y += v * math.sin(psi) * dt
        psi += v * math.tan(delta) / L * dt
        if cmd.s_m > path.length_m:
            break
    return {k: np.array(v) for k, v in log.items()}


def twizy_like(**kw):
    base = dict(wheelbase_m=1.686, steering_ratio=15.0, max_road_wheel_angle_rad=math.radians(35),
                torque_per_mps2_Nm=549 * 0.28 / 9.23, max_motor_torque_Nm=57.0, full_pedal_decel_mps2=8.0)
    base.update(kw)
    return DriverConfig(**base)


@pytest.mark.parametrize("speed, lag", [(8.0, 0.0), (8.0, 0.1), (11.0, 0.05)])
def test_tracks_u_turn_within_0p3_m(speed, lag):
    tr = u_turn()
    cfg = twizy_like(speed_profile=SpeedProfile.constant(speed), max_motor_torque_Nm=200.0)
    log = kinematic_run(cfg, tr.path, speed, T=15.0, steer_lag_s=lag)
    assert log["s"][-1] > tr.path.length_m                    # drove the whole path
    assert np.abs(log["e"]).max() < 0.3
    assert np.abs(log["v"] - speed).max() < 0.3
    r = judge(tr, log["x"], log["y"], log["yaw"], 2.34, 1.24)
    assert not r.left_lane and r.max_lateral_deviation_m < 0.3
    # steering: in the arc the road-wheel angle is about atan(L / R)
    in_arc = (log["s"] > tr.markers["arc_start"] + 8) & (log["s"] < tr.markers["arc_end"] - 3)
    assert np.median(log["delta"][in_arc]) == pytest.approx(math.atan(1.686 / 10.0), abs=0.02)


def test_recovers_from_initial_offset_and_is_deterministic():
    tr = straight(120.0)
    cfg = twizy_like(speed_profile=SpeedProfile.constant(10.0))
    a = kinematic_run(cfg, tr.path, 10.0, T=8.0, y0=1.0, yaw0=0.05)
    b = kinematic_run(cfg, tr.path, 10.0, T=8.0, y0=1.0, yaw0=0.05)
    np.testing.assert_array_equal(a["y"], b["y"])
    assert abs(a["e"][-1]) < 0.02                        # converged
    assert a["e"].min() > -0.1                           # little overshoot
    # a steering bias (e.g. misalignment) is removed by the integral term, not left as an offset
    c = kinematic_run(cfg, tr.path, 10.0, T=12.0, steer_bias_rad=0.01)
    p_only = kinematic_run(replace(cfg, ki_lateral_rad_per_ms=0.0), tr.path, 10.0, T=12.0, steer_bias_rad=0.01)
    assert abs(p_only["e"][-1]) > 0.05                   # P-only: a steady offset
    assert abs(c["e"][-1]) < 0.01


def test_speed_pi_reaches_and_holds_target():
    tr = straight(400.0)
    cfg = twizy_like(speed_profile=SpeedProfile.constant(50 / 3.6))   # paper: 20 -> 50 km/h target
    log = kinematic_run(cfg, tr.path, 20 / 3.6, T=25.0)
    v, t = log["v"], log["t"]
    assert v[t > 15].min() > 50 / 3.6 - 0.1 and v[t > 15].max() < 50 / 3.6 + 0.1
    assert log["tq"].max() == pytest.approx(57.0)       # saturated while accelerating
    assert v.max() < 50 / 3.6 + 0.3                      # anti-windup: little overshoot
    # slowing down uses the friction brake, and no motor torque meanwhile
    cfg2 = twizy_like(speed_profile=SpeedProfile((0.0, 20.0), (15.0, 8.0), "s"))
    log2 = kinematic_run(cfg2, tr.path, 15.0, T=10.0)
    braking = log2["brk"] > 0
    assert braking.any() and np.all(log2["tq"][braking] == 0.0)
    assert log2["v"][-1] == pytest.approx(8.0, abs=0.15)


def test_pedal_profiles():
    tr = straight(400.0)
    cfg = twizy_like(mode="full_throttle", throttle_start_s=1.0)
    log = kinematic_run(cfg, tr.path, 0.0, T=3.0)
    assert np.all(log["tq"][log["t"] < 1.0] == 0.0) and np.all(log["tq"][log["t"] >= 1.0] == 57.0)
    # ISO style: hold speed until x = 0, then zero torque demand (and no brake) for good
    cfg = twizy_like(mode="hold_then_zero", release_x_m=0.0, speed_profile=SpeedProfile.constant(12.0))
    log = kinematic_run(cfg, tr.path, 11.0, T=8.0, x0=-50.0)
    before, after = log["x"] < 0.0, log["x"] >= 0.0
    assert log["tq"][before].max() > 0.0 and log["v"][before][-1] == pytest.approx(12.0, abs=0.2)
    assert np.all(log["tq"][after] == 0.0) and np.all(log["brk"][after] == 0.0)


def test_steering_outputs_ratio_and_clip():
    tr = straight(50.0)
    cfg = twizy_like(max_road_wheel_rate_rad_s=100.0)
    d = Driver(cfg, tr.path)
    cmd = d.step(0.0, 0.01, DriverObservation(5.0, -5.0, 0.0, 5.0))     # far right: steer hard left
    assert cmd.road_wheel_angle_rad == pytest.approx(math.radians(35))
    assert cmd.steering_wheel_angle_deg == pytest.approx(35 * 15.0)
    d.reset()
    cmd = d.step(0.0, 0.01, DriverObservation(5.0, 0.2, 0.0, 5.0))      # 0.2 m left: steer right
    assert cmd.road_wheel_angle_rad < 0 and cmd.lateral_error_m == pytest.approx(0.2)


@pytest.mark.slow
def test_u_turn_with_real_plant_low_speed():
    from hil_runtime.config.vehicle import load_vehicle
    from sim_ecu.plant.vehicle_plant import PlantStart, VehiclePlant
    veh = load_vehicle(REPO / "configs/vehicles/zebra_twizy.yaml")
    tr = u_turn()
    cfg = driver_defaults(veh, speed_profile=SpeedProfile.constant(8.0), preview_time_s=0.2)
    plant = VehiclePlant(veh, start=PlantStart(speed_mps=8.0))           # mu = 1
    d = Driver(cfg, tr.path)
    dt = 0.01
    xs, ys, yaws, es, vs = [], [], [], [], []
    for i in range(1300):
        tru = plant.truth
        cmd = d.step(i * dt, dt, DriverObservation(tru.x_m, tru.y_m, tru.yaw_rad, tru.speed_mps, tru.yaw_rate_rad_s))
        # pedal 100 % = max_pressure_bar (the mapping scenario_parts.driver_defaults assumes)
        plant.advance(dt, cmd.motor_torque_Nm, cmd.brake_pedal_pct / 100.0 * veh.brakes.max_pressure_bar,
                      cmd.road_wheel_angle_rad)
        xs.append(tru.x_m); ys.append(tru.y_m); yaws.append(tru.yaw_rad); es.append(cmd.lateral_error_m)
        vs.append(tru.speed_mps)
        if cmd.s_m > tr.path.length_m - 1.0:
            break
    assert cmd.s_m > tr.path.length_m - 1.0
    assert np.abs(es).max() < 0.3
    assert np.abs(np.array(vs[200:]) - 8.0).max() < 0.5
    r = judge(tr, np.array(xs), np.array(ys), np.array(yaws), 2.34, veh.chassis.width_m)
    assert not r.left_lane
