"""The simulated sensors' errors, one at a time: latency in base ticks, quantisation, bias, dropouts per
group, the GPS fix rate and its Gauss-Markov drift, and the realistic defaults a scenario gets."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from hil_runtime.config.loader import ConfigError
from hil_runtime.config.scenario import load_scenario
from hil_runtime.interface import load_interface
from hil_runtime.models.geo import latlon_to_local
from hil_runtime.plan import NodeWiring, resolve
from hil_runtime.scenario_parts import sensor_config
from hil_runtime.harness.lockstep import run_lockstep
from sim_ecu.build import build_sim
from sim_ecu.plant.vehicle_plant import PlantTruth
from hil_runtime.config.sensors import REALISTIC, GpsConfig, SensorConfig, SensorGroups, SensorNoise
from sim_ecu.sensors import Sensors

Z4 = (0.0, 0.0, 0.0, 0.0)
TICK = 0.01


def truth(k: int, **kw) -> PlantTruth:
    """A truth at tick k whose accelerations and position grow with k (so a lag shows as an offset)."""
    base = dict(t_s=k * TICK, x_m=0.5 * k, y_m=0.0, yaw_rad=0.0, vx_mps=10.0, vy_mps=0.0, speed_mps=10.0,
                sideslip_rad=0.0, yaw_rate_rad_s=0.0, ax_mps2=0.1 * k, ay_mps2=0.0, distance_m=0.5 * k,
                wheel_speed_rad_s=(30.0 + k, 30.0, 30.0, 30.0), slip_ratio=Z4, long_slip_kappa=Z4,
                slip_angle_rad=Z4, wheel_load_N=Z4, mu=Z4, fx_N=Z4, fy_N=Z4, motor_torque_Nm=0.0,
                motor_speed_rpm=0.0, motor_torque_request_applied_Nm=0.0, brake_pressure_bar=0.0,
                halfshaft_torque_Nm=(0.0, 0.0), wheel_xy_m=np.zeros((4, 2)))
    base.update(kw)
    return PlantTruth(**base)


def drive(sensors: Sensors, names, ticks: int):
    """{name: [value per tick]} reading every name at every tick, as the sim node does."""
    out = {n: [] for n in names}
    for k in range(ticks):
        tr = truth(k)
        sensors.observe(tr)
        for n in names:
            out[n].append(sensors.value(n, tr))
    return {n: np.array(v) for n, v in out.items()}


def test_latency_is_whole_ticks_of_the_group_only():
    s = Sensors(SensorConfig(latency_s=SensorGroups(imu=0.03)), tick_s=TICK)
    v = drive(s, ["accel_x", "wheel_speed_fl"], 20)
    assert np.allclose(v["accel_x"][3:], 0.1 * np.arange(17))          # the truth 3 ticks earlier
    assert v["accel_x"][0] == 0.0                                       # before the history fills: the oldest
    assert np.array_equal(v["wheel_speed_fl"], 30.0 + np.arange(20))   # another group: no lag


def test_quantisation_and_bias():
    cfg = SensorConfig(bias=SensorNoise(accel_mps2=0.05, rate_deg_s=1.0),
                       resolution=SensorNoise(accel_mps2=0.25, rate_deg_s=0.5))
    s = Sensors(cfg, tick_s=TICK)
    v = drive(s, ["accel_x", "yaw_rate"], 30)
    steps = v["accel_x"] / 0.25
    assert np.allclose(steps, np.round(steps))                          # multiples of the resolution
    assert np.allclose(v["accel_x"], np.round((0.1 * np.arange(30) + 0.05) / 0.25) * 0.25)
    assert np.allclose(v["yaw_rate"], math.radians(1.0))                # 1 deg/s bias, on a 0.5 deg/s grid


def test_dropouts_are_per_group_seeded_and_at_their_rate():
    def dropped(seed):
        s = Sensors(SensorConfig(seed=seed, dropout=SensorGroups(optical=0.2)), tick_s=TICK)
        flags = []
        for k in range(5000):
            s.observe(truth(k))
            flags.append((s.dropped("optical"), s.dropped("imu"), s.dropped(None)))
        return np.array(flags)
    a = dropped(1)
    assert np.array_equal(a, dropped(1)) and not np.array_equal(a, dropped(2))
    assert abs(a[:, 0].mean() - 0.2) < 0.02 and not a[:, 1].any() and not a[:, 2].any()


def test_gps_fix_rate_repeats_the_fix_between_epochs_and_walks_like_gauss_markov():
    cfg = SensorConfig(gps=GpsConfig(fix_rate_hz=5.0, random_walk_m_per_sqrt_s=0.1, random_walk_tau_s=5.0))
    s = Sensors(cfg, tick_s=TICK)
    v = drive(s, ["gps_latitude", "gps_longitude"], 200)
    new = np.flatnonzero(np.diff(v["gps_longitude"]) != 0) + 1
    assert new.tolist() == list(range(20, 200, 20))                    # a new fix every 0.2 s
    # the drift: east error of many fixes; stationary sigma q sqrt(tau / 2), lag-1 correlation exp(-T / tau)
    s = Sensors(cfg, tick_s=TICK)
    err = []
    for i in range(20000):
        tr = truth(0, t_s=0.2 * i)
        s.observe(tr)
        lat, lon = s.value("gps_latitude", tr), s.value("gps_longitude", tr)
        err.append(latlon_to_local(lat, lon, *s.gps_origin_deg)[0] - tr.x_m)
    e = np.array(err[2000:])
    assert np.std(e) == pytest.approx(0.1 * math.sqrt(5.0 / 2.0), rel=0.15)
    assert np.corrcoef(e[:-1], e[1:])[0, 1] == pytest.approx(math.exp(-0.2 / 5.0), abs=0.02)


def test_a_scenario_gets_the_realistic_values_under_its_own_and_bad_keys_are_named():
    cfg = sensor_config(load_scenario("u_turn"))                        # u_turn sets only its seed
    assert cfg.noise.rate_deg_s == REALISTIC["noise"]["rate_deg_s"] and cfg.latency_s.gps == 0.05
    assert cfg.gps.fix_rate_hz == 10.0 and cfg.dropout.optical == 0.005
    own = sensor_config(load_scenario("u_turn", sensors={"noise": {"rate_deg_s": 0.2}}))
    assert own.noise.rate_deg_s == 0.2 and own.noise.accel_mps2 == REALISTIC["noise"]["accel_mps2"]
    assert sensor_config(load_scenario("u_turn", perfect_sensors=True)) == SensorConfig(seed=1)
    with pytest.raises(ConfigError, match=r"u_turn.yaml.*sensors.*dropout.*optical.*expected 0 <= value < 1"):
        build_sim(resolve(load_scenario("u_turn", sensors={"dropout": {"optical": 1.5}})).sim, NodeWiring())
    with pytest.raises(ConfigError, match=r"sensors.*latency_s.*gsp"):
        build_sim(resolve(load_scenario("u_turn", sensors={"latency_s": {"gsp": 0.1}})).sim, NodeWiring())


def test_a_dropped_group_sends_no_frame_that_tick_and_the_sim_counts_it(tmp_path):
    """Through the real lockstep path: the optical sensor's frames missing from the bus log are the
    dropouts the simulator counted; the runtime sees them as gaps, not as errors."""
    import can
    sc = load_scenario("u_turn", duration_s=1.0, sensors={"dropout": {"wheel_speed": 0.0, "imu": 0.0, "optical": 0.3,
                                                                      "gps": 0.0}})
    r = run_lockstep(resolve(replace(sc, v2x={"enabled": False}), "passive"), tmp_path)
    iface = load_interface()
    frame_id = iface.messages[iface.message_of("optical_vx")].frame_id
    dropped = r.summary["sim"]["sensor_dropouts"]
    sent = len({round(m.timestamp, 6) for m in can.LogReader(str(r.files["bus_log"])) if m.arbitration_id == frame_id})
    assert sent + dropped == 100 and 15 <= dropped <= 45
    assert r.summary["runtime"]["frames_rejected"] == 0
