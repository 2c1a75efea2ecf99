"""tools/bench_acados.py gives acados the QP ours solves: its scaled OCP (``scaled_ocp``) linearises to
the same scaled stage blocks as the original OCP under ours' scaling (no acados needed: casadi only)."""
import importlib.util
import sys
from pathlib import Path

import numpy as np

from hil_runtime.benchmarks import traction_nmpc
from hil_runtime.nmpc.qp_functions import STAGE_OUTPUTS, build_stage_function

ROOT = Path(__file__).resolve().parents[1]


def _bench():
    spec = importlib.util.spec_from_file_location("bench_acados", ROOT / "tools" / "bench_acados.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod                       # its dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


def test_scaled_ocp_has_ours_qp():
    bench = _bench()
    ctrl = traction_nmpc.make_controller(10, codegen=False)
    traction_nmpc.closed_loop(ctrl, 30)                 # a warm start away from the defaults
    s = ctrl.solver
    ocp, opts = s.ocp, s.opts
    d = ocp.defaults()
    sx, su, sh = d["x_scale"][:, None], d["u_scale"][:, None], d["h_scale"][:, None]
    assert not (np.allclose(sx, 1) and np.allclose(su, 1))      # the check would be empty
    socp = bench.scaled_ocp(ocp)
    sd = socp.defaults()
    assert np.all(sd["x_scale"] == 1) and np.all(sd["u_scale"] == 1) and np.all(sd["h_scale"] == 1)
    X, U, P = s.X.copy(), s.U.copy(), s.P.copy()
    U[:, 3] = np.clip(U[:, 3] * 0.9 + 1.0, s.LBU[:, 3], s.UBU[:, 3])   # an input off the warm start
    x0 = X[:, 0] + 0.01 * d["x_scale"]
    f_orig, f_scaled = build_stage_function(ocp, opts), build_stage_function(socp, opts)
    for variant in range(len(opts.substep_variants) + 1):
        orig = f_orig(X, U, P, x0, s.LBU, s.UBU, s.LBX, s.UBX, s.LH, s.UH, variant)
        scaled = f_scaled(X / sx, U / su, P, x0 / sx[:, 0], s.LBU / su, s.UBU / su,
                          s.LBX / sx, s.UBX / sx, s.LH / sh, s.UH / sh, variant)
        for name, a, b in zip(STAGE_OUTPUTS, orig, scaled):
            a, b = np.array(a), np.array(b)
            fin = np.isfinite(a)
            assert np.array_equal(fin, np.isfinite(b)), name
            scale = max(1.0, float(np.abs(a[fin]).max())) if fin.any() else 1.0
            assert np.allclose(a[fin], b[fin], rtol=1e-9, atol=1e-9 * scale), (name, variant)


def test_ours_phi_jac_is_acados_own_function_of_the_same_map():
    """The function bench_acados compiles in place of acados' ``<name>_dyn_disc_phi_fun_jac``: the same
    phi as the disc_dyn_expr acados gets, and its Jacobian laid out as acados' own ([d/du, d/dx]^T of
    phi, u the inputs acados keeps), equal to AD of that expression; on both controllers' OCPs."""
    import casadi as ca

    from hil_runtime.benchmarks import braking_nmpc
    from hil_runtime.nmpc.ocp import discretize
    bench = _bench()
    traction = traction_nmpc.make_controller(10, codegen=False)
    traction_nmpc.closed_loop(traction, 30)             # warm starts away from the defaults
    braking, _, _ = braking_nmpc.closed_loop(17, steps=5, warmup=0)
    solvers = [traction.solver, braking.solver]
    rng = np.random.default_rng(5)
    for s in solvers:
        socp = bench.scaled_ocp(s.ocp)
        m = socp.model
        for form in (bench.soft_form(socp), bench.slack_form(socp)):
            f = bench.ours_phi_jac(socp, form, s.opts, "hil_test")
            assert f.name() == "hil_test_dyn_disc_phi_fun_jac"
            phi = discretize(m, socp.Ts, s.opts)(m.x, form.u_full, m.p)       # acados' disc_dyn_expr
            ref = ca.Function("ref", [m.x, form.u, m.p], [phi, ca.jacobian(phi, ca.vertcat(form.u, m.x)).T])
            nu = form.u.numel()
            for _ in range(3):
                x = np.array(s.X[:, 0] / s.ocp.defaults()["x_scale"]) * (1 + 0.05 * rng.normal(size=m.nx))
                u = rng.uniform(0.1, 0.9, nu)
                p = np.array(s.P[:, 0])
                got, want = [np.array(a) for a in f(x, u, p)], [np.array(a) for a in ref(x, u, p)]
                assert got[1].shape == (nu + m.nx, m.nx) and np.abs(want[1]).max() > 0.5
                assert np.array_equal(got[0], want[0])
                assert np.max(np.abs(got[1] - want[1])) <= 1e-9 * max(1.0, np.abs(want[1]).max())


def test_acados_best_variant_is_one_that_reaches_ours_solution():
    """The best variant is the one ours fares worst against among those whose first input is within the stated
    tolerance of ours' on every tick (a faster one that stops elsewhere is reported, not taken), among acados' own
    model functions (its AD of ours' map, its ERK/IRK) unless asked for ours' phi_jac in its place; a tick either
    solver failed counts as over."""
    bench = _bench()
    ours = {"u0": np.array([1.0, 2.0, 3.0]), "status": np.array([0, 0, 0])}
    elsewhere = {"u0": np.array([1.0, 2.1, 3.0]), "status": np.array([0, 0, 0])}
    failed = {"u0": np.array([1.0, 2.0, 3.0]), "status": np.array([0, 1, 0])}
    assert bench._ticks_over(elsewhere, ours, 3, 0.04) == 1 and bench._ticks_over(failed, ours, 3, 0.04) == 1
    assert bench._ticks_over(ours, ours, 3, 0.04) == 0
    rows = [{"solver": "ours", "ours_over": 1.0, "n_over": 0},
            {"solver": "acados soft, partial to 10", "ours_over": 0.83, "n_over": 259},
            {"solver": "acados soft, partial to 10, tol_comp 1e-08", "ours_over": 0.79, "n_over": 2},
            {"solver": "acados soft, full cond.", "ours_over": 0.71, "n_over": 0},
            {"solver": "acados soft, full cond., ERK/IRK", "ours_over": 0.95, "n_over": 44},
            {"solver": "acados soft, full cond., ours' phi_jac", "ours_over": 0.77, "n_over": 0},
            {"solver": "acados soft, partial to 10, ours' phi_jac, tol_comp 1e-08", "ours_over": 0.9, "n_over": 1}]
    assert [bench.model_fun_of(r["solver"]) for r in rows[1:]] == ["ad", "ad", "ad", "native", "ours", "ours"]
    assert bench.best_row({}, rows, ("ad",))["solver"] == "acados soft, full cond."
    assert bench.best_row({}, rows, ("ours",))["solver"] == "acados soft, full cond., ours' phi_jac"
    assert bench.best_row({}, rows, ("native",)) is None
    assert bench.best_row({}, rows)["ours_over"] == 0.71          # acados' own: its AD and its ERK/IRK
    native_same = {"solver": "acados soft, full cond., ERK/IRK, tol_comp 1e-08", "ours_over": 0.74, "n_over": 0}
    assert bench.best_row({}, rows + [native_same]) is native_same
    assert bench.best_row({}, rows[:3]) is None


def test_acados_native_integrator_of_each_of_ours():
    """acados' own integrator in place of each of ours': rk4 -> its 4-stage ERK, the implicit ones -> its IRK
    (radau: Radau IIA with ours' stage count), each with ours' steps per shooting interval."""
    from hil_runtime.nmpc.ocp import SolverOptions
    bench = _bench()
    assert bench.native_integrator(SolverOptions(integrator="rk4", substeps=25)) == {
        "integrator_type": "ERK", "sim_method_num_stages": 4, "sim_method_num_steps": 25}
    ros2 = bench.native_integrator(SolverOptions(integrator="ros2", substeps=4))
    assert ros2 == {"integrator_type": "IRK", "sim_method_num_steps": 4, **bench.NATIVE_IRK}
    radau = bench.native_integrator(SolverOptions(integrator="radau5", substeps=2))
    assert radau["collocation_type"] == "GAUSS_RADAU_IIA" and radau["sim_method_num_stages"] == 3
    assert radau["sim_method_num_steps"] == 2
