"""Model mismatch: the runtime built on a vehicle that differs from the plant's (scenario keys
``model_mismatch``, ``controller_vehicle``, ``controller_delay_s``), through the real lockstep path."""
from __future__ import annotations

import pytest

from hil_runtime.config.loader import ConfigError
from hil_runtime.config.mismatch import ModelMismatch, mismatched
from hil_runtime.config.scenario import load_scenario
from hil_runtime.plan import NodeWiring, resolve
from hil_runtime.runtime.build import build_runtime
from hil_runtime.scenario_parts import controller_delay_s, runtime_vehicle, scenario_vehicle
from hil_runtime.harness.lockstep import run_lockstep

MISMATCH = {"mass": 1.15, "tyre_peak": 0.9, "tyre_stiffness": 0.8}
NOCG = {"codegen": False}      # a mismatched vehicle is a new OCP: compiling it costs minutes, casadi's VM does not


def test_scale_factors_reach_the_parameters_and_identity_is_the_same_object():
    sc = load_scenario("mu_step", model_mismatch=MISMATCH)
    plant = scenario_vehicle(sc)
    v = runtime_vehicle(sc, plant)
    assert v.chassis.mass_kg == pytest.approx(1.15 * plant.chassis.mass_kg)
    assert v.tyre.pdx1 == pytest.approx(0.9 * plant.tyre.pdx1) and v.tyre.pdy2 == pytest.approx(0.9 * plant.tyre.pdy2)
    assert v.tyre.pkx1 == pytest.approx(0.8 * plant.tyre.pkx1) and v.tyre.pky1 == pytest.approx(0.8 * plant.tyre.pky1)
    assert v.wheel.radius_m == plant.wheel.radius_m and v.name == f"{plant.name}_mismatched"
    assert mismatched(plant, ModelMismatch()) is plant
    assert runtime_vehicle(load_scenario("mu_step"), plant) is plant


def test_a_bad_mismatch_names_the_scenario_key(tmp_path):
    sc = load_scenario("mu_step", model_mismatch={"mass": 0.0})
    with pytest.raises(ConfigError, match=r"model_mismatch.*mass.*scale factor"):
        build_runtime(resolve(sc, "passive"), NodeWiring())
    with pytest.raises(ConfigError, match=r"model_mismatch.*tyre_grip"):
        build_runtime(resolve(load_scenario("mu_step", model_mismatch={"tyre_grip": 0.9}), "passive"), NodeWiring())
    with pytest.raises(ConfigError, match="controller_delay_s"):
        load_scenario("mu_step", controller_delay_s=0.5)


def test_the_controller_is_told_its_own_delay():
    sc = load_scenario("mu_step", powertrain_delay_s=0.15, controller_delay_s=0.1)
    assert controller_delay_s(sc, scenario_vehicle(sc)) == 0.1
    node = build_runtime(resolve(sc, "pre_nmpc", cli_overrides=NOCG), NodeWiring())
    assert node.controller.cfg.delay_compensation_s == 0.1


@pytest.mark.slow
def test_pre_nmpc_with_a_heavier_car_and_weaker_tyres_in_its_model(tmp_path):
    """Mass +15 %, tyre peak -10 %, slip stiffness -20 % in the controller's model: peak slip < 0.06."""
    sc = load_scenario("mu_step", model_mismatch=MISMATCH)
    r = run_lockstep(resolve(sc, "pre_nmpc", cli_overrides=NOCG), tmp_path / "mm")
    assert r.summary["metrics"]["peak_front_slip_after_drop"] < 0.06
    assert r.summary["metrics"]["t_torque_cut_s"] < r.summary["metrics"]["t_low_mu_s"]


@pytest.mark.slow
def test_dt_nmpc_with_the_mismatched_model_stays_in_the_lane(tmp_path):
    sc = load_scenario("u_turn", model_mismatch=MISMATCH)
    m = run_lockstep(resolve(sc, "dt_nmpc", cli_overrides=NOCG), tmp_path / "mm").summary["metrics"]
    assert not m["left_lane"] and m["max_lateral_deviation_m"] < 0.5
    assert m["max_speed_course_kph"] < 33.0
