"""HPIPM condensing and x0 elimination in the direct binding: the same QP, the same solution.

The QPs are real ones: the stage blocks of the traction NMPC (pre_nmpc, N = 10) and of dt_nmpc
(N = 17) after closed-loop ticks against their own models (the NMPC benchmarks' loops), solved
again by each QP form. Closed loops: the README's numbers with the default (partial) condensing.
"""
from __future__ import annotations

import numpy as np
import pytest

from hil_runtime.benchmarks import braking_nmpc, traction_nmpc
from hil_runtime.codegen import compiler_available
from hil_runtime.config.scenario import load_scenario, with_conditions
from hil_runtime.nmpc import hpipm_direct
from hil_runtime.session import run_lockstep

pytestmark = pytest.mark.skipif(not (compiler_available() and hpipm_direct.available()),
                                reason="no C compiler or no HPIPM in the casadi package")

# converged to machine precision (HPIPM stops at iter_max with residuals ~1e-15): the forms must agree
EXACT = {"mode": "robust", "iter_max": 300, "tol_stat": 1e-14, "tol_eq": 1e-14, "tol_ineq": 1e-14,
         "tol_comp": 1e-14}


@pytest.fixture(scope="module")
def traction_solver():
    ctrl = traction_nmpc.make_controller(10)
    traction_nmpc.closed_loop(ctrl, 120)          # past the mu drop: slip constraints active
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


def test_auto_condensing_is_partial_and_a_bad_choice_is_refused(traction_solver):
    assert traction_solver.condensing == "partial" and hpipm_direct.auto_condensing(10) == "partial"
    with pytest.raises(ValueError, match="qp condensing 'dense'"):
        traction_solver.direct_qp("dense")
    with pytest.raises(ValueError, match="cond_stages 11: expected 1 to N = 10"):
        traction_solver.direct_qp("partial", 11)


def test_the_controller_config_refuses_cond_stages_beyond_the_horizon():
    from hil_runtime.config.loader import ConfigError
    with pytest.raises(ConfigError, match="qp_cond_stages"):
        traction_nmpc.make_controller(10, qp_cond_stages=12)


@pytest.mark.slow
def test_closed_loops_keep_the_readme_numbers_with_partial_condensing(tmp_path):
    """mu_step at 100 ms: pre_nmpc peak slip 0.025 (README delay table); u_turn dt_nmpc: entry 31.8 km/h
    (README braking table); each within 0.002 / 0.1 km/h of the uncondensed QP's run."""
    res = {}
    for ctrl, sc, metric in (("pre_nmpc", "mu_step", "peak_front_slip_after_drop"),
                             ("dt_nmpc", "u_turn", "entry_speed_kph")):
        for cond in ("auto", "none"):
            r = run_lockstep(with_conditions(load_scenario(sc), "paper"), ctrl, tmp_path / f"{ctrl}_{cond}",
                             controller_overrides={"qp_condensing": cond})
            res[ctrl, cond] = r.summary["metrics"][metric]
    assert res["pre_nmpc", "auto"] == pytest.approx(0.025, abs=0.002)
    assert res["pre_nmpc", "auto"] == pytest.approx(res["pre_nmpc", "none"], abs=0.002)
    assert res["dt_nmpc", "auto"] == pytest.approx(31.8, abs=0.1)
    assert res["dt_nmpc", "auto"] == pytest.approx(res["dt_nmpc", "none"], abs=0.1)
