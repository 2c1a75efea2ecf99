"""The on-board friction estimate (estimation.friction) and who uses it: nmpc's current mu comes from the
estimation layer only (never the V2X map), the paper conditions give it the road's truth at the driven wheels."""
import math

import numpy as np
import pytest

from hil_runtime.config.scenario import load_scenario, with_conditions
from hil_runtime.config.vehicle import load_vehicle
from hil_runtime.control.base import ControlInput
from hil_runtime.control.factory import make_controller
from hil_runtime.estimation.estimate import DriverDemand, Estimate
from hil_runtime.estimation.friction import FrictionEstimateConfig, FrictionEstimator, friction_interval
from hil_runtime.harness.lockstep import run_lockstep
from hil_runtime.models.tyre import pure_longitudinal_force
from hil_runtime.plan import RunOptions, resolve
from hil_runtime.preview.friction import FrictionMap

VEH = load_vehicle("configs/vehicles/tell_ev.yaml")
CFG = FrictionEstimateConfig()


def test_interval_brackets_the_road_near_the_peak_and_is_wide_in_the_linear_range():
    fz = 4500.0
    for mu in (0.3, 0.6, 1.0):
        k = 0.15 * mu                                   # near the peak of that road
        util = float(pure_longitudinal_force(VEH.tyre, k, fz, mu)) / fz
        m, lo, hi = friction_interval(VEH.tyre, k, fz, util, CFG.util_bound, 0.005, CFG)
        assert abs(m - mu) < 1e-3 and lo < mu < hi and hi - lo < 0.6 * mu
    k = 0.003                                           # linear range: the force hardly depends on mu
    util = float(pure_longitudinal_force(VEH.tyre, k, fz, 1.0)) / fz
    _, lo, hi = friction_interval(VEH.tyre, k, fz, util, CFG.util_bound, 0.005, CFG)
    assert hi == CFG.mu_max and lo < 0.5


def _simulate(mu_road, ticks, V=5.0, fz=4500.0, kappa=0.12):
    """A wheel in steady slip on ``mu_road(k)``: the drive torque that holds it there (dw/dt = 0)."""
    fe = FrictionEstimator(VEH.tyre, VEH.wheel.radius_m, VEH.wheel.inertia_kgm2,
                           VEH.wheel.rolling_resistance_coeff, (0, 1), CFG)
    R = VEH.wheel.radius_m
    w = V * (1.0 + kappa) / R
    out = []
    for k in range(ticks):
        fx = float(pure_longitudinal_force(VEH.tyre, kappa, fz, mu_road(k)))
        T = R * (fx + VEH.wheel.rolling_resistance_coeff * fz)
        out.append(fe.update(0.01, V, (w, w, V / R, V / R), (T, T), (fz, fz)))
    return out, fe


def test_step_down_is_followed_within_a_few_ticks_and_dry_stays_dry():
    mu = _simulate(lambda k: 1.0 if k < 100 else 0.3, 130)[0]
    assert abs(mu[99] - 1.0) < 0.05
    lag = next(i for i in range(100, 130) if abs(mu[i] - 0.3) < 0.03) - 100
    assert lag <= 2                                     # ticks after the step (the tyre is near its peak)


def test_no_excitation_holds_the_prior():
    mu, fe = _simulate(lambda k: 0.3, 50, kappa=0.0)    # free rolling: nothing to learn from
    assert not fe.identified and mu[-1] == CFG.prior_mu


def test_gap_in_the_data_keeps_the_estimate():
    _, fe = _simulate(lambda k: 0.5, 40)
    before = fe.mu_min_wheel
    assert fe.update(0.01, math.nan, (1, 1, 1, 1), (0, 0), (4000, 4000)) == before


def _nmpc(friction: FrictionMap):
    sc = load_scenario("mu_step")
    plan = resolve(sc, "nmpc")
    return make_controller("nmpc", plan.controller_config, plan.runtime_vehicle, friction, period_s=sc.tick_s)


def test_a_map_wrong_under_the_wheels_changes_nothing_for_nmpc():
    """mu 1.0 on the map where the road (and the estimate) says 0.3: the same requests as with the right map."""
    est = Estimate(speed_mps=4.5, distance_m=3.0, motor_torque_Nm=270.0, mu_onboard=0.3, mu_current=0.3,
                   mu_onboard_identified=True, wheel_speed_rad_s=(16.0, 16.0, 14.8, 14.8),
                   slip_ratio=(0.06, 0.06, 0.0, 0.0), ax_mps2=2.0,
                   valid={n: True for n in ("speed_mps", "wheel_speed_rad_s", "motor_torque_Nm", "ax_mps2")})
    drv = DriverDemand(motor_torque_Nm=280.0, valid=True)
    outs = []
    for fmap in (FrictionMap([(0.0, 1.0)]), FrictionMap([(0.0, 1.0), (2.5, 0.3)])):
        ctrl = _nmpc(fmap)
        outs.append([ctrl.step(ControlInput(t_s=0.01 * k, estimate=est, driver=drv)).motor_torque_Nm
                     for k in range(5)])
    assert outs[0] == outs[1]
    assert outs[0][-1] < 200.0                          # and it does act on 0.3 (280 Nm would spin the wheels)


@pytest.mark.slow
def test_mu_step_paper_truth_and_onboard_estimate(tmp_path):
    """Paper conditions: nmpc's current mu is the road's at the front wheels (exact), peak slip as before (0.69);
    the on-board estimate follows the drop within 3 ticks of the front wheels reaching it."""
    sc = with_conditions(load_scenario("mu_step", duration_s=2.0), "paper")
    res = run_lockstep(resolve(sc, "nmpc"), tmp_path / "paper", RunOptions(rerun="off"))
    rt, tr = res.runtime, res.truth
    assert abs(res.summary["metrics"]["peak_front_slip_after_drop"] - 0.69) < 0.02
    on = np.flatnonzero(tr["mu_FL"] < 0.5)[0]          # first tick with the front wheels on low mu
    assert np.array_equal(rt["mu_current"][on + 1:], np.full(len(rt["mu_current"]) - on - 1, 0.3))
    first = on + np.flatnonzero(rt["mu_onboard"][on:] < 0.35)[0]
    assert first - on <= 3
    assert abs(rt["mu_onboard"][on - 20:on].mean() - 1.0) < 0.05   # dry before the drop
