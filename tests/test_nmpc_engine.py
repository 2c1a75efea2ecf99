"""NMPC engine: RTI iterates converge to the IPOPT solution; failure detection; codegen == casadi."""
import casadi as ca
import numpy as np
import pytest

from hil_runtime.control.base import SOLVER_FAILED, SOLVER_FALLBACK, SOLVER_OK
from hil_runtime.codegen import compiler_available
from hil_runtime.nmpc.ocp import OCP, Model, SolverOptions, discretize, discretize_with_jacobian
from hil_runtime.nmpc.rti import RTISolver

N, TS = 20, 0.1


def pendulum_ocp():
    x, u, p = ca.SX.sym("x", 2), ca.SX.sym("u", 1), ca.SX.sym("p", 1)
    m = Model(x=x, u=u, p=p, f=ca.vertcat(x[1], -ca.sin(x[0]) - 0.2 * x[1] + u[0]), name="pend")
    return OCP(model=m, N=N, Ts=TS, residual=ca.vertcat(x[0] - p[0], 0.3 * x[1], u[0]),
               weights=np.array([10.0, 1.0, 0.5]), lbu=[-0.6], ubu=[0.6],
               h=ca.vertcat(x[1]), lh=[-np.inf], uh=[0.35],
               residual_e=ca.vertcat(x[0] - p[0]), weights_e=np.array([10.0]),
               x_scale=[1.0, 0.5], u_scale=[0.5])


def ipopt_reference(ocp, opts, x0, target):
    """The same discretised OCP (same integrator) solved to convergence by IPOPT."""
    phi = discretize(ocp.model, ocp.Ts, opts)
    X, U = ca.MX.sym("X", 2, N + 1), ca.MX.sym("U", 1, N)
    J, g, lbg, ubg = 0, [X[:, 0] - x0], [0, 0], [0, 0]
    for k in range(N):
        J += 0.5 * (10 * (X[0, k] - target) ** 2 + 0.09 * X[1, k] ** 2 + 0.5 * U[0, k] ** 2)
        g += [phi(X[:, k], U[:, k], target) - X[:, k + 1], X[1, k]]
        lbg += [0, 0, -np.inf]
        ubg += [0, 0, 0.35]
    J += 0.5 * 10 * (X[0, N] - target) ** 2
    w = ca.vertcat(ca.vec(X), ca.vec(U))
    nlp = ca.nlpsol("ref", "ipopt", {"x": w, "f": J, "g": ca.vertcat(*g)},
                    {"ipopt.print_level": 0, "print_time": 0, "ipopt.tol": 1e-12})
    lbw = np.r_[np.full(2 * (N + 1), -np.inf), np.full(N, -0.6)]
    ubw = np.r_[np.full(2 * (N + 1), np.inf), np.full(N, 0.6)]
    sol = nlp(x0=0, lbx=lbw, ubx=ubw, lbg=np.array(lbg), ubg=np.array(ubg))
    assert nlp.stats()["success"]
    wopt = np.array(sol["x"]).ravel()
    return wopt[: 2 * (N + 1)].reshape(N + 1, 2).T, wopt[2 * (N + 1):]


@pytest.mark.parametrize("integrator,qp,tol", [("rk4", "daqp", 1e-7), ("ros2", "daqp", 1e-7),
                                               ("rk4", "hpipm", 1e-3), ("radau5", "daqp", 1e-6)])
def test_rti_iterates_converge_to_ipopt(integrator, qp, tol):
    """daqp (active set) reaches IPOPT to 1e-7; hpipm's speed_abs interior point stops at ~1e-4."""
    ocp = pendulum_ocp()
    opts = SolverOptions(integrator=integrator, substeps=2, codegen=False, qp_solver=qp)
    s = RTISolver(ocp, opts)
    s.P[:] = 1.2
    x0 = np.array([0.0, 0.0])
    s.init_trajectory(x0, [0.0])
    for _ in range(30):          # RTI without shift on a fixed problem = Gauss-Newton SQP
        assert s.step(x0) == SOLVER_OK
    Xr, Ur = ipopt_reference(ocp, opts, x0, 1.2)
    assert np.max(np.abs(s.U[0] - Ur)) < tol
    assert np.max(np.abs(s.X - Xr)) < tol
    # the solution uses the bounds: input saturates, speed constraint becomes active
    assert np.isclose(s.U[0, 0], 0.6, atol=1e-6)
    assert s.X[1].max() == pytest.approx(0.35, abs=10 * tol)


def test_shift_interpolates_in_time():
    s = RTISolver(pendulum_ocp(), SolverOptions(codegen=False, substeps=1))
    s.X[0] = np.arange(N + 1) * 1.0          # x_0(t) = t / Ts
    s.U[0] = np.arange(N) * 1.0
    s.shift(0.25 * TS)
    assert np.allclose(s.X[0, :-1], np.arange(N) + 0.25)
    assert s.X[0, -1] == N                   # end held
    assert np.allclose(s.U[0], np.minimum(np.arange(N), N - 1))
    s.shift(TS)
    assert np.allclose(s.X[0, :-2], np.arange(N - 1) + 1.25)


def test_forced_failure_then_fallback_then_recovery():
    s = RTISolver(pendulum_ocp(), SolverOptions(codegen=False, substeps=1))
    s.P[:] = 1.0
    x0 = np.zeros(2)
    s.init_trajectory(x0, [0.0])
    assert s.step(x0) == SOLVER_OK
    U_before = s.U.copy()
    s.inject_failure(2)
    assert s.step(x0) == SOLVER_FAILED
    assert np.array_equal(s.U, U_before) and np.isfinite(s.X).all()   # previous solution kept
    assert s.step(x0) == SOLVER_FALLBACK
    assert s.last_info["qp_ok"] == 0.0
    assert s.step(x0) == SOLVER_OK


def test_qp_fallback_solver_is_used_and_agrees():
    a = RTISolver(pendulum_ocp(), SolverOptions(codegen=False, qp_solver="hpipm"))
    b = RTISolver(pendulum_ocp(), SolverOptions(codegen=False, qp_solver="daqp"))
    for s in (a, b):
        s.P[:] = 1.0
        s.init_trajectory(np.zeros(2), [0.0])
        for _ in range(5):
            assert s.step(np.zeros(2)) == SOLVER_OK
    assert np.max(np.abs(a.U - b.U)) < 1e-3
    # a primary that fails (injected NaN) is retried with the fallback in the same tick,
    # which sees the same NaN data here, so the failure is still reported
    c = RTISolver(pendulum_ocp(), SolverOptions(codegen=False, qp_solver="hpipm", qp_fallback="daqp"))
    c.P[:] = 1.0
    c.init_trajectory(np.zeros(2), [0.0])
    assert c.step(np.zeros(2)) == SOLVER_OK
    c.inject_failure(1)
    assert c.step(np.zeros(2)) == SOLVER_FAILED and c.last_info["qp_solver"] == "daqp"


@pytest.mark.skipif(not compiler_available(), reason="no C compiler")
def test_codegen_matches_pure_casadi(tmp_path, caplog):
    caplog.set_level("INFO", logger="hil_runtime.nmpc")
    ocp = pendulum_ocp()
    pure = RTISolver(ocp, SolverOptions(codegen=False))
    gen = RTISolver(ocp, SolverOptions(codegen=True, cache_dir=str(tmp_path)))
    assert pure.backend == "casadi" and gen.backend == "codegen"
    assert any("via codegen" in r.message for r in caplog.records)
    assert any("via casadi (codegen disabled)" in r.message for r in caplog.records)
    assert list(tmp_path.glob("qp_data_*.so")) and not list(tmp_path.glob(".*.so"))
    for s in (pure, gen):
        s.P[:] = 0.8
        s.init_trajectory(np.array([0.1, 0.0]), [0.0])
        for _ in range(3):
            s.step(np.array([0.1, 0.0]))
            s.shift(0.01)
    assert np.max(np.abs(pure.U - gen.U)) < 1e-9
    assert np.max(np.abs(pure.X - gen.X)) < 1e-9


@pytest.mark.parametrize("integrator", ["radau3", "radau5"])
def test_radau_sensitivities_match_ad_and_fine_rk4(integrator):
    """Implicit-function-theorem Jacobian of the Radau step == AD of the same map; the map
    itself agrees with a fine RK4 on a stiff linear-plus-sine test model (L-stable)."""
    x, u, p = ca.SX.sym("x", 2), ca.SX.sym("u", 1), ca.SX.sym("p", 1)
    m = Model(x=x, u=u, p=p, f=ca.vertcat(-2000.0 * (x[0] - ca.sin(x[1])), -ca.sin(x[0]) + u[0] + p[0]))
    opts = SolverOptions(integrator=integrator, substeps=2, newton_iters=4)
    F = discretize_with_jacobian(m, 0.025, opts)
    phi = discretize(m, 0.025, opts)
    z = ca.vertcat(x, u)
    J_ad = ca.Function("jad", [x, u, p], [ca.jacobian(phi(x, u, p), z)])
    ref = discretize(m, 0.025, SolverOptions(integrator="rk4", substeps=2000))
    for xv, uv in [([0.3, 0.5], 0.2), ([-1.0, 2.0], -0.4)]:
        xn, J = F(xv, uv, 0.1)
        assert np.allclose(np.array(xn), np.array(phi(xv, uv, 0.1)), atol=1e-12)
        assert np.allclose(np.array(J), np.array(J_ad(xv, uv, 0.1)), atol=1e-6)
        # 12.5 ms steps: discretisation error ~7e-3 after a transient from far off the slow manifold
        assert np.allclose(np.array(xn), np.array(ref(xv, uv, 0.1)), atol=1e-2)
        assert abs(float(xn[0]) - np.sin(float(xn[1]))) < 2e-2   # fast mode damped (|h lambda| = 25)
    fine = discretize(m, 0.025, SolverOptions(integrator=integrator, substeps=16, newton_iters=4))
    assert np.allclose(np.array(fine([-1.0, 2.0], -0.4, 0.1)), np.array(ref([-1.0, 2.0], -0.4, 0.1)), atol=1e-4)


@pytest.mark.parametrize("integrator,substeps", [("ros2", 2), ("rk4", 5)])
def test_propagated_sensitivities_equal_ad_of_the_same_map(integrator, substeps):
    """ros2: the Jacobian propagated through the substeps (d(J v)/dz terms, no AD through the
    matrix inverse) and rk4: AD in the mode with fewer operations, both == forward AD of the
    unrolled map, on the dt_nmpc prediction model (8 states, tyre forces, stiff wheel speeds)."""
    from hil_runtime.config.vehicle import load_vehicle
    from hil_runtime.control.braking_model import braking_model
    from hil_runtime.paths import resolve_config
    model, _ = braking_model(load_vehicle(resolve_config("tell_ev", "vehicles")))
    x, u, p = model.x, model.u, model.p
    opts = SolverOptions(integrator=integrator, substeps=substeps)
    F = discretize_with_jacobian(model, 0.2, opts)
    phi = discretize(model, 0.2, opts)(x, u, p)
    J_ad = ca.Function("jad", [x, u, p], [ca.jacobian(phi, ca.vertcat(x, u), {"allow_reverse": False})])
    rng = np.random.default_rng(3)
    for _ in range(4):
        xv = np.array([0.0, 20.0, 0.01, 0.05] + [66.0] * 4) + rng.normal(size=8) * [0, 2, 0.02, 0.05, 3, 3, 3, 3]
        uv = np.array([rng.uniform(-900.0, 100.0), 0.1, 0.01])
        pv = np.array([0.002, rng.uniform(0.3, 1.0), 0.02, 0.0, -300.0, 200.0])
        xn, J = (np.array(a) for a in F(xv, uv, pv))
        Jref = np.array(J_ad(xv, uv, pv))
        assert np.array_equal(xn, np.array(ca.Function("phi", [x, u, p], [phi])(xv, uv, pv)))
        assert np.max(np.abs(J - Jref)) <= 1e-9 * max(1.0, np.max(np.abs(Jref)))
        assert np.max(np.abs(Jref)) > 0.5                      # a Jacobian with something in it


def pendulum_ocp_finite():
    """The pendulum OCP with a finite (inactive) lower speed bound: the direct HPIPM binding
    needs finite input and path-constraint bounds."""
    ocp = pendulum_ocp()
    ocp.lh = [-50.0]
    return ocp


@pytest.mark.slow
@pytest.mark.skipif(not compiler_available(), reason="no C compiler")
def test_direct_hpipm_converges_to_ipopt_and_agrees_with_conic(tmp_path):
    ocp = pendulum_ocp_finite()
    solvers = {}
    for itf in ("direct", "conic"):
        opts = SolverOptions(integrator="rk4", substeps=2, codegen=True, qp_solver="hpipm", qp_interface=itf,
                             cache_dir=str(tmp_path))
        s = RTISolver(ocp, opts)
        assert s.qp_interface == itf
        s.P[:] = 1.2
        s.init_trajectory(np.zeros(2), [0.0])
        for _ in range(30):
            assert s.step(np.zeros(2)) == SOLVER_OK
        solvers[itf] = s
    assert list(tmp_path.glob("hpipm_ocp_qp_*.so"))
    Xr, Ur = ipopt_reference(ocp, opts, np.zeros(2), 1.2)
    d, c = solvers["direct"], solvers["conic"]
    assert np.max(np.abs(d.U[0] - Ur)) < 1e-3 and np.max(np.abs(d.X - Xr)) < 1e-3
    assert np.max(np.abs(d.U - c.U)) < 1e-4 and np.max(np.abs(d.X - c.X)) < 1e-4   # both IPMs stop at ~1e-5
    assert d.last_info["qp_violation"] < 1e-8


@pytest.mark.skipif(not compiler_available(), reason="no C compiler")
def test_the_direct_ticks_shift_in_c_is_the_matrix_shift(tmp_path):
    """The compiled tick shifts X and U in place (C); the same warm start shifted by the cached matrices
    of the conic path gives the same trajectories, for fractional, whole, zero and beyond-horizon dt."""
    s = RTISolver(pendulum_ocp_finite(), SolverOptions(substeps=1, codegen=True, cache_dir=str(tmp_path)))
    m = RTISolver(pendulum_ocp_finite(), SolverOptions(substeps=1, codegen=False))
    assert s._fused and not m._fused
    rng = np.random.default_rng(3)
    for dt in (0.25 * TS, TS, 0.0, 2.5 * TS, 40 * TS):
        X, U = rng.normal(size=s.X.shape), rng.normal(size=s.U.shape)
        for sol in (s, m):
            sol.X[...], sol.U[...] = X, U
            sol.shift(dt)
        assert np.allclose(s.X, m.X, rtol=0, atol=1e-15) and np.array_equal(s.U, m.U), dt
        assert (dt == 0) == np.array_equal(s.X, X)


@pytest.mark.skipif(not compiler_available(), reason="no C compiler")
def test_direct_hpipm_failure_is_detected(tmp_path):
    s = RTISolver(pendulum_ocp_finite(), SolverOptions(substeps=1, codegen=True, cache_dir=str(tmp_path)))
    assert s.qp_interface == "direct"
    s.P[:] = 1.0
    s.init_trajectory(np.zeros(2), [0.0])
    assert s.step(np.zeros(2)) == SOLVER_OK
    U_before = s.U.copy()
    s.inject_failure(2)
    assert s.step(np.zeros(2)) == SOLVER_FAILED
    assert np.array_equal(s.U, U_before)
    assert s.step(np.zeros(2)) == SOLVER_FALLBACK and s.last_info["qp_ok"] == 0.0
    assert s.step(np.zeros(2)) == SOLVER_OK


def test_direct_interface_refuses_what_it_cannot_do():
    with pytest.raises(ValueError, match="bound is infinite"):
        RTISolver(pendulum_ocp(), SolverOptions(codegen=True, qp_interface="direct"))
    with pytest.raises(ValueError, match="codegen is off"):
        RTISolver(pendulum_ocp_finite(), SolverOptions(codegen=False, qp_interface="direct"))
    assert RTISolver(pendulum_ocp_finite(), SolverOptions(codegen=False)).qp_interface == "conic"


def test_integrator_variant_equals_a_solver_built_with_that_many_substeps():
    ocp = pendulum_ocp()
    multi = RTISolver(ocp, SolverOptions(integrator="rk4", substeps=8, substep_variants=(1,), codegen=False))
    runs = {}
    for variant, sub in ((0, 8), (1, 1)):
        single = RTISolver(ocp, SolverOptions(integrator="rk4", substeps=sub, codegen=False))
        for s in (multi, single):
            s.P[:] = 1.2
            s.init_trajectory(np.array([0.3, 0.0]), [0.0])
        multi.set_variant(variant)
        for _ in range(3):
            multi.step(np.array([0.3, 0.0]))
            single.step(np.array([0.3, 0.0]))
        assert np.max(np.abs(multi.X - single.X)) < 1e-12
        runs[variant] = multi.X.copy()
    assert np.max(np.abs(runs[0] - runs[1])) > 1e-8       # the variants do integrate differently (RK4 error)
    with pytest.raises(ValueError, match="variant 2"):
        multi.set_variant(2)


def test_a_variant_of_another_integrator_and_the_retry_of_a_failed_tick():
    """substep_variants may name another integrator ((integrator, n): the same as a solver built with it); a
    tick whose QP fails runs again with ``retry_variant`` in the same step, X and U kept from before it, and
    only the retry's result counts (here the first run's QP gradient is NaN)."""
    ocp, x0 = pendulum_ocp(), np.array([0.3, 0.0])
    multi = RTISolver(ocp, SolverOptions(integrator="rk4", substeps=8, substep_variants=(("ros2", 2),),
                                         codegen=False))
    single = RTISolver(ocp, SolverOptions(integrator="ros2", substeps=2, codegen=False))
    ref = RTISolver(ocp, SolverOptions(integrator="rk4", substeps=8, codegen=False))
    for s in (multi, single, ref):
        s.P[:] = 1.2
        s.init_trajectory(x0, [0.0])
    multi.set_variant(1)
    for _ in range(2):
        assert multi.step(x0) == SOLVER_OK and single.step(x0) == SOLVER_OK and ref.step(x0) == SOLVER_OK
    assert np.max(np.abs(multi.X - single.X)) < 1e-12
    ref.X[:], ref.U[:] = multi.X, multi.U
    multi.inject_failure(1)
    assert multi.step(x0, retry_variant=0) == SOLVER_OK and multi.fail_count == 0
    assert int(multi.variant[0]) == 0
    ref.step(x0)
    assert np.max(np.abs(multi.X - ref.X)) < 1e-12 and np.max(np.abs(multi.U - ref.U)) < 1e-12
    multi.inject_failure(2)                                   # the retry fails too: one failure counted
    assert multi.step(x0, retry_variant=1) == SOLVER_FAILED and multi.fail_count == 1
    with pytest.raises(ValueError, match=r"substep_variants: \('euler', 2\) is not a count"):
        RTISolver(ocp, SolverOptions(substep_variants=(("euler", 2),), codegen=False))


def test_nan_from_the_model_is_caught_before_the_qp():
    """A diverged prediction (here: NaN parameter) fails the tick without calling any QP solver
    (casadi's hpipm would print the whole QP), and the previous solution stays."""
    s = RTISolver(pendulum_ocp(), SolverOptions(codegen=False, substeps=1, qp_fallback="daqp"))
    s.P[:] = 1.0
    s.init_trajectory(np.zeros(2), [0.0])
    assert s.step(np.zeros(2)) == SOLVER_OK
    U_before = s.U.copy()
    s.P[0, 3] = np.nan
    assert s.step(np.zeros(2)) == SOLVER_FAILED
    assert s.last_info["qp_solver"] == "none" and np.array_equal(s.U, U_before)
    s.P[0, 3] = 1.0
    assert s.step(np.zeros(2)) == SOLVER_OK


def test_rollout_cold_start_is_the_simulated_model():
    ocp = pendulum_ocp()
    opts = SolverOptions(integrator="rk4", substeps=2, codegen=False)
    s = RTISolver(ocp, opts)
    s.P[:] = 1.0
    s.init_trajectory(np.array([0.2, 0.0]), [0.3], rollout=True)
    phi = discretize(ocp.model, ocp.Ts, opts)
    for k in range(N):
        assert np.allclose(s.X[:, k + 1], np.array(phi(s.X[:, k], s.U[:, k], s.P[:, k])).ravel(), atol=1e-12)
    assert abs(s.X[0, -1] - 0.2) > 0.1           # it moved: not the constant initial guess


@pytest.mark.slow
@pytest.mark.skipif(not compiler_available(), reason="no C compiler")
def test_direct_hpipm_state_bounds_match_conic(tmp_path):
    """States bounded at stages 1..N (HPIPM's idxbx path): the speed limit of the pendulum as a box
    bound on x[1] instead of a path constraint; direct and conic agree and respect it."""
    ocp = pendulum_ocp_finite()
    ocp.h, ocp.lh, ocp.uh, ocp.h_scale = None, None, None, None
    ocp.lbx, ocp.ubx = [-np.inf, -1.0], [np.inf, 0.35]
    res = {}
    for itf in ("direct", "conic"):
        s = RTISolver(ocp, SolverOptions(integrator="rk4", substeps=2, codegen=True, qp_interface=itf,
                                         cache_dir=str(tmp_path)))
        assert s.qp_interface == itf
        s.P[:] = 1.2
        s.init_trajectory(np.zeros(2), [0.0])
        for _ in range(30):
            assert s.step(np.zeros(2)) == SOLVER_OK
        res[itf] = (s.X.copy(), s.U.copy())
    (Xd, Ud), (Xc, Uc) = res["direct"], res["conic"]
    assert Xd[1, 1:].max() == pytest.approx(0.35, abs=1e-4)      # the bound is active ...
    assert Xd[1, 1:].max() <= 0.35 + 1e-6                       # ... and respected
    assert np.max(np.abs(Xd - Xc)) < 1e-3 and np.max(np.abs(Ud - Uc)) < 1e-3   # IPM tolerances (cf. IPOPT test)
