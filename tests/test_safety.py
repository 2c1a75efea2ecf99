"""Safety gate: tiers (ACTIVE, DEGRADED, BACKUP, LIMP), recovery, bumpless transitions, and the
backup laws; bad input in the closed loop through the real bus path."""
import math
from dataclasses import replace

import can
import numpy as np
import pytest

from hil_runtime.config.scenario import load_scenario
from hil_runtime.config.vehicle import load_vehicle
from hil_runtime.control.base import SOLVER_FAILED, SOLVER_FALLBACK, SOLVER_OK, ControlOutput
from hil_runtime.estimation.estimate import DriverDemand, Estimate
from hil_runtime.paths import resolve_config
from hil_runtime.plan import NodeWiring, RunOptions, resolve
from hil_runtime.harness.lockstep import run_lockstep
from hil_runtime.preview.friction import FrictionMap
from hil_runtime.runtime.build import build_runtime
from hil_runtime.safety.backup import BackupConfig, BrakingBackup, TractionBackup, limp_torque_Nm
from hil_runtime.safety.gate import (FAULT_BAD_VALUE, FAULT_CONTROLLER, FAULT_RX_E2E, FAULT_RX_TIMEOUT, MODE_ACTIVE,
                                     MODE_BACKUP, MODE_DEGRADED, MODE_LIMP, MODE_NAMES, ActuatorLimits, Health,
                                     SafetyConfig, SafetyGate)
from hil_runtime.track.trackfile import load_track
from sim_ecu.build import build_sim

TELL = load_vehicle(resolve_config("tell_ev", "vehicles"))

# Hand-derived figures for the TELL EV (FWD; configs/vehicles/tell_ev.yaml: m 1600 kg, a 0.884 m, b 1.509 m,
# R 0.304 m, i_g 7.9377), not computed with the code under test: the static front-axle load
# F_z,f = m g b / (a + b) = 1600 x 9.81 x 1.509 / 2.393 = 9897.7 N; a motor torque that the front tyres
# transmit at friction mu is mu F_z,f R / i_g = mu x 379.1 Nm.
TELL_FILE = {"mass_kg": 1600.0, "a_m": 0.884, "b_m": 1.509, "R_m": 0.304, "i_g": 7.9377}
FZ_FRONT_N = 1600.0 * 9.81 * 1.509 / (0.884 + 1.509)            # 9897.7 N
GRIP_NM_PER_MU = FZ_FRONT_N * 0.304 / 7.9377                     # 379.1 Nm per unit mu
LIMP_TELL_NM = 0.8 * 0.1 * GRIP_NM_PER_MU                        # LIMP: x 0.8 at mu 0.1 (ice) = 30.33 Nm
BACKUP_CAP_MU03_NM = 0.8 * 0.3 * GRIP_NM_PER_MU                  # BACKUP's cap on mu 0.3 at a_x = 0: 90.98 Nm


def test_the_hand_derived_figures_use_the_vehicle_file_s_values():
    c, w, d = TELL.chassis, TELL.wheel, TELL.driveline
    assert (c.mass_kg, c.cog_to_front_axle_m, c.cog_to_rear_axle_m, w.radius_m, d.gear_ratio) == \
        tuple(TELL_FILE.values()) and d.driven_axle == "front"
    assert LIMP_TELL_NM == pytest.approx(30.33, abs=0.01) and BACKUP_CAP_MU03_NM == pytest.approx(90.98, abs=0.01)
LIMITS = ActuatorLimits(min_motor_torque_Nm=-100, max_motor_torque_Nm=280, max_brake_pressure_bar=150,
                        brake_bar_per_pedal_pct=1.5)
DRIVER = DriverDemand(motor_torque_Nm=250.0, brake_pedal_pct=0.0, valid=True)
OK = Health(inputs_valid=True, inputs_fresh=True, speed_known=True, position_known=True)


class CapBackup:
    """A backup law that always asks for 50 Nm (to see which tier's output is sent)."""
    def request(self, est, driver):
        return 50.0, 0.0


def gate(**kw):
    cfg = SafetyConfig(**kw)
    return SafetyGate(cfg, LIMITS, tick_s=0.01, limp_torque_Nm=limp_torque_Nm(TELL, cfg.limp_mu, cfg.limp_grip_margin),
                      backup=CapBackup())


def est(speed=10.0, s=0.0, slip=0.0):
    e = Estimate(speed_mps=speed, distance_m=s, slip_ratio=(slip, slip, 0.0, 0.0))
    e.valid = {k: True for k in ("speed_mps", "distance_m", "slip_ratio", "ax_mps2")}
    return e


def out(tau, status=SOLVER_OK, brake=0.0):
    return ControlOutput(motor_torque_Nm=tau, brake_pressure_bar=brake, solver_status=status)


def test_gate_never_passes_non_finite_or_out_of_range_values():
    g = gate()
    g.apply(out(100.0), est(), DRIVER, OK)
    for bad in (float("nan"), float("inf"), -float("inf"), 1e9):
        r = g.apply(out(bad, brake=bad), est(), DRIVER, OK)
        assert math.isfinite(r.motor_torque_Nm) and math.isfinite(r.brake_pressure_bar)
        assert -100 <= r.motor_torque_Nm <= 280 and 0 <= r.brake_pressure_bar <= 150
        assert r.faults[FAULT_BAD_VALUE] and r.mode == MODE_BACKUP


def test_tiers_by_rule():
    g = gate(recovery_cycles=1)
    assert g.apply(out(100.0), est(), DRIVER, OK).mode == MODE_ACTIVE
    held = Health(inputs_valid=True, inputs_fresh=False, speed_known=True, position_known=True)
    r = g.apply(out(100.0), est(), DRIVER, held)
    assert r.mode == MODE_DEGRADED and r.motor_torque_Nm == 100.0 and "held" in r.reason   # controller still runs
    assert g.apply(out(100.0, SOLVER_FAILED), est(), DRIVER, OK).mode == MODE_DEGRADED    # one failed solve: held plan
    r = g.apply(out(100.0, SOLVER_FALLBACK), est(), DRIVER, OK)
    assert r.mode == MODE_BACKUP and r.motor_torque_Nm <= 100.0       # backup law, ramped from 100 Nm
    bad = Health(inputs_valid=False, inputs_fresh=False, speed_known=True, position_known=True, rx_timeout=True)
    assert g.apply(out(100.0), est(), DRIVER, bad).mode == MODE_BACKUP
    boom = Health(inputs_valid=True, inputs_fresh=True, speed_known=True, position_known=True,
                  controller_error="RuntimeError: x")
    r = g.apply(None, est(), DRIVER, boom)
    assert r.mode == MODE_BACKUP and r.faults[FAULT_CONTROLLER] and "raised" in r.reason
    blind = Health(inputs_valid=False, speed_known=False, position_known=False)
    r = g.apply(None, est(), DRIVER, blind)
    assert r.mode == MODE_LIMP


def test_limp_limits_the_driver_to_a_real_safe_torque_and_rate():
    g = gate()
    g.apply(out(200.0), est(), DRIVER, OK)
    blind = Health(speed_known=False, position_known=False)
    torques = [g.apply(None, est(), DRIVER, blind).motor_torque_Nm for _ in range(20)]
    steps = np.abs(np.diff([200.0] + torques))
    assert steps.max() <= 2000.0 * 0.01 + 1e-9                 # 20 Nm per 10 ms tick
    assert torques[-1] == pytest.approx(LIMP_TELL_NM, rel=1e-3)   # the limp torque, not the driver's 250 Nm


def test_recovery_takes_the_configured_clean_cycles_and_is_bumpless():
    g = gate(recovery_cycles=3)
    g.apply(out(200.0), est(), DRIVER, OK)
    for _ in range(15):
        r = g.apply(out(200.0, SOLVER_FALLBACK), est(), DRIVER, OK)
    assert r.mode == MODE_BACKUP and r.motor_torque_Nm == pytest.approx(50.0)
    modes, torques = [], []
    for _ in range(12):
        r = g.apply(out(200.0), est(), DRIVER, OK)
        modes.append(r.mode)
        torques.append(r.motor_torque_Nm)
    assert modes[:2] == [MODE_BACKUP] * 2 and set(modes[2:]) == {MODE_ACTIVE}
    assert np.abs(np.diff([50.0] + torques)).max() <= 20.0 + 1e-9     # ramped back up to the controller's
    assert torques[-1] == pytest.approx(200.0)
    assert g.fallback_entries == 1 and g.deepest == MODE_BACKUP


def test_traction_backup_caps_at_the_grip_of_the_patch_ahead_not_the_driver():
    fmap = FrictionMap([(0.0, 1.0), (10.0, 0.3)])
    b = TractionBackup(BackupConfig(), TELL, fmap, delay_s=0.1)
    far = b.request(est(speed=5.0, s=0.0), DRIVER)[0]
    near = b.request(est(speed=5.0, s=9.0), DRIVER)[0]        # the front axle meets mu 0.3 within the delay
    assert 0.8 * 1.0 * GRIP_NM_PER_MU > 250.0 and far == pytest.approx(250.0)   # mu 1: the driver's 250 Nm passes
    assert near == pytest.approx(BACKUP_CAP_MU03_NM, rel=1e-3)
    assert near < 0.4 * 250.0
    spinning = b.request(est(speed=5.0, s=9.0, slip=0.12), DRIVER)[0]
    assert spinning < near                                   # the reactive slip limiter acts on top
    reactive = TractionBackup(BackupConfig(), TELL, fmap, delay_s=0.1, preview=False)   # for nmpc: no preview
    # the reactive one's friction is the estimation layer's current mu (issue 34), never the map
    assert reactive.request(est(speed=5.0, s=10.0), DRIVER)[0] == pytest.approx(far)      # map 0.3, wheels 1.0
    on_ice = est(speed=5.0, s=0.0)
    on_ice.mu_current = 0.3
    assert reactive.request(on_ice, DRIVER)[0] == pytest.approx(near)                   # map 1.0, wheels 0.3


def test_braking_backup_tracks_v_max_of_the_curve_ahead():
    twizy = load_vehicle(resolve_config("zebra_twizy", "vehicles"))
    # arc 28.5-59.9 m
    path = load_track(resolve_config("u_turn", "tracks"), vehicle_width_m=1.2, vehicle_length_m=2.9).path
    b = BrakingBackup(BackupConfig(), twizy, FrictionMap([(0.0, 1.0)]), path, safety_factor=0.8, v_veh_max_mps=22.0)
    v_curve = math.sqrt(0.8 * 9.81 / 0.1)
    slow_drv = DriverDemand(motor_torque_Nm=40.0, valid=True)
    assert b.request(est(speed=5.0, s=0.0), slow_drv) == (40.0, 0.0)          # far below: the driver's request
    tau, p = b.request(est(speed=14.0, s=20.0), slow_drv)                     # fast, 8 m before the arc
    assert tau <= 0.0 and p > 5.0
    assert b.allowed_speed_mps(40.0, 8.0) == pytest.approx(v_curve, rel=0.02)  # in the arc: V_max (16)


def run_with_faults(buses, lockstep_run, protocol, drop_ticks, corrupt_ticks, controller="pre_nmpc", duration_s=3.0):
    """Lockstep run; frames of the wheel-speed and optical messages are dropped or corrupted on the way
    (perfect sensors: the sensors' own dropouts would blur the injected ones; the map over V2X)."""
    sc = load_scenario("mu_step", duration_s=duration_s, perfect_sensors=True)
    key = bytes(range(16))
    victims = {protocol["WHEEL_SPEEDS_FRONT"].frame_id, protocol["OPTICAL_SENSOR"].frame_id}

    def tamper(k, frames):
        out = []
        for m in frames:
            if m.arbitration_id in victims and k in drop_ticks:
                continue
            if m.arbitration_id in victims and k in corrupt_ticks:
                data = bytearray(m.data)
                data[3] ^= 0x40                    # a bit flip: the CRC no longer matches
                m = can.Message(arbitration_id=m.arbitration_id, data=data, is_extended_id=False)
            out.append(m)
        return out

    plan = resolve(sc, controller)
    rt = build_runtime(plan, NodeWiring(bus=buses.runtime), RunOptions(secoc_key=key))
    sim = build_sim(plan.sim, NodeWiring(bus=buses.sim), RunOptions(secoc_key=key))
    lockstep_run(sim, rt, buses.runtime, range(int(sc.duration_s / sc.tick_s)), frames=tamper)
    return rt, sim


@pytest.mark.slow
def test_dropout_degrades_to_backup_never_the_drivers_torque_and_recovers(virtual_bus_pair, lockstep_run, protocol):
    rt, sim = run_with_faults(virtual_bus_pair, lockstep_run, protocol, drop_ticks=set(range(100, 120)),
                              corrupt_ticks={200})
    tr = rt.trace.arrays()
    mode = tr["mode"]
    names = [MODE_NAMES[int(m)] for m in mode]
    # dropout from 1.00 s: held (DEGRADED) up to the 50 ms timeout, then BACKUP, back after frames return
    assert set(names[101:105]) == {"DEGRADED"}
    assert set(names[106:120]) == {"BACKUP"}
    assert set(names[130:199]) == {"ACTIVE"}
    assert names[200] in ("ACTIVE", "DEGRADED")                 # one corrupted frame: tolerated
    assert names[-1] == "ACTIVE"
    backup = mode == MODE_BACKUP
    assert np.all(tr["torque_request_Nm"][backup] < 0.9 * tr["driver_torque_Nm"][backup])
    h = rt.monitor.health
    assert h["WHEEL_SPEEDS_FRONT"].crc_errors == 1 and h["OPTICAL_SENSOR"].crc_errors == 1
    assert h["WHEEL_SPEEDS_FRONT"].timeouts == 1
    assert rt.gate.fault_counts[FAULT_RX_TIMEOUT] > 0 and rt.gate.fault_counts[FAULT_RX_E2E] >= 1
    steps = np.abs(np.diff(tr["torque_request_Nm"][100:140]))
    assert steps.max() <= 20.0 + 1e-6                           # bumpless in and out of BACKUP
    assert np.all(np.isfinite(tr["torque_request_Nm"])) and np.all(np.isfinite(tr["brake_request_bar"]))
    assert sim.summary()["lost_acks"] == []


def test_per_message_e2e_windows_are_checked_with_the_file_and_key():
    from hil_runtime.config.loader import ConfigError
    sc = load_scenario("mu_step", duration_s=0.1)
    node = build_runtime(resolve(replace(sc, safety={"e2e_messages": {"WHEEL_SPEEDS_FRONT": {"window_size": 6}}}),
                                 "passive"), NodeWiring())
    assert node.monitor.windows["WHEEL_SPEEDS_FRONT"].window_size == 6
    with pytest.raises(ConfigError, match=r"mu_step.yaml: safety.e2e_messages.WHEEL_SPEEDS_FRONT.min_ok_valid"):
        build_runtime(resolve(replace(sc, safety={"e2e_messages": {"WHEEL_SPEEDS_FRONT": {"min_ok_valid": 9}}}),
                              "passive"), NodeWiring())
    with pytest.raises(ConfigError, match=r"safety.e2e_messages.GPS_NOPE: not a message the runtime receives"):
        build_runtime(resolve(replace(sc, safety={"e2e_messages": {"GPS_NOPE": {}}}), "passive"), NodeWiring())


SPEED_SOURCES = ("OPTICAL_SENSOR", "WHEEL_SPEEDS_FRONT", "WHEEL_SPEEDS_REAR")


def run_to_the_end_with(tmp_path, faults):
    """mu_step with pre_nmpc (full throttle onto mu 0.3 from ~0.97 s), the faults from 1.2 s to the end."""
    sc = replace(load_scenario("mu_step", duration_s=1.8),
                 faults=[{**f, "start_s": 1.2, "end_s": None} for f in faults])
    return run_lockstep(resolve(sc, "pre_nmpc"), tmp_path).runtime


def test_requests_lost_to_the_end_end_in_degraded_with_the_controllers_request(tmp_path):
    tr = run_to_the_end_with(tmp_path, [{"type": "request_drop", "message": "MOTOR_TORQUE_REQUEST", "rate": 1.0}])
    mode = tr["mode"].astype(int)
    late = tr["t_s"] >= 1.4
    assert set(mode[late]) == {MODE_DEGRADED} and MODE_NAMES[mode[-1]] == "DEGRADED"
    assert np.array_equal(tr["torque_request_Nm"][late], tr["controller_torque_Nm"][late])   # the controller's


def test_front_wheel_speeds_lost_to_the_end_end_in_backup_at_the_hand_derived_cap(tmp_path):
    """Speed and position still known (optical sensor, rear wheels): BACKUP to the end, the grip-limited cap
    on mu 0.3 with the front axle's load less the transfer of the measured a_x (h 0.558 m, L 2.393 m)."""
    tr = run_to_the_end_with(tmp_path, [{"type": "silence", "message": "WHEEL_SPEEDS_FRONT"}])
    mode = tr["mode"].astype(int)
    late = tr["t_s"] >= 1.5
    assert set(mode[late]) == {MODE_BACKUP} and MODE_NAMES[mode[-1]] == "BACKUP"
    ax = np.maximum(tr["ax_mps2"][late], 0.0)
    cap = 0.8 * 0.3 * (FZ_FRONT_N - 1600.0 * ax * 0.558 / 2.393) * 0.304 / 7.9377
    assert np.all(tr["driver_torque_Nm"][late] > 250.0)                      # the driver asks for far more
    assert tr["torque_request_Nm"][late] == pytest.approx(cap, rel=1e-3)
    assert np.all(tr["torque_request_Nm"][late] <= BACKUP_CAP_MU03_NM + 1e-6)


def test_every_speed_source_lost_to_the_end_ends_in_limp_at_the_hand_derived_torque(tmp_path):
    tr = run_to_the_end_with(tmp_path, [{"type": "silence", "message": m} for m in SPEED_SOURCES])
    mode = tr["mode"].astype(int)
    late = tr["t_s"] >= 1.5
    assert set(mode[late]) == {MODE_LIMP} and MODE_NAMES[mode[-1]] == "LIMP"
    assert np.all(tr["driver_torque_Nm"][late] > 250.0)
    assert tr["torque_request_Nm"][late] == pytest.approx(LIMP_TELL_NM, rel=1e-3)    # 30.33 Nm, not 250
    limp = mode == MODE_LIMP
    assert np.all(tr["torque_request_Nm"][limp] <= max(LIMP_TELL_NM, tr["torque_request_Nm"][np.argmax(limp) - 1]))


def test_the_runtime_s_limp_torque_is_the_hand_derived_one():
    node = build_runtime(resolve(load_scenario("mu_step", duration_s=0.1), "pre_nmpc"), NodeWiring())
    assert node.gate.limp_torque_Nm == pytest.approx(LIMP_TELL_NM, rel=1e-3)
