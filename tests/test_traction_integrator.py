"""The traction NMPC's ros2 integrator variant (``TractionNMPCConfig.implicit_substeps``).

Where the wheels' slip is in the tyre's stable region, the solver runs the L-stable ros2 variant (4 substeps
per 25 ms) instead of the RK4 variant the speed allows (up to 25 substeps below ~4 m/s); after a spin or a
failed solve it waits for a calm plan. Closed loops over the bus against the same runs with RK4 only
(``implicit_substeps: 0``): the same peak slip, distance and torque within tight bounds, and no failed solve
where RK4 alone has none (the reactive nmpc spins its wheels after the drop: the RK4 variants take over).
"""
from __future__ import annotations

import numpy as np
import pytest

from hil_runtime.benchmarks import traction_nmpc
from hil_runtime.config.scenario import load_scenario
from hil_runtime.harness.lockstep import run_lockstep
from hil_runtime.plan import RunOptions, resolve


def _run(controller: str, out, overrides=None) -> dict:
    return run_lockstep(resolve(load_scenario("mu_step"), controller, cli_overrides=overrides), out,
                        RunOptions()).summary


@pytest.mark.slow
@pytest.mark.parametrize("controller", ["pre_nmpc", "nmpc"])
def test_the_ros2_variant_keeps_the_rk4_closed_loop(tmp_path, controller):
    got = _run(controller, tmp_path / "ros2")
    rk4 = _run(controller, tmp_path / "rk4", {"implicit_substeps": 0})
    for s in (got, rk4):
        assert s["runtime"]["solver_failures"] == 0 and s["runtime"]["deepest_mode"] == "ACTIVE"
    m, r = got["metrics"], rk4["metrics"]
    assert abs(m["peak_driven_slip_after_drop"] - r["peak_driven_slip_after_drop"]) < 0.003, (m, r)
    assert abs(m["distance_3s_m"] - r["distance_3s_m"]) < 0.3, (m, r)
    assert abs(m["mean_motor_torque_Nm"] - r["mean_motor_torque_Nm"]) < 0.1 * r["mean_motor_torque_Nm"], (m, r)


def test_the_ros2_variant_runs_where_the_slip_is_calm_and_not_on_a_cold_start():
    """The benchmark loop (pre_nmpc, N = 10, accelerating from 3 m/s, restarts from cold): the ros2 variant on
    all but the cold-start ticks, the RK4 variant of the speed on those; every QP solved; the peak slip as with
    RK4 only."""
    ctrl = traction_nmpc.make_controller(10)
    imp = len(ctrl.cfg.substep_variants) + 1                  # the ros2 variant's index (after the RK4 ones)
    assert ctrl.solver.n_variants == imp + 1
    used = []
    _, log = traction_nmpc.closed_loop(ctrl, 600, after_step=lambda c: used.append(int(c.solver.variant[0])))
    used = np.array(used)
    assert np.all(log["status"] == 0)
    assert 0.95 < np.mean(used == imp) < 1.0                   # the cold starts (after each restart) run RK4
    assert used[0] != imp
    ref = traction_nmpc.make_controller(10, implicit_substeps=0)
    _, log_ref = traction_nmpc.closed_loop(ref, 600)
    assert abs(log["sigma_max"].max() - log_ref["sigma_max"].max()) < 0.002
