"""Drivetrains on the vehicle side: the dual-motor (awd) plant drives both axles, each motor with its own delay;
a rear-driven car through the real lockstep path; the simulated ECU's rear-motor frames on a virtual bus, decoded
with cantools against the truth; the one-motor (fwd) bus logs unchanged."""
from __future__ import annotations

import dataclasses
import hashlib
from pathlib import Path

import can
import cantools
import numpy as np
import pytest

from hil_runtime.config.driver import SpeedProfile
from hil_runtime.config.loader import ConfigError
from hil_runtime.config.scenario import load_scenario
from hil_runtime.config.vehicle import load_vehicle
from hil_runtime.harness.lockstep import run_lockstep
from hil_runtime.interface import load_interface, vehicle_interface
from hil_runtime.plan import NodeWiring, RunOptions, resolve
from hil_runtime.scenario_parts import driver_defaults
from hil_runtime.track.courses import straight
from sim_ecu.build import build_sim
from sim_ecu.driver import DriverObservation, DriverState, driver_step
from sim_ecu.plant import dynamics as dyn
from sim_ecu.plant.vehicle_plant import PlantStart, VehiclePlant

ROOT = Path(__file__).resolve().parents[1]
KEY = bytes(range(16))
# sha256(bus.log)[:16] of the one-motor reference runs before drivetrains (main 40b0eeb); mu_step pre_nmpc since
# the traction NMPC's ros2 variant (issue 31; the RK4-only run, implicit_substeps: 0, still gives 5d146df54b781591)
REFERENCE_BUS_LOGS = {("mu_step", "passive"): "f4209204dbacbbad", ("mu_step", "pre_nmpc"): "854d304888e358a6",
                      ("u_turn", "dt_nmpc"): "09fb6a1d2cd1142a"}


@pytest.fixture(scope="module")
def awd():
    return load_vehicle(ROOT / "configs/vehicles/tesla_model3_awd.yaml")


def _drive(plant: VehiclePlant, seconds: float, front: float, rear: float, tick: float = 0.01) -> list:
    out = []
    for _ in range(round(seconds / tick)):
        plant.advance(tick, front, 0.0, 0.0, rear_motor_torque_request_Nm=rear)
        out.append(plant.truth)
    return out


def test_state_layouts_one_motor_unchanged_awd_appended(awd):
    tell = load_vehicle(ROOT / "configs/vehicles/tell_ev.yaml")
    rwd = load_vehicle(ROOT / "configs/vehicles/tesla_model3_rwd.yaml")
    for v in (tell, rwd):
        assert (dyn.nx(v), dyn.nu(v), len(dyn.output_names(v))) == (26, 7, len(dyn.OUTPUT_NAMES))
    assert (dyn.nx(awd), dyn.nu(awd)) == (30, 8)
    assert dyn.output_names(awd)[-4:] == ("tau_motor_rear", "T_hs_RL", "T_hs_RR", "tau_cmd_rear")
    assert rwd.driven_wheels == (2, 3) and awd.driven_wheels == (0, 1, 2, 3)
    assert awd.rear_share == pytest.approx(400 * 9.04 / (220 * 9.04 + 400 * 9.04))
    with pytest.raises(ValueError, match="rear motor torque request.*rwd"):
        VehiclePlant(rwd, compile=False).advance(0.01, 0.0, 0.0, 0.0, rear_motor_torque_request_Nm=10.0)


def test_awd_drives_both_axles_through_their_own_gears(awd):
    plant = VehiclePlant(awd, start=PlantStart(speed_mps=5.0), pure_delay_s=0.0)
    tr = _drive(plant, 0.5, 150.0, 300.0)[-1]
    # each motor reaches its request; each axle's half-shafts carry half its motor torque x its gear (+- inertia)
    assert tr.motor_torque_Nm == pytest.approx(150.0, abs=0.5)
    assert tr.motor_torque_rear_Nm == pytest.approx(300.0, abs=0.5)
    i_f, i_r = awd.driveline.gear_ratio, awd.rear_driveline.gear_ratio
    for t_hs in tr.halfshaft_torque_Nm:
        assert 0.9 * 150 * i_f / 2 < t_hs < 150 * i_f / 2
    for t_hs in tr.halfshaft_torque_rear_Nm:
        assert 0.9 * 300 * i_r / 2 < t_hs < 300 * i_r / 2
    assert all(f > 500.0 for f in tr.fx_N)                     # all four tyres push
    assert tr.fx_N[2] > 1.5 * tr.fx_N[0]                       # the rear twice the front's torque
    rear_wheels_rpm = (tr.wheel_speed_rad_s[2] + tr.wheel_speed_rad_s[3]) / 2 * 30 / np.pi
    assert tr.motor_speed_rear_rpm == pytest.approx(rear_wheels_rpm * i_r, rel=1e-3)   # carrier = mean side speed


def test_a_rear_request_turns_only_the_rear_wheels(awd):
    slippery = lambda xy: np.full(4, 0.2)                      # noqa: E731 - the rear spins, the front rolls
    plant = VehiclePlant(awd, start=PlantStart(speed_mps=3.0), pure_delay_s=0.0, friction=slippery)
    tr = _drive(plant, 1.0, 0.0, 300.0)[-1]
    assert max(abs(t) for t in tr.halfshaft_torque_Nm) < 5.0 and tr.motor_torque_Nm == 0.0
    assert min(tr.slip_ratio[2:]) > 0.3 and max(abs(s) for s in tr.slip_ratio[:2]) < 0.01
    assert min(tr.fx_N[2:]) > 500.0 and max(tr.fx_N[:2]) < 50.0


def test_each_motor_has_its_own_pure_delay(awd):
    v = dataclasses.replace(awd, motor=dataclasses.replace(awd.motor, pure_delay_s=0.02),
                            rear_motor=dataclasses.replace(awd.rear_motor, pure_delay_s=0.06))
    plant = VehiclePlant(v, start=PlantStart(speed_mps=5.0))
    assert plant.drive_delay_steps == (20, 60)
    seen = []
    for _ in range(8):
        plant.advance(0.01, 100.0, 0.0, 0.0, rear_motor_torque_request_Nm=50.0)
        seen.append((plant.applied_torque_request_Nm, plant.applied_rear_torque_request_Nm))
    # the request of step k is applied in step k + n: the last step (10 j - 1) of tick j sees it from
    # tick 3 on (front, 20 steps) and from tick 7 on (rear, 60 steps)
    assert [s[0] for s in seen] == [0.0] * 2 + [100.0] * 6
    assert [s[1] for s in seen] == [0.0] * 6 + [50.0] * 2
    assert plant.truth.motor_torque_request_applied_rear_Nm == 50.0


def test_the_rear_bindings_are_left_out_for_one_motor_and_converted_with_the_rear_gear(awd, tmp_path):
    full = load_interface()
    assert {"MOTOR_STATUS_REAR", "MOTOR_TORQUE_REQUEST_REAR"} <= set(full.messages)
    assert full.messages["MOTOR_STATUS_REAR"].frame_id == 0x152
    assert full.messages["MOTOR_TORQUE_REQUEST_REAR"].frame_id == 0x82
    fwd = vehicle_interface(None, None, load_vehicle(ROOT / "configs/vehicles/tell_ev.yaml"))
    assert not {"MOTOR_STATUS_REAR", "MOTOR_TORQUE_REQUEST_REAR"} & set(fwd.messages)
    assert "torque_request_rear" not in fwd.outputs and "motor_torque_rear" not in fwd.inputs
    assert "rear-motor (awd) bindings: left out" in fwd.format()
    # a map that reads the rear motor at its axle: the rear gear ratio converts (here 2x the front's)
    text = (ROOT / "configs/interfaces/hil_vehicle.yaml").read_text().replace(
        "motor_speed_rear: MotorSpeed", "motor_speed_rear: {signal: MotorSpeed, at: wheel}").replace(
        "dbc: hil_vehicle.dbc", f"dbc: {ROOT / 'dbc/hil_vehicle.dbc'}")
    (tmp_path / "m.yaml").write_text(text)
    v = dataclasses.replace(awd, rear_driveline=dataclasses.replace(awd.rear_driveline, gear_ratio=18.08))
    iface = vehicle_interface(tmp_path / "m.yaml", None, v)
    assert iface.inputs["motor_speed_rear"].scale == pytest.approx(18.08)
    with pytest.raises(ConfigError, match=r"m.yaml.*motor_speed_rear.at.*rear driveline"):
        load_interface(tmp_path / "m.yaml", wheel_radius_m=0.3, gear_ratio=9.0)
    bad = dataclasses.replace(awd, rear_torque_share=1.5)
    assert bad.validate() == ("rear_torque_share", "expected a share in [0, 1], got 1.5")


def test_rwd_car_through_the_lockstep_path(tmp_path):
    res = run_lockstep(resolve(load_scenario("mu_step_rwd", duration_s=2.0), "passive"), tmp_path,
                       RunOptions(secoc_key=KEY))
    tr = res.truth
    assert np.max(tr["driver_torque_Nm"]) == 400.0               # full throttle: the Model 3's rear motor
    assert np.max(tr["motor_torque_Nm"]) == pytest.approx(400.0, abs=0.5)
    late = tr["t_s"] > 1.5                                        # rear wheels on mu 0.3: they spin, the front rolls
    assert np.min(tr["slip_ratio_RL"][late]) > 0.5 and np.max(np.abs(tr["slip_ratio_FL"][late])) < 0.01
    assert "motor_torque_rear_Nm" not in tr                       # one motor: no rear columns, no rear frames
    ids = {m.arbitration_id for m in can.LogReader(str(tmp_path / "bus.log"))}
    assert 0x150 in ids and not {0x82, 0x152} & ids


def _awd_sim(duration_s: float = 1.0):
    """The awd car's simulated ECU (real-time mode, ticked by hand) on a virtual bus, and the runtime's side."""
    plan = resolve(load_scenario("mu_step_awd", duration_s=duration_s), "passive")
    channel = f"awd-{id(plan)}"
    sim_bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    peer = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    sim = build_sim(plan.sim, NodeWiring(bus=sim_bus, lockstep=False), RunOptions(secoc_key=KEY))
    return plan, sim, sim_bus, peer


def test_awd_sim_sends_motor_status_rear_and_follows_the_rear_request():
    plan, sim, sim_bus, peer = _awd_sim()
    iface = plan.sim.interface
    codec = iface.codec(KEY)
    db = cantools.database.load_file(str(ROOT / "dbc/hil_vehicle.dbc"))
    status = []
    try:
        for k in range(60):                    # rear request 50 Nm for 0.4 s, then none (its timeout: 50 ms)
            sim.begin_tick(k)
            if k < 40:
                values = iface.encode_values("MOTOR_TORQUE_REQUEST_REAR",
                                             {"torque_request_rear": 50.0, "torque_request_rear_active": 1})
                peer.send(codec.encode("MOTOR_TORQUE_REQUEST_REAR", values))
            sim.end_tick(k)
            while (m := peer.recv(0.0)) is not None:
                if m.arbitration_id == 0x152:
                    status.append(db.decode_message(m.arbitration_id, m.data, decode_choices=False))
    finally:
        sim_bus.shutdown()
        peer.shutdown()
    tr = sim.trace.arrays()
    assert len(status) == 60                                      # one MOTOR_STATUS_REAR per 10 ms tick
    for name, col, q in (("MotorTorqueActual", "motor_torque_rear_Nm", 0.05),
                         ("MotorSpeed", "motor_speed_rear_rpm", 0.5),
                         ("DriverTorqueRear", "driver_torque_rear_Nm", 0.05)):
        assert np.max(np.abs(np.array([s[name] for s in status]) - tr[col])) <= q + 1e-9, name
    assert tr["driver_torque_rear_Nm"][5] == 400.0 and tr["driver_torque_Nm"][5] == 220.0
    # the rear motor follows the runtime's 50 Nm (after the scenario's 0.1 s delay), the front one the driver
    assert tr["motor_torque_rear_Nm"][35] == pytest.approx(50.0, abs=0.5) and tr["motor_torque_Nm"][35] > 200.0
    assert not tr["fallback_torque_rear"][:45].any() and tr["fallback_torque"].all()   # valid from its first frame
    assert tr["fallback_torque_rear"][50:].all()                   # the requests stopped: the driver's 400 Nm
    fallback = [s["FallbackActive"] for s in status]       # frame k: the state the tick before decided
    assert fallback[2:46] == [0] * 44 and fallback[46:] == [1] * 14
    assert sim.summary()["fallback_entries"] == {"torque": 1, "brake": 1, "torque_rear": 1}


def _bus_log_hash(tmp_path, name, ctrl, overrides=None):
    run_lockstep(resolve(load_scenario(name), ctrl, cli_overrides=overrides), tmp_path, RunOptions(secoc_key=KEY))
    return hashlib.sha256((tmp_path / "bus.log").read_bytes()).hexdigest()[:16]


def test_fwd_bus_log_bit_identical_mu_step_passive(tmp_path):
    assert _bus_log_hash(tmp_path, "mu_step", "passive") == REFERENCE_BUS_LOGS["mu_step", "passive"]


@pytest.mark.slow
@pytest.mark.parametrize("name, ctrl", [("mu_step", "pre_nmpc"), ("u_turn", "dt_nmpc")])
def test_one_motor_bus_logs_bit_identical(tmp_path, name, ctrl):
    assert _bus_log_hash(tmp_path, name, ctrl) == REFERENCE_BUS_LOGS[name, ctrl]


@pytest.mark.slow
def test_the_rk4_only_traction_nmpc_keeps_its_bus_log(tmp_path):
    """Without the ros2 variant the traction NMPC is the RK4 schedule as before it, bit for bit."""
    assert _bus_log_hash(tmp_path, "mu_step", "pre_nmpc", {"implicit_substeps": 0}) == "5d146df54b781591"


def test_the_awd_pedal_splits_the_wheel_torque_by_the_rear_share(awd):
    for v in (awd, dataclasses.replace(awd, rear_torque_share=0.3)):
        cfg = driver_defaults(v, speed_profile=SpeedProfile.constant(10.0))
        cmd, _ = driver_step(cfg, straight(100.0).path, DriverState(), 0.0, 0.01, DriverObservation(0.0, 0.0, 0.0, 9.0))
        front_wheel, rear_wheel = cmd.motor_torque_Nm * v.driveline.gear_ratio, \
            cmd.motor_torque_rear_Nm * v.rear_driveline.gear_ratio
        assert cmd.accel_demand_mps2 > 0.5
        assert front_wheel + rear_wheel == pytest.approx(v.chassis.mass_kg * v.wheel.radius_m * cmd.accel_demand_mps2)
        assert rear_wheel / (front_wheel + rear_wheel) == pytest.approx(v.rear_share)
    one = driver_defaults(load_vehicle(ROOT / "configs/vehicles/tesla_model3_rwd.yaml"))
    assert (one.max_motor_torque_Nm, one.max_rear_motor_torque_Nm, one.rear_torque_per_mps2_Nm) == (400.0, 0.0, 0.0)
