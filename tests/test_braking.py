"""DT-NMPC `dt_nmpc` (pre-emptive braking): prediction model, actuation split, closed loop on the
U-turn (Twizy) and ISO 3888-2 (TELL EV) with the simulated vehicle ECU in lockstep.

The closed loops run the shipped path, what `hil demo` runs: generated C code (the compile cache),
the direct HPIPM binding, the default condensing (full) and soft slacks; each asserts that it did.
The controller tests without a loop use the pure-casadi backend (codegen off; the same maths).
"""
import math
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from hil_runtime.config.scenario import load_scenario
from hil_runtime.config.vehicle import load_vehicle
from hil_runtime.control.base import SOLVER_FAILED, SOLVER_FALLBACK, ControlInput
from hil_runtime.control.braking import make_braking_controller, speed_limit_mps
from hil_runtime.control.braking_model import braking_model, regen_capacity_Nm
from hil_runtime.estimation.estimate import DriverDemand, Estimate
from hil_runtime.nmpc.ocp import SolverOptions, discretize
from hil_runtime.preview.friction import FrictionMap
from hil_runtime.harness.lockstep import run_lockstep_many
from hil_runtime.track.trackfile import load_track

ROOT = Path(__file__).resolve().parents[1]
TWIZY = load_vehicle(ROOT / "configs/vehicles/zebra_twizy.yaml")
TELL = load_vehicle(ROOT / "configs/vehicles/tell_ev.yaml")
NOCG = {"codegen": False}
SHIPPED = {"model_functions": "codegen", "qp_interface": "direct", "condensing": "full", "soft_slacks": 2}
V_OVER_VMAX_MAX_MPS = 0.05   # V at or below V_max (16) in the course: measured -0.02 to -0.03 m/s; the +0.2 m/s
#                              overshoot at the U-turn's exit (fixed, docs/results.md) must fail


def assert_shipped_path(res):
    solver = res.summary["runtime"]["solver"]
    assert {k: solver[k] for k in SHIPPED} == SHIPPED, solver


def test_prediction_model_ros2_matches_fine_rk4_while_braking_in_a_curve():
    """The stiff wheel states: ros2 with 2 substeps of 0.1 s against RK4 with 400 substeps,
    TELL car at 20 m/s braking with 500 Nm through a 33 m radius curve, 17 steps of 0.2 s."""
    m, aR = braking_model(TELL)
    fa = ca.Function("a", [m.x], [aR])
    R = TELL.wheel.radius_m
    x0 = np.array([0.0, 20.0, 0.0, 0.0] + [20.0 / R] * 4)
    p = np.array([0.03, 1.0, 0.0, 1.0, -500.0, regen_capacity_Nm(TELL, 20.0)])
    u = np.array([-500.0, 0.0, 0.0])

    def roll(opts):
        phi, x, xs = discretize(m, 0.2, opts), x0.copy(), [x0]
        for _ in range(17):
            x = np.array(phi(x, u, p)).ravel()
            xs.append(x)
        return np.array(xs)

    ref = roll(SolverOptions(integrator="rk4", substeps=400))
    got = roll(SolverOptions(integrator="ros2", substeps=2))
    assert 12.0 < ref[-1, 1] < 16.0                       # it really decelerates (V [m/s])
    assert 0.3 < ref[-1, 3] < 0.5                          # and turns: yaw rate ~ V K
    assert np.abs(got[:, 1] - ref[:, 1]).max() < 0.05      # V [m/s]
    assert np.degrees(np.abs(got[:, 2] - ref[:, 2]).max()) < 0.5   # beta [deg]
    a_ref = np.array([float(fa(x)) for x in ref])
    a_got = np.array([float(fa(x)) for x in got])
    assert np.degrees(np.abs(a_got - a_ref).max()) < 0.5  # alpha_R [deg]
    explicit = roll(SolverOptions(integrator="rk4", substeps=2))   # the stiff wheels break RK4
    assert np.abs(explicit[:, 4:] - ref[:, 4:]).max() > 10 * np.abs(got[:, 4:] - ref[:, 4:]).max()


@pytest.mark.slow
def test_speed_limit_driver_torque_and_actuation_split():
    assert speed_limit_mps([0.0, 0.1], [1.0, 1.0], 0.8, 22.2) == pytest.approx([22.2, math.sqrt(0.8 * 9.81 / 0.1)])
    track = load_track(ROOT / "configs/tracks/u_turn.yaml", vehicle_width_m=TWIZY.chassis.width_m)
    c = make_braking_controller(TWIZY, FrictionMap([(0.0, 1.0)]), track.path, overrides=NOCG)
    b = TWIZY.brakes
    per_bar = 2 * (b.front_torque_per_bar_Nm + b.rear_torque_per_bar_Nm)
    assert c.driver_wheel_torque_Nm(40.0, 10.0) == pytest.approx(40 * 9.23 - 15.0 * per_bar)
    assert c.split(300.0, 10.0) == pytest.approx((300 / 9.23, 0.0))
    regen = regen_capacity_Nm(TWIZY, 10.0)                  # power-limited at 10 m/s
    assert regen == pytest.approx(9.23 * min(57.0, 13000.0 / (10 / 0.28 * 9.23)))
    assert c.split(-0.5 * regen, 10.0) == pytest.approx((-0.5 * regen / 9.23, 0.0))
    mot, p = c.split(-regen - 300.0, 10.0)
    assert mot == pytest.approx(-regen / 9.23) and p == pytest.approx(300.0 / per_bar)
    c.set_alpha_R_max(math.radians(3.0))
    assert c.solver.UH[1, 0] == pytest.approx(math.radians(3.0))
    assert c.solver.LH[2, -1] == pytest.approx(-math.radians(3.0))
    # a steady 11 m/s on the entry straight, curve 23.5 m ahead: the first solve already cuts torque,
    # a few RTI iterations on the same data bring the plan within the speed limit (16)
    R = TWIZY.wheel.radius_m
    est = Estimate(speed_mps=11.0, distance_m=5.0, wheel_speed_rad_s=(11 / R,) * 4,
                   valid={"speed_mps": True, "wheel_speed_rad_s": True})
    drv = DriverDemand(motor_torque_Nm=40.0, valid=True)
    outs = [c.step(ControlInput(t_s=0.0, estimate=est, driver=drv)) for _ in range(8)]
    assert all(o.solver_status == 0 for o in outs)
    out = outs[-1]
    assert out.info["tau_wh_Nm"] < 0.0 < out.info["tau_wh_driver_Nm"]
    assert out.motor_torque_Nm < 0.0                       # regenerative braking first
    pr = out.prediction
    assert pr["V_max_mps"].min() == pytest.approx(math.sqrt(0.8 * 9.81 / 0.1))
    assert np.max(pr["V_mps"][:-1] - pr["V_max_mps"][:-1]) < 0.3


@pytest.fixture(scope="module")
def u_turn_runs(tmp_path_factory):
    sc = load_scenario("u_turn")
    out = tmp_path_factory.mktemp("u_turn")
    runs = [(sc, "passive", out / "passive"), (sc, "dt_nmpc", out / "dt_nmpc")]
    (passive, _), (dt, _) = run_lockstep_many(runs, jobs=2)
    return {"sc": sc, "passive": passive, "dt_nmpc": dt}


@pytest.mark.slow
def test_u_turn_passive_is_too_fast_and_leaves_the_lane(u_turn_runs):
    m = u_turn_runs["passive"].summary["metrics"]
    v_max_arc = math.sqrt(0.8 * 9.81 / 0.1)                              # V_max (16) in the 10 m arc: 8.86 m/s
    assert m["entry_speed_mps"] > 1.3 * v_max_arc                         # the driver's 12.1 m/s: far too fast
    assert m["max_speed_course_kph"] > 38.0
    assert m["left_lane"] and m["max_lateral_deviation_m"] > 3.0
    assert math.isnan(m["intervention_onset_s_m"])


@pytest.mark.slow
def test_u_turn_dt_nmpc_pre_empts_the_curve_and_stays_in_lane(u_turn_runs):
    r = u_turn_runs["dt_nmpc"]
    m, rt = r.summary["metrics"], r.runtime
    arc0, arc1 = m["course_start_s_m"], m["course_end_s_m"]            # 28.5, 59.9 m
    assert m["intervention_onset_s_m"] < arc0 - 10.0                    # well before the curve (paper ~14 m)
    assert_shipped_path(r)
    assert m["max_V_minus_Vmax_course_mps"] <= V_OVER_VMAX_MAX_MPS
    assert m["entry_speed_mps"] <= m["min_Vmax_course_mps"] + V_OVER_VMAX_MAX_MPS   # 8.81 at V_max 8.86 m/s
    assert m["max_speed_course_kph"] < 33.0
    assert not m["left_lane"] and m["max_lateral_deviation_m"] < 0.5
    assert arc1 - 0.5 < m["intervention_release_s_m"] < arc1 + 5.0      # released at the curve's end (paper ~60 m)
    assert r.truth["speed_mps"][-1] > m["max_speed_course_mps"] + 1.0   # the driver accelerates again
    assert np.all(rt["solver_status"][5:] == 0) and np.all(rt["mode"][5:] == 1)


@pytest.fixture(scope="module")
def iso_runs(tmp_path_factory):
    """The scenario's overrides (F_s = 1, load_transfer forces, steering tracking with the driver's
    gains) + alpha_R,max = 3, 6, 9 deg."""
    sc = load_scenario("iso3888_2")
    out = tmp_path_factory.mktemp("iso")
    alphas = (3.0, 6.0, 9.0)
    runs = run_lockstep_many([(sc, "dt_nmpc", out / f"a{a:g}", {"cli_overrides": {"alpha_R_max_deg": a}})
                              for a in alphas], jobs=3)      # at a time, in worker processes
    return {a: res for a, (res, _) in zip(alphas, runs)}


@pytest.mark.slow
def test_iso3888_2_dt_nmpc_brakes_before_the_course_and_completes_it(iso_runs):
    r = iso_runs[6.0]
    m = r.summary["metrics"]
    assert m["intervention_onset_s_m"] < m["course_start_s_m"] - 20.0   # braking starts on the approach
    assert m["entry_speed_kph"] < 70.0                                   # from 85 km/h
    assert m["final_s_m"] > m["course_end_s_m"]
    assert m["max_V_minus_Vmax_course_mps"] <= V_OVER_VMAX_MAX_MPS
    assert m["max_abs_beta_deg"] < 4.0 and m["max_abs_alpha_R_deg"] < 6.0 + 0.5


@pytest.mark.slow
@pytest.mark.parametrize("alpha_deg", [3.0, 6.0, 9.0])
def test_iso3888_2_dt_nmpc_hits_no_cone_and_stays_in_the_lanes(iso_runs, alpha_deg):
    """Body 3.59 m x 1.674 m against the cones: section 1 leaves 0.11 m per side. The reference line
    clears section 1 by 0.05 m and sections 3 / 5 by 0.15 m; the scenario's driver (gains 2.4 / 3.6,
    sideslip feed-forward on the heading error) keeps the tracking error below 0.1 m at the ~14.7 m/s
    the speed limit allows (0.14-0.16 m with 0.8 / 2.4 and no sideslip feed-forward)."""
    r = iso_runs[alpha_deg]
    m = r.summary["metrics"]
    assert m["cones_hit"] == 0 and not m["left_lane"]
    assert m["max_lateral_deviation_m"] < 0.11
    assert_shipped_path(r)
    st = r.runtime["solver_status"][5:]       # no QP fails (docs/results.md: 8-17 per run before the grip cap)
    assert np.count_nonzero(st != 0) == 0 and np.all(r.runtime["mode"][5:] == 1)


@pytest.mark.slow
def test_iso3888_2_smaller_alpha_R_max_means_slower_entry_and_smaller_beta(iso_runs):
    """Paper Fig. 5, the part reproduced: alpha_R,max = 3 deg brakes more before the course (lower
    entry speed), limits alpha_R and gives a smaller sideslip than 6 and 9 deg."""
    m = {a: iso_runs[a].summary["metrics"] for a in (3.0, 6.0, 9.0)}
    e = {a: m[a]["entry_speed_kph"] for a in m}
    beta = {a: m[a]["max_abs_beta_deg"] for a in m}
    aR = {a: m[a]["max_abs_alpha_R_deg"] for a in m}
    assert e[3.0] < min(e[6.0], e[9.0]) - 0.3
    assert min(beta[6.0], beta[9.0]) > beta[3.0] + 0.5
    assert aR[3.0] < min(aR[6.0], aR[9.0]) - 1.0
    assert aR[3.0] < 3.0 + 1.0                             # the soft limit, overshoot < 1 deg


@pytest.mark.xfail(strict=True, reason="with F_s = 1 the speed limit (16) is the grip limit, where alpha_R reaches "
                   "only ~5.4 deg (< 6): 6 and 9 deg both run at the speed limit and differ only by solver path "
                   "(entry 57.6 vs 57.6 km/h, |beta| 3.15 vs 3.15 deg); the paper's ~8 deg of sideslip at 9 deg "
                   "needs speeds above the grip limit, which (16) with F_s <= 1 does not allow here; with a smoother "
                   "reference line (higher V_max) or node sampling the car leaves the course above alpha_R ~6.5-7 deg "
                   "(README: the runs tried)")
@pytest.mark.slow
def test_iso3888_2_9deg_faster_and_more_sideslip_than_6deg(iso_runs):
    m6, m9 = iso_runs[6.0].summary["metrics"], iso_runs[9.0].summary["metrics"]
    assert m9["entry_speed_kph"] > m6["entry_speed_kph"] + 0.3
    assert m9["max_abs_beta_deg"] > m6["max_abs_beta_deg"] + 0.5


@pytest.mark.slow
def test_failed_solves_keep_the_last_valid_plan_then_fall_back():
    """A failed QP keeps the last valid (shifted, re-simulated) plan's torque for failure_hold_ticks
    ticks (SOLVER_FAILED), instead of passing the driver's torque; then SOLVER_FALLBACK."""
    track = load_track(ROOT / "configs/tracks/u_turn.yaml", vehicle_width_m=TWIZY.chassis.width_m)
    c = make_braking_controller(TWIZY, FrictionMap([(0.0, 1.0)]), track.path,
                                overrides={**NOCG, "failure_hold_ticks": 5})
    R = TWIZY.wheel.radius_m
    est = Estimate(speed_mps=11.0, distance_m=5.0, wheel_speed_rad_s=(11 / R,) * 4,
                   valid={"speed_mps": True, "wheel_speed_rad_s": True})
    drv = DriverDemand(motor_torque_Nm=40.0, valid=True)
    inp = ControlInput(t_s=0.0, estimate=est, driver=drv)
    for _ in range(8):
        ok = c.step(inp)
    assert ok.solver_status == 0 and ok.info["tau_wh_Nm"] < -100.0
    c.solver.inject_failure(6)
    outs = [c.step(inp) for _ in range(6)]
    assert [o.solver_status for o in outs] == [SOLVER_FAILED] * 5 + [SOLVER_FALLBACK]
    assert all(o.info["tau_wh_Nm"] < -100.0 and o.motor_torque_Nm < 0.0 for o in outs[:5])   # still braking
    assert outs[-1].motor_torque_Nm == pytest.approx(40.0)                                  # then the driver
    assert c.step(inp).solver_status == 0                                                   # and it recovers


@pytest.mark.slow
def test_iso3888_2_full_grip_speed_limit_keeps_the_plan(iso_runs):
    """F_s = 1.0 on the ISO course (the scenario's value): before the grip cap on tau_min and the plan
    hold, the RTI lost the plan at X ~ -20 m (FALLBACK, the driver's wound-up torque passed) and the
    car entered at 70-75 km/h. Now the solver never falls back and the car is braked well below that."""
    r = iso_runs[3.0]
    assert load_scenario("iso3888_2").controller_overrides["safety_factor"] == 1.0
    m, st = r.summary["metrics"], r.runtime["solver_status"][5:]
    assert np.all(st != SOLVER_FALLBACK) and np.count_nonzero(st != 0) == 0
    assert m["entry_speed_kph"] < 65.0 and m["max_abs_beta_deg"] < 5.0


def test_prediction_model_matches_the_plant_open_loop_in_a_lane_change():
    """Prediction model vs the sim_ecu plant (the truth), both fed the same road-wheel angle (one
    6 deg sine period over 1.6 s, like an ISO 3888-2 lane change) and the plant's actual motor torque,
    TELL car coasting from 15 m/s. With the load transfer a_x ~ tau/(m R) only ("kinematic"), the model
    misses the cornering drag's front load and under-predicts alpha_R by 0.3 deg (8 %); "forces" includes it."""
    from sim_ecu.plant.vehicle_plant import PlantStart, VehiclePlant

    def steer(t):
        return math.radians(6.0) * math.sin(2 * math.pi * (t - 0.5) / 1.6) if 0.5 <= t < 2.1 else 0.0

    plant = VehiclePlant(TELL, start=PlantStart(speed_mps=15.0), compile=False)
    b, rows = TELL.chassis.cog_to_rear_axle_m, []
    for k in range(300):
        tr = plant.truth
        rows.append((tr.speed_mps, tr.sideslip_rad, tr.yaw_rate_rad_s,
                     -math.atan2(tr.vy_mps - b * tr.yaw_rate_rad_s, tr.vx_mps), tr.motor_torque_Nm))
        plant.advance(0.01, 0.0, 0.0, steer(k * 0.01))
    P = np.array(rows)

    def model_run(load_transfer):
        m, aR = braking_model(TELL, load_transfer=load_transfer)
        fa, phi = ca.Function("a", [m.x], [aR]), discretize(m, 0.01, SolverOptions(integrator="ros2", substeps=2))
        x, out = np.array([0.0, 15.0, 0.0, 0.0] + [15.0 / TELL.wheel.radius_m] * 4), []
        for k in range(300):
            out.append((x[1], x[2], x[3], float(fa(x))))
            tau = P[k, 4] * TELL.driveline.gear_ratio
            x = np.array(phi(x, [tau, 0, 0], [0, 1.0, steer(k * 0.01), 0.0, tau, max(-tau, 0.0)])).ravel()
        return np.array(out)

    peak = np.degrees(np.abs(P[:, 3]).max())
    assert 3.5 < peak < 4.3                                              # the plant's rear slip angle [deg]
    M = model_run("forces")
    assert abs(np.degrees(np.abs(M[:, 3]).max()) - peak) < 0.15          # peak alpha_R [deg] (3.77 vs 3.86)
    assert np.degrees(np.abs(M[:, 3] - P[:, 3]).max()) < 0.25            # alpha_R over time [deg]
    assert np.degrees(np.abs(M[:, 1] - P[:, 1]).max()) < 0.25            # beta [deg]
    assert np.abs(M[:, 2] - P[:, 2]).max() < 0.03                        # yaw rate [rad/s]
    assert abs(M[-1, 0] - P[-1, 0]) < 0.05                               # V after 3 s of coasting [m/s]
    K = model_run("kinematic")
    assert peak - np.degrees(np.abs(K[:, 3]).max()) > 0.25               # the mismatch that was fixed
