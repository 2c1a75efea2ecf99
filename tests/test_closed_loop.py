"""Closed loop over the bus: the passive mu-step launch, determinism, bus logs, lockstep faults."""
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import can
import cantools
import numpy as np
import pytest

from hil_runtime.config.loader import ConfigError
from hil_runtime.config.scenario import load_scenario
from hil_runtime.plan import NodeWiring, RunOptions, resolve
from hil_runtime.scenario_parts import scenario_vehicle
from hil_runtime.harness.lockstep import run_lockstep

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def passive_run(tmp_path_factory):
    sc = load_scenario("mu_step")
    return run_lockstep(resolve(sc, "passive"), tmp_path_factory.mktemp("passive"))


def test_passive_front_wheels_spin_up_on_low_mu_bounded_by_the_motor(passive_run):
    m = passive_run.summary["metrics"]
    assert m["peak_front_slip_after_drop"] > 0.6
    truth = passive_run.truth
    v = scenario_vehicle(passive_run.scenario)
    # the car barely moves while the wheels spin: wheels several times faster than the car
    i = np.argmax(np.maximum(truth["slip_ratio_FL"], truth["slip_ratio_FR"]))
    tangential = max(truth["wheel_speed_FL_rad_s"][i], truth["wheel_speed_FR_rad_s"][i]) * v.wheel.radius_m
    assert tangential > 3 * truth["speed_mps"][i]
    # bounded by the motor's speed limit (open diff: one wheel up to twice the carrier speed), no blow-up
    assert np.all(np.isfinite(truth["motor_speed_rpm"]))
    assert truth["motor_speed_rpm"].max() <= v.motor.max_speed_rpm * 1.01
    assert passive_run.summary["runtime"]["frames_rejected"] == 0
    assert passive_run.summary["sim"]["lost_acks"] == []


@pytest.mark.slow
def test_bus_log_is_read_by_python_can_and_cantools(passive_run):
    log = passive_run.files["bus_log"]
    msgs = list(can.LogReader(str(log)))
    assert len(msgs) == passive_run.summary["runtime"]["frames_rx"] + passive_run.summary["runtime"]["frames_tx"] \
        + passive_run.summary["runtime"]["ticks"]   # + the SIM_TICK frames (consumed by the lockstep, not the monitor)
    db = cantools.database.load_file(str(REPO / "dbc" / "hil_vehicle.dbc"))
    parser = cantools.logreader.Parser(open(log))
    decoded = [db.decode_message(f.frame_id, f.data) for f in (e[1] for e in zip(range(50), parser))]
    assert any("WheelSpeedFL" in d for d in decoded)
    # the cantools CLI and python-can's player accept it as it is
    r = subprocess.run([sys.executable, "-m", "cantools", "decode", str(REPO / "dbc" / "hil_vehicle.dbc")],
                       stdin=open(log), capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and "WHEEL_SPEEDS_FRONT(" in r.stdout and "MOTOR_TORQUE_REQUEST(" in r.stdout
    r = subprocess.run([sys.executable, "-m", "can.player", "-i", "virtual", "-c", "replay", "--ignore-timestamps",
                        str(log)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr


def test_two_lockstep_runs_are_bit_identical(tmp_path):
    sc = load_scenario("mu_step", duration_s=1.5)
    key = bytes(range(16))          # each run's throw-away SecOC key would change the V2X frames' MACs
    a = run_lockstep(resolve(sc, "passive"), tmp_path / "a", RunOptions(secoc_key=key))
    b = run_lockstep(resolve(sc, "passive"), tmp_path / "b", RunOptions(secoc_key=key))
    assert (tmp_path / "a" / "bus.log").read_bytes() == (tmp_path / "b" / "bus.log").read_bytes()
    for tr_a, tr_b in ((a.runtime, b.runtime), (a.truth, b.truth)):
        assert tr_a.keys() == tr_b.keys()
        for k in tr_a:
            assert np.array_equal(tr_a[k], tr_b[k], equal_nan=True), k


@pytest.mark.slow
def test_sim_falls_back_to_the_driver_when_requests_stop(virtual_bus_pair, lockstep_run, scenario):
    """The runtime goes silent from tick 50: the sim ECU reports lost acknowledgements by tick and follows
    the driver."""
    from hil_runtime.runtime.build import build_runtime
    from sim_ecu.build import build_sim
    sc = replace(scenario("mu_step", duration_s=1.0), lockstep_ack_timeout_s=0.05)
    plan = resolve(sc, "passive")
    rt = build_runtime(plan, NodeWiring(bus=virtual_bus_pair.runtime))
    sim = build_sim(plan.sim, NodeWiring(bus=virtual_bus_pair.sim))
    lockstep_run(sim, rt, virtual_bus_pair.runtime, range(100), frames=lambda k, got: got if k < 50 else [])
    s = sim.summary()
    assert s["lost_acks"] == list(range(50, 100))
    assert s["fallback_entries"]["torque"] == 1
    tr = sim.trace.arrays()
    late = tr["t_s"] > 0.56   # 5 x 10 ms timeout after the last request
    assert np.all(tr["fallback_torque"][late] == 1)
    assert np.array_equal(tr["torque_applied_request_Nm"][late], tr["driver_torque_Nm"][late])


def test_bad_scenario_files_name_file_key_and_expectation(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nvehicle: tell_ev\nduration_s: fast\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: duration_s: expected a number, got 'fast'"):
        load_scenario(bad)
    bad.write_text("name: x\nvehicle: tell_ev\nduration_s: 1\nfriction: {segments: [[0, 1.0], [5, -0.2]]}\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: friction\.segments\[1\]: expected mu in \(0, 1\.5\]"):
        load_scenario(bad)
    bad.write_text("name: x\nvehicle: tell_ev\nduration_s: 1\ndurration: 2\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: durration: unknown key"):
        load_scenario(bad)
    bad.write_text("name: x\nvehicle: tell_ev\nduration_s: 1\n  oops: [\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: <top>: invalid YAML at line"):
        load_scenario(bad)


@pytest.mark.slow
def test_hil_cli_reports_config_errors_in_one_line(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nvehicle: tell_ev\nduration_s: 1\ncontroller: turbo\n")
    r = subprocess.run([sys.executable, "-m", "hil_runtime.cli", "demo", str(bad), "--rerun", "off"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert "bad.yaml: controller: expected one of passive, nmpc, pre_nmpc, dt_nmpc, got 'turbo'" in r.stderr
    assert "Traceback" not in r.stderr
