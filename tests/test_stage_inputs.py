"""The controllers' per-tick arithmetic in the compiled tick (``nmpc.stage_inputs``): the traction preview, the
DT-NMPC's curvature preview and speed limit, the delay estimator's bank of models; each against the numpy it
replaced (bit for bit), the tick's copies against Python's, and the errors of a bad copy."""
from __future__ import annotations

from collections import deque
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from hil_runtime.config.vehicle import load_vehicle
from hil_runtime.control.base import ControlInput
from hil_runtime.control.braking_preview import SUB, curvature_preview_function, path_table
from hil_runtime.control.traction import TractionNMPC, load_traction_config
from hil_runtime.control.traction_preview import fill_table, preview_function
from hil_runtime.estimation.delay import DelayEstimator
from hil_runtime.estimation.estimate import DriverDemand, Estimate
from hil_runtime.codegen import bind_function_buffer
from hil_runtime.nmpc.stage_inputs import Copy, StageInputs
from hil_runtime.preview.friction import FrictionMap, FrictionPatch
from hil_runtime.preview.speed_limit import speed_limit_mps
from hil_runtime.track.trackfile import load_track

ROOT = Path(__file__).resolve().parents[1]
VEH = load_vehicle(ROOT / "configs/vehicles/tell_ev.yaml")


def _patched_map(rng) -> FrictionMap:
    fmap = FrictionMap(sorted((float(s), float(m)) for s, m in zip(rng.uniform(0, 200, 12), rng.uniform(0.1, 1.1, 12))))
    for i in range(4):
        start, length, mu = rng.uniform(-20, 220), rng.uniform(0.5, 30), rng.uniform(0.05, 1)
        fmap.apply_patch(FrictionPatch(i, float(start), float(length), float(mu)))
    return fmap


def _evaluate(fun: ca.Function, inputs: list, outputs: list) -> list:
    _, ev = bind_function_buffer(fun, inputs, outputs)
    ev()
    return outputs


@pytest.mark.parametrize("margin", [0.0, 2.0])
def test_the_compiled_friction_preview_is_the_maps_lookup(margin):
    """At random distances (and at every edge) the preview function's mu is mu_at (margin 0, patches included) or
    mu_at_min (eroded by the margin), exactly; its positions are S + V tt + 1/2 a tt^2 and S + t (V + 1/2 a t)."""
    rng = np.random.default_rng(7)
    fmap = _patched_map(rng)
    edges, mus = fmap.lookup_table(margin)
    n, n_p = 11, 9
    fun = preview_function(n, n_p, (0.0, -2.9), capacity=64)
    tables = np.zeros(66), np.zeros(66)
    assert not fill_table(*tables, edges, mus)
    for S, V, a in ((-30.0, 0.0, 0.0), (5.0, 12.0, 0.0), (50.0, 25.0, 3.5), (float(edges[3]), 0.0, 0.0)):
        T = np.concatenate([np.arange(n) * 0.025 + 0.11, (np.arange(n_p) + 0.5) * 0.01])
        Q, MU = np.zeros(2 * (n + n_p)), np.zeros(2 * (n + n_p))
        _evaluate(fun, [T, np.array([S, V, a]), *tables, np.array([np.inf])], [Q, MU])
        tt, tp = T[:n], T[n:]
        first = np.concatenate([(tt * (0.5 * a)) * tt + tt * V, (tp * (0.5 * a) + V) * tp]) + S
        assert np.array_equal(Q, np.concatenate([first, first - 2.9]))
        assert np.array_equal(MU, fmap.mu_at_min(Q, margin))
    grid = np.concatenate([edges, rng.uniform(-50, 260, 500)])
    assert np.array_equal(fmap.mu_at_min_into(grid, margin, np.empty_like(grid)), fmap.mu_at_min(grid, margin))
    if margin == 0.0:
        assert np.array_equal(fmap.mu_at_min_into(grid, 0.0, np.empty_like(grid)), fmap.mu_at(grid))


def test_a_map_beyond_the_tables_capacity_is_coarsened_never_upwards():
    rng = np.random.default_rng(3)
    starts = np.sort(rng.uniform(0, 500, 100))
    fmap = FrictionMap([(float(s), float(m)) for s, m in zip(starts, rng.uniform(0.1, 1.0, 100))])
    edges, mus = fmap.lookup_table(1.0)
    tables = np.zeros(18), np.zeros(18)
    assert fill_table(*tables, edges, mus)                         # 16 edges hold far fewer than the map's
    fun = preview_function(40, 0, (0.0,), capacity=16)
    s = np.linspace(-10, 510, 40)
    Q, MU = np.zeros(40), np.zeros(40)
    _evaluate(fun, [s, np.zeros(3), *tables, np.array([np.inf])], [Q, MU])
    exact = fmap.mu_at_min(s, 1.0)
    assert np.all(MU <= exact) and np.any(MU < exact)              # coarser, and only ever lower


def _numpy_curvatures(path, S_fut, Sn, Vn, V, Ts, tp, driver):
    """The DT-NMPC's interval sampling as its numpy version computed it (before the compiled preview)."""
    n, m = S_fut.size, SUB.size
    s0, ds = [S_fut - V * Ts], []
    ds.append((S_fut + V * Ts) - s0[0])
    end = Sn[-1] + Vn[-1] * Ts
    b1 = Vn * tp + Sn
    s0.append(b1)
    ds.append(np.append(b1[1:] - b1[:-1], (end + Vn[-1] * tp) - b1[-1]))
    if driver:
        s0.append(Sn.copy())
        ds.append(np.append(Sn[1:] - Sn[:-1], end - Sn[-1]))
    s0, ds = np.concatenate(s0), np.concatenate(ds)
    points = ds[:, None] * SUB + s0[:, None]
    k = np.interp(points.ravel(), path.s_m, path.curvature_1pm, left=0.0, right=0.0).reshape(points.shape)
    j = np.abs(k[:n]).argmax(axis=1)
    K = k[:n][np.arange(n), j]
    means = np.add.reduce(k[n:], axis=1) / m
    return K, means[:n], (means[n:] if driver else np.zeros(n))


@pytest.mark.parametrize("track, driver", [("u_turn", False), ("iso3888_2", True)])
def test_the_compiled_curvature_preview_is_the_numpy_sampling(track, driver):
    path = load_track(ROOT / f"configs/tracks/{track}.yaml", vehicle_width_m=1.2).path
    n, Ts, tp = 18, 0.2, 0.3
    fun = curvature_preview_function(n, path.s_m.size, Ts, tp, driver, 22.0, 1e-4)
    table = path_table(path.s_m, path.curvature_1pm)
    rng = np.random.default_rng(5)
    curved = 0
    curve = path.s_m[np.nonzero(path.curvature_1pm)[0][0]]       # where the first curve starts [m]
    for S, V in ((-5.0, 3.0), (curve - 15.0, 8.0), (curve, 10.0), (curve + 30.0, 14.0), (path.s_m[-1] - 3.0, 6.0)):
        S_fut = S + V * (np.arange(n) * Ts)
        Sn = S_fut + rng.normal(0.0, 0.5, n)
        Vn = V + rng.normal(0.0, 0.3, n)
        mu = rng.uniform(0.3, 1.0, n)
        outs = [np.zeros(n) for _ in range(4)]
        _evaluate(fun, [S_fut, np.concatenate([Sn, Vn]), np.array([V, 0.8]), mu, table], outs)
        K, K_ref, K_car = _numpy_curvatures(path, S_fut, Sn, Vn, V, Ts, tp, driver)
        assert np.array_equal(outs[0], K) and np.array_equal(outs[1], K_ref) and np.array_equal(outs[2], K_car)
        assert np.array_equal(outs[3], speed_limit_mps(K, mu, 0.8, 22.0, 1e-4))
        curved += int(np.any(K != 0.0) and np.any(K_ref != 0.0))
    assert curved >= 2                                             # the states see the curves


def test_the_delay_estimators_bank_is_the_same_compiled_or_not():
    rng = np.random.default_rng(2)
    ests = [DelayEstimator(0.01, 0.02, 0.1, codegen=c) for c in (True, False)]
    req = np.repeat(rng.uniform(0, 300, 30), 12)
    fifo = deque([0.0] * 9)
    for r in req:
        fifo.append(r)
        meas = 0.95 * fifo.popleft() + rng.normal(0.0, 1.0)
        out = [e.update(r, meas) for e in ests]
        assert out[0] == out[1] and np.array_equal(ests[0]._J, ests[1]._J)
    assert ests[0].identified and ests[1].identified and ests[0].delay_s == ests[1].delay_s


def test_the_ticks_copies_are_pythons():
    """After compiled (fused) ticks the stage inputs' rows of P and of the predictor's inputs hold what the same
    stage inputs write from Python; the plan's motor torque is clipped at this tick's bound."""
    cfg = load_traction_config(ROOT / "configs/controllers/pre_nmpc.yaml")
    c = TractionNMPC(cfg, VEH, FrictionMap([(0.0, 1.0), (10.0, 0.3)]), 0.01, codegen=True)
    assert c._inputs_in_tick and c._pred_in_tick
    R = VEH.wheel.radius_m
    drv = DriverDemand(motor_torque_Nm=250.0, valid=True)
    for k in range(30):
        S, V = 6.0 + 0.05 * k, 5.0
        w = V * 1.03 / R
        est = Estimate(t_s=0.01 * k, speed_mps=V, distance_m=S, wheel_speed_rad_s=(w, w, V / R, V / R),
                       motor_torque_Nm=200.0, ax_mps2=1.0,
                       valid=dict.fromkeys(("speed_mps", "distance_m", "wheel_speed_rad_s", "motor_torque_Nm",
                                            "ax_mps2"), True))
        c.step(ControlInput(t_s=0.01 * k, estimate=est, driver=drv, last_request_Nm=240.0))
    sol = c.solver
    p_rows = [c._ip[n] for n in (*c._lay.p_mu, *c._lay.p_fz)]
    up_rows = [*c._up_mu, *c._up_fz]
    tick_P, tick_UP, tick_req = sol.P[p_rows].copy(), c._UP[up_rows].copy(), c._UP[c._up_u].copy()
    assert np.all(np.isfinite(tick_P)) and np.any(tick_P != 0.0)
    # the tick read the requests in the pipe before this tick's joined them (oldest first)
    assert np.array_equal(tick_req[:, 1:], c._req_hist[:, :-1])
    sol.P[p_rows], c._UP[up_rows] = np.nan, np.nan
    row = sol.U[sol.iu[c._lay.u_tau[0]]]
    row[:] = 1e6
    c._inputs.run()
    assert np.array_equal(sol.P[p_rows], tick_P) and np.array_equal(c._UP[up_rows], tick_UP)
    assert np.array_equal(c._UP[c._up_u], c._req_hist)
    assert np.all(row == c._ub[0]) and c._ub[0] == 250.0


def test_a_bad_copy_is_refused_by_name():
    a, b = np.zeros(4), np.zeros(3)
    with pytest.raises(ValueError, match="src has 4 elements, dst 3"):
        Copy(a, b)
    with pytest.raises(ValueError, match="dst must be a 1-D float64"):
        Copy(a, np.zeros((2, 2)))
    with pytest.raises(ValueError, match="op 'max'"):
        Copy(a[:1], b, "max")
    dst = np.array([1.0, np.nan, 5.0])
    Copy(np.array([2.0]), dst, "min").apply()
    assert dst[0] == 1.0 and np.isnan(dst[1]) and dst[2] == 2.0     # numpy.minimum's NaN
    x = ca.MX.sym("x", 3)
    with pytest.raises(ValueError, match="f input i0 needs a contiguous float64 buffer of 3 elements"):
        StageInputs(ca.Function("f", [x], [2 * x]), [np.zeros(2)], [np.zeros(3)], [])


def _schedule_choice(schedule, V: float, fz: float, implicit_ok: bool) -> tuple[int, int]:
    """(variant, RK4 variant) of the traction step schedule as a plain lookup: the row at the next load above fz
    (bisect), its first variant stable from 0.9 V on; ros2 where allowed and it replaces that one."""
    import bisect
    fzs, rows, dearer, implicit = schedule
    j = min(bisect.bisect_left(fzs, fz), len(fzs) - 1)
    rk4 = next((k for k, v in rows[j] if 0.9 * V >= v), 0)
    return (implicit if implicit_ok and rk4 in dearer else rk4), rk4


def test_the_traction_ticks_loads_and_variant_are_pythons():
    """The compiled tick function's loads (``WheelLoads`` at the measured a_x, or at start-up the motors' or the
    driver's torque over R m capped at node 0's friction) and integrator variant (the step schedule's lookup)
    against the same in Python, bit for bit, over random speeds, accelerations, torques and validity flags."""
    from hil_runtime.control.traction_inputs import FEED
    from hil_runtime.control.traction_model import WheelLoads
    from hil_runtime.models.constants import G_MPS2
    cfg = load_traction_config(ROOT / "configs/controllers/pre_nmpc.yaml")
    c = TractionNMPC(cfg, VEH, FrictionMap([(0.0, 1.0), (10.0, 0.3)]), 0.01, codegen=True)
    loads = WheelLoads(VEH, c._lay.wheels)
    R, m, ig = VEH.wheel.radius_m, VEH.chassis.mass_kg, c._ig[0]
    rng = np.random.default_rng(5)
    seen = set()
    for _ in range(400):
        V, ax = float(rng.uniform(0.0, 40.0)), float(rng.normal(0.0, 4.0))
        ax_ok, motor_ok, implicit_ok = (bool(b) for b in rng.integers(0, 2, 3))
        tau_meas, tau_d = float(rng.uniform(-50, 400)), float(rng.uniform(-50, 400))
        c._x0[c._lay.x_tau[0]] = tau_meas
        c._feed[:len(FEED) + 1] = [float(rng.uniform(0, 60)), V, ax if ax_ok else 0.0, ax_ok, motor_ok,
                                   implicit_ok, tau_d]
        c._inputs.evaluate()
        mu0 = float(c._MU[0, 0])
        torque = tau_meas if motor_ok else tau_d
        ax_used = ax if ax_ok else min(max(torque, 0.0) * ig / R / m, mu0 * G_MPS2)
        fz = loads(ax_used)
        assert np.array_equal(c._fz, fz)
        want = _schedule_choice(c._tick_schedule, V, max(fz), implicit_ok)
        assert tuple(c._variant_out) == want
        seen.add(want)
    assert len({v for v, _ in seen}) >= 4 and any(v != r for v, r in seen)   # several variants, ros2 among them


def test_a_retried_ros2_tick_runs_the_rk4_variant_and_updates_the_delay_estimate_once():
    """A tick whose QP fails with the ros2 variant runs again with the RK4 one (the stage inputs run twice in that
    step): the variant is the RK4 one, the step solves, and the delay estimator's state is that of a twin
    controller on the same inputs whose tick did not fail (updated once)."""
    from hil_runtime.benchmarks.traction_nmpc import ModelPlant
    cfg = load_traction_config(ROOT / "configs/controllers/pre_nmpc.yaml")
    fmap = FrictionMap([(0.0, 1.0), (10.0, 0.3)])
    a, b = (TractionNMPC(cfg, VEH, fmap, 0.01, codegen=True) for _ in range(2))
    assert b._inputs_in_tick
    plant = ModelPlant(VEH, fmap, 0.01, 0.1, 6.0)
    drv = DriverDemand(motor_torque_Nm=VEH.motor.max_torque_Nm, valid=True)
    implicit = a._tick_schedule[3]
    sent, retried = None, 0
    for k in range(200):
        inp = ControlInput(t_s=0.01 * k, estimate=plant.estimate(0.01 * k, imu=True), driver=drv,
                           last_request_Nm=sent)
        inject = int(b.solver.variant[0]) == implicit and retried < 3 and k % 7 == 0   # ros2 last tick
        if inject:
            b.solver.inject_failure(1)
        out_a, out_b = a.step(inp), b.step(inp)
        if inject and b._variant_out[0] == implicit:          # this tick's choice was ros2: it ran again
            assert out_b.solver_status == 0 and b.solver.variant[0] == b._variant_out[1] != implicit
            retried += 1
        assert np.array_equal(a._delay_est[0].next, b._delay_est[0].next)
        assert out_a.info["delay_estimate_s"] == out_b.info["delay_estimate_s"]
        plant.advance((out_a.motor_torque_Nm, 0.0))
        sent = out_a.motor_torque_Nm
    assert retried == 3 and a._delay_est[0].identified
