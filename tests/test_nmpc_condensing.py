"""HPIPM condensing and x0 elimination in the direct binding: the same QP, the same solution.

The QPs are real ones: the stage blocks of the traction NMPC (pre_nmpc, N = 10) and of dt_nmpc
(N = 17) after closed-loop ticks against their own models (the NMPC benchmarks' loops), solved
again by each QP form. Closed loops: the README's numbers with the default (partial) condensing.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

from hil_runtime.benchmarks import braking_nmpc, traction_nmpc
from hil_runtime.codegen import compiler_available
from hil_runtime.config.scenario import load_scenario, with_conditions
from hil_runtime.nmpc import hpipm_direct
from hil_runtime.plan import resolve
from hil_runtime.harness.lockstep import run_lockstep

pytestmark = pytest.mark.skipif(not (compiler_available() and hpipm_direct.available()),
                                reason="no C compiler or no HPIPM in the casadi package")

# converged to machine precision (HPIPM stops at iter_max with residuals ~1e-15): the forms must agree
EXACT = {"mode": "robust", "iter_max": 300, "tol_stat": 1e-14, "tol_eq": 1e-14, "tol_ineq": 1e-14,
         "tol_comp": 1e-14}


@pytest.fixture(scope="module")
def traction_solver():
    ctrl = traction_nmpc.make_controller(10)
    traction_nmpc.closed_loop(ctrl, 139)          # at the mu drop: a slip constraint relaxed by its slack
    return ctrl.solver


@pytest.fixture(scope="module")
def braking_solver():
    ctrl, _, status = braking_nmpc.closed_loop(17, steps=150, warmup=0)
    assert np.all(status == 0)
    return ctrl.solver


def _solve(solver, condensing, cond_stages=0, eliminate_x0=True, options=EXACT):
    qp, _, dw = solver.direct_qp(condensing, cond_stages, eliminate_x0, options=options)
    qp.solve()
    return qp, dw


@pytest.mark.parametrize("ocp", ["traction_solver", "braking_solver"])
def test_each_condensing_mode_equals_the_uncondensed_qp(ocp, request):
    solver = request.getfixturevalue(ocp)
    ref_qp, ref = _solve(solver, "none")
    assert ref_qp.info[3] < 1e-10 and ref_qp.info[2] < 1e-10          # stationarity, feasibility
    assert np.abs(ref).max() > 1e-3                                     # a real step, not zero
    for cond, n2 in (("partial", 2), ("partial", 0), ("full", 0)):
        qp, dw = _solve(solver, cond, n2)
        assert qp.condensing == cond
        assert qp.cond_stages == (n2 or hpipm_direct.default_cond_stages(solver.N) if cond == "partial" else 1)
        assert np.max(np.abs(dw - ref)) < 1e-8, (cond, n2)


@pytest.mark.parametrize("ocp", ["traction_solver", "braking_solver"])
def test_slack_inputs_as_soft_constraints_give_the_same_solution(ocp, request):
    """The OCPs' slack inputs (traction eps_FL, eps_FR; dt_nmpc eps_V, eps_alphaR, the latter in two
    rows) leave the QP as HPIPM soft constraints: one QP input per stage instead of three, and in
    each condensing mode the slack-input QP's step to 1e-8, the slacks recovered included."""
    solver = request.getfixturevalue(ocp)
    assert solver.soft_slacks is not None and solver.soft_slacks.n == 2
    assert solver.describe()["soft_slacks"] == 2
    # dt_nmpc's |alpha_R| rows (the same expression, eps_alphaR on opposite sides) are one HPIPM row
    assert solver.soft_slacks.merged_into == ((-1, -1, 1) if ocp == "braking_solver" else ())
    ref_qp, ref = _solve(solver, "none")
    nz = solver.nx + solver.nu
    du = ref[:solver.N * nz].reshape((nz, solver.N), order="F")[solver.nx + 1:]
    eps = solver.U[1:] + solver.u_scale[1:, None] * du                 # the slacks after this step
    for cond in ("none", "partial", "full"):
        qp, _, dw = solver.direct_qp(cond, options=EXACT, soft=True)
        qp.solve()
        assert qp.soft is not None and qp.soft.soft_rows == solver.nh
        assert qp.info[3] < 1e-10 and qp.info[2] < 1e-10, cond
        assert np.max(np.abs(dw - ref)) < 1e-8, cond
    assert eps.max() > 1e-4                                 # a slack in use: the soft side binds


def test_only_pure_slacks_are_taken_as_soft():
    """A slack that also enters the dynamics, or shares its residual row, stays an input."""
    import casadi as ca
    from hil_runtime.nmpc.ocp import OCP, Model
    from hil_runtime.nmpc.slacks import find_soft_slacks
    x, u, p = ca.SX.sym("x"), ca.SX.sym("u", 2), ca.SX.sym("p", 0)

    def ocp(f, residual):
        return OCP(model=Model(x=x, u=u, p=p, f=f), N=3, Ts=0.1, residual=residual, weights=np.ones(2),
                   lbu=np.array([-1.0, 0.0]), ubu=np.array([1.0, 5.0]), h=x + u[1], lh=np.zeros(1),
                   uh=np.full(1, 9.0))
    assert find_soft_slacks(ocp(-x + u[0], ca.vertcat(u[0], u[1]))).slack_of_row == (0,)
    assert find_soft_slacks(ocp(-x + u[0] + u[1], ca.vertcat(u[0], u[1]))) is None
    assert find_soft_slacks(ocp(-x + u[0], ca.vertcat(u[0], u[1] + x))) is None
    assert find_soft_slacks(ocp(-x + u[0], ca.vertcat(u[0] + u[1], u[1]))) is None


def test_two_rows_of_one_slack_on_opposite_sides_of_one_expression_are_merged():
    """g - eps <= a and g + eps >= b (one slack, coefficients -1 and +1) become one two-sided row; not when the
    expressions differ, the coefficients have the same sign or differ in size; a bad merge is refused."""
    import casadi as ca
    from hil_runtime.nmpc.ocp import OCP, Model
    from hil_runtime.nmpc.slacks import SoftSlacks, check_soft_slacks, find_soft_slacks
    x, u, p = ca.SX.sym("x"), ca.SX.sym("u", 2), ca.SX.sym("p", 0)

    def soft(h):
        return find_soft_slacks(OCP(model=Model(x=x, u=u, p=p, f=-x + u[0]), N=3, Ts=0.1,
                                    residual=ca.vertcat(u[0], u[1]), weights=np.ones(2),
                                    lbu=np.array([-1.0, 0.0]), ubu=np.array([1.0, 5.0]), h=h,
                                    lh=np.array([-9.0, -0.1]), uh=np.array([0.1, 9.0])))
    g = ca.sin(x) * x
    assert soft(ca.vertcat(g - u[1], g + u[1])).merged_into == (-1, 0)
    assert soft(ca.vertcat(g - u[1], 2 * g + u[1])).merged_into == ()
    assert soft(ca.vertcat(g - u[1], g - u[1])).merged_into == ()
    assert soft(ca.vertcat(g - u[1], g + 2 * u[1])).merged_into == ()
    with pytest.raises(ValueError, match="row 0 merged into row 1: expected an earlier unmerged row"):
        check_soft_slacks(SoftSlacks(1, (0, 0), (1, -1)), 2, 2)


@pytest.mark.parametrize("target", [-1.0, 1.0])
def test_a_merged_row_relaxes_either_side_as_its_two_rows_did(target, tmp_path):
    """One slack keeps g = x within +-0.1 through two rows (x - eps <= 0.1, x + eps >= -0.1) while the cost pulls
    x towards ``target``: with the rows merged into one HPIPM row, each side binds as in the slack-input QP
    (the step to 1e-8, the slack recovered), whichever side the target is on."""
    import casadi as ca
    from hil_runtime.nmpc.ocp import OCP, Model, SolverOptions
    from hil_runtime.nmpc.rti import RTISolver
    x, u, p = ca.SX.sym("x"), ca.SX.sym("u", 2), ca.SX.sym("p", 0)
    ocp = OCP(model=Model(x=x, u=u, p=p, f=-x + u[0]), N=5, Ts=0.1,
              residual=ca.vertcat(x - target, 0.1 * u[0], 10 * u[1]),
              weights=np.ones(3), lbu=np.array([-5.0, 0.0]), ubu=np.array([5.0, 10.0]),
              h=ca.vertcat(x - u[1], x + u[1]), lh=np.array([-9.0, -0.1]), uh=np.array([0.1, 9.0]))
    s = RTISolver(ocp, SolverOptions(substeps=2, qp_interface="direct", qp_condensing="none",
                                     cache_dir=str(tmp_path)))
    assert s.soft_slacks.merged_into == (-1, 0)
    x0 = np.array([0.0])
    s.init_trajectory(x0, [0.0, 0.0])
    for _ in range(3):                  # from a plan whose slack is in use (the soft rows' linear costs not 0)
        assert s.step(x0) == 0
    assert s.U[1].max() > 1e-3
    ref_qp, ref = _solve(s, "none")
    nz = 3
    eps = (s.U[1] + ref[:s.N * nz].reshape((nz, s.N), order="F")[2])        # the slack after this step
    xs = ref[:s.N * nz + 1].reshape(-1)[0::nz][1:]                          # dx of stages 1..N-1
    assert eps.max() > 1e-3 and np.sign(xs.mean() + s.X[0, 1:].mean()) == np.sign(target)   # that side binds
    for cond in ("none", "partial", "full"):
        qp, _, dw = s.direct_qp(cond, options=EXACT, soft=True)
        qp.solve()
        assert qp.soft.merged_into == (-1, 0)
        assert np.max(np.abs(dw - ref)) < 1e-8, cond


def test_eliminated_x0_is_the_box_form_in_fewer_iterations(traction_solver):
    """With the solver's own options: the same step within the IPM tolerance, one iteration fewer
    (x0 as a zero-width box costs the IPM one; the eliminated form has no such constraint)."""
    box_qp, box = _solve(traction_solver, "none", eliminate_x0=False, options=None)
    el_qp, el = _solve(traction_solver, "none", options=None)
    assert box_qp.info[0] == el_qp.info[0] == 0
    assert np.max(np.abs(el - box)) < 1e-3
    dx0 = traction_solver.stage_blocks()["lbs"][:traction_solver.nx, 0]      # = ubs: the measured state
    assert np.array_equal(el[:traction_solver.nx], dx0)                        # exactly, not within a tolerance
    assert el_qp.info[1] < box_qp.info[1]


def test_auto_condensing_by_dense_qp_size_and_a_bad_choice_is_refused(traction_solver):
    """auto: full condensing for the small dense QPs (N x QP inputs) the measured builds solve faster so."""
    assert traction_solver.condensing == "full"                          # N = 10, one QP input (soft slacks)
    assert hpipm_direct.auto_condensing(10, 1, "GENERIC") == "full"
    assert hpipm_direct.auto_condensing(10, 3, "GENERIC") == "partial"
    assert hpipm_direct.auto_condensing(50, 1, "X64_INTEL_HASWELL") == "full"
    assert hpipm_direct.auto_condensing(34, 3, "X64_INTEL_HASWELL") == "partial"
    assert hpipm_direct.auto_condensing(3, 30, "GENERIC") == "none"
    with pytest.raises(ValueError, match="qp condensing 'dense'"):
        traction_solver.direct_qp("dense")
    with pytest.raises(ValueError, match="cond_stages 11: expected 1 to N = 10"):
        traction_solver.direct_qp("partial", 11)


def test_the_controller_config_refuses_cond_stages_beyond_the_horizon():
    from hil_runtime.config.loader import ConfigError
    with pytest.raises(ConfigError, match="qp_cond_stages"):
        traction_nmpc.make_controller(10, qp_cond_stages=12)


@pytest.mark.slow
def test_closed_loops_keep_the_readme_numbers_with_condensing_and_soft_slacks(tmp_path):
    """mu_step at 100 ms: pre_nmpc peak slip 0.025 (README delay table); u_turn dt_nmpc: entry 31.8 km/h
    (README braking table); each within 0.002 / 0.1 km/h of the run with the uncondensed slack-input QP."""
    res = {}
    for ctrl, sc, metric in (("pre_nmpc", "mu_step", "peak_front_slip_after_drop"),
                             ("dt_nmpc", "u_turn", "entry_speed_kph")):
        for cond in ("auto", "none"):
            r = run_lockstep(resolve(with_conditions(load_scenario(sc), "paper"), ctrl,
                                     cli_overrides={"qp_condensing": cond, "qp_soft_slacks": cond == "auto"}),
                             tmp_path / f"{ctrl}_{cond}")
            res[ctrl, cond] = r.summary["metrics"][metric]
            solver = r.summary["runtime"]["solver"]            # the run says how it computed
            assert solver["qp_interface"] == "direct" and solver["model_functions"] == "codegen"
            assert solver["condensing"] == ("full" if cond == "auto" else "none")
            assert solver["soft_slacks"] == (2 if cond == "auto" else 0)
            assert solver["blasfeo_target"] == hpipm_direct.blasfeo_build()
    # the figures docs/results.md prints (delay table: 0.025; U-turn table, paper conditions: 31.8 km/h), to
    # their printed digits: a change to the solver path must re-measure those tables. The requirements they
    # stand for: peak slip < 0.05 (the must-show) and an entry at or below V_max (16) of the arc (31.9 km/h)
    assert res["pre_nmpc", "auto"] < 0.05 and res["dt_nmpc", "auto"] <= 3.6 * math.sqrt(0.8 * 9.81 / 0.1)
    assert res["pre_nmpc", "auto"] == pytest.approx(0.025, abs=0.002)
    assert res["pre_nmpc", "auto"] == pytest.approx(res["pre_nmpc", "none"], abs=0.002)
    assert res["dt_nmpc", "auto"] == pytest.approx(31.8, abs=0.1)
    assert res["dt_nmpc", "auto"] == pytest.approx(res["dt_nmpc", "none"], abs=0.1)


def _acados_or_skip():
    """acados' build, skipped only where it cannot run: a CPU without AVX2/FMA (every CPU off x86-64
    Linux, where no wheel of it exists). Elsewhere it is installed with the package, so its absence fails."""
    from hil_runtime.nmpc import blas_builds
    missing = blas_builds.cpu_missing()
    if missing:
        pytest.skip(f"this CPU lacks {', '.join(missing)}, which acados' BLASFEO build needs")
    return blas_builds.acados_build()


@pytest.mark.parametrize("ocp", ["traction_solver", "braking_solver"])
def test_the_avx2_build_solves_the_same_qps_as_the_casadi_wheels(ocp, request):
    """Upstream HPIPM on the AVX2 BLASFEO (acados' build) against the casadi wheel's fork on GENERIC:
    each condensing mode gives the casadi build's uncondensed solution to 1e-8."""
    from hil_runtime.nmpc import blas_builds
    acados, casadi_build = _acados_or_skip(), blas_builds.casadi_build()
    assert acados.target == "X64_INTEL_HASWELL" and casadi_build.target == "GENERIC"
    solver = request.getfixturevalue(ocp)
    ref_qp, _, ref = solver.direct_qp("none", options=EXACT, build=casadi_build)
    ref_qp.solve()
    assert ref_qp.build is casadi_build and ref_qp.info[3] < 1e-10
    for cond, n2 in (("none", 0), ("partial", 2), ("partial", 0), ("full", 0)):
        qp, _, dw = solver.direct_qp(cond, n2, options=EXACT, build=acados)
        assert qp.solve() in (0, 1)                     # converged, or at iter_max with residuals ~1e-15
        assert qp.build is acados and qp.info[3] < 1e-10
        assert np.max(np.abs(dw - ref)) < 1e-8, (cond, n2)


def test_both_hpipm_builds_share_one_process_without_a_clash(traction_solver):
    """acados' libraries are renamed (sonames) when cached: with them loaded, casadi's own hpipm plugin
    still loads its own libhpipm and solves a QP, and both libraries are mapped side by side."""
    import casadi as ca
    acados = _acados_or_skip()
    qp, _, _ = traction_solver.direct_qp("partial", build=acados)
    assert qp.solve() == 0
    x = ca.SX.sym("x", 2)
    solver = ca.qpsol("q", "hpipm", {"x": x, "f": ca.sumsqr(x - ca.DM([1.0, -2.0])), "g": x[0] + x[1]},
                      {"error_on_fail": False, "print_time": False, "hpipm": {"iter_max": 50}})
    sol = solver(lbg=0.0, ubg=0.0)                      # min |x - (1, -2)|^2 s.t. x0 + x1 = 0 -> (1.5, -1.5)
    assert np.allclose(np.array(sol["x"]).ravel(), [1.5, -1.5], atol=1e-6)
    maps = open("/proc/self/maps").read()
    assert "libhil_acados_hpipm.so" in maps and "libhil_acados_blasfeo.so" in maps
    from hil_runtime.nmpc import blas_builds
    assert f"{blas_builds.casadi_build().lib_dir}/libhpipm.so" in maps


def test_the_build_choice_is_named_and_a_bad_one_refused(monkeypatch):
    from hil_runtime.nmpc import blas_builds
    monkeypatch.setenv("HIL_BLASFEO", "openblas")
    with pytest.raises(ValueError, match=r"HIL_BLASFEO='openblas': expected one of auto, acados, casadi"):
        blas_builds.selected()
    monkeypatch.setenv("HIL_BLASFEO", "casadi")
    assert blas_builds.selected().name == "casadi"
    assert blas_builds.cpu_missing(("avx2", "no_such_cpu_flag")) in (["no_such_cpu_flag"],
                                                                      ["avx2", "no_such_cpu_flag"])
    monkeypatch.setenv("HIL_BLASFEO", "auto")
    acados = _acados_or_skip()
    assert blas_builds.selected() == acados          # never the slower build where the faster one runs
    assert hpipm_direct.blasfeo_build() == "X64_INTEL_HASWELL"


def test_a_broken_avx2_build_falls_back_to_the_casadi_wheels(traction_solver, tmp_path, caplog, monkeypatch):
    """auto: when the binding cannot be compiled against acados' build (here a copy of the installed
    bundle with a header gone), the QP is built against the casadi wheel's, with a warning, and solves."""
    import shutil

    from hil_runtime.nmpc import blas_builds, blas_bundle
    _acados_or_skip()
    broken = tmp_path / "bundle"
    shutil.copytree(blas_bundle.installed(), broken)
    (broken / "include" / "hpipm" / "include" / "hpipm_d_ocp_qp_ipm.h").unlink()
    monkeypatch.setattr(blas_bundle, "installed", lambda: broken)
    assert blas_builds.selected().lib_dir == broken / "lib"
    s = traction_solver
    d = s.ocp.defaults()
    idxbx = [i for i in range(s.nx) if np.isfinite(d["lbx"][i]) or np.isfinite(d["ubx"][i])]
    with caplog.at_level("WARNING", logger="hil_runtime.nmpc.hpipm_direct"):
        qp = hpipm_direct.HpipmOcpQp(hpipm_direct.QpLayout(s.N, s.nx, s.nu, s.nh, tuple(idxbx)),
                                     directory=str(tmp_path))
    assert qp.build.name == "casadi"
    assert "HPIPM binding against acados (BLASFEO X64_INTEL_HASWELL" in caplog.text
    assert "failed, using casadi" in caplog.text
    blocks = s.stage_blocks(copy=True)
    dw = np.zeros(s.nw)
    qp.bind(blocks, dw)
    assert qp.solve() == 0 and np.abs(dw).max() > 1e-3
