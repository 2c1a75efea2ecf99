"""Traction NMPC (pre_nmpc / nmpc): preview reduces torque before a mu drop, failures, codegen."""
from collections import deque
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from hil_runtime.config.vehicle import load_vehicle
from hil_runtime.control.base import SOLVER_FAILED, SOLVER_FALLBACK, SOLVER_OK, ControlInput
from hil_runtime.control.slip_reference import load_slip_reference
from hil_runtime.control.traction import TractionNMPC, load_traction_config
from hil_runtime.estimation.estimate import DriverDemand, Estimate
from hil_runtime.models.tyre import peak_longitudinal_slip
from hil_runtime.codegen import compiler_available
from hil_runtime.preview.friction import FrictionMap

ROOT = Path(__file__).resolve().parents[1]
VEH = load_vehicle(ROOT / "configs/vehicles/tell_ev.yaml")
R = VEH.wheel.radius_m
VALID = {"speed_mps": True, "distance_m": True, "wheel_speed_rad_s": True, "motor_torque_Nm": True}
TAU_DRIVER = 150.0   # Nm: well inside mu = 1 grip, far above mu = 0.3 grip at 3 m/s


def make(name, **kw):
    """The controller on a map with a drop at S = 10 m; the paper's preview (no localisation margin) unless
    ``localisation_margin_m`` is given."""
    cfg = load_traction_config(ROOT / f"configs/controllers/{name}.yaml")
    kw.setdefault("codegen", False)
    kw.setdefault("localisation_margin_m", 0.0)
    return TractionNMPC(cfg, VEH, ROAD, 0.01,
                        delay_compensation_s=0.1, **kw)


ROAD = FrictionMap([(0.0, 1.0), (10.0, 0.3)])   # the road (and the controllers' map): mu drops at S = 10 m


def estimate(t, S, V=3.0, kappa=0.02, tau=TAU_DRIVER):
    """The estimate at S [m]; its current friction (what the reactive nmpc uses) is the road's there, as an
    ideal on-board estimate would give it."""
    w = V * (1 + kappa) / R
    mu = ROAD.mu_at1(S)
    return Estimate(t_s=t, speed_mps=V, distance_m=S, wheel_speed_rad_s=(w, w, V / R, V / R),
                    motor_torque_Nm=tau, mu_current=mu, mu_current_axles=(mu,), valid=dict(VALID))


def approach(ctrl, S_end=10.5, V=3.0, dt=0.01, delay=0.1):
    """Synthetic estimates: constant 3 m/s, S from 6 m, actual torque = request delayed 100 ms."""
    fifo = deque([TAU_DRIVER] * int(round(delay / dt)))
    drv = DriverDemand(motor_torque_Nm=TAU_DRIVER, valid=True)
    S, t, rows = 6.0, 0.0, []
    while S < S_end:
        out = ctrl.step(ControlInput(t_s=t, estimate=estimate(t, S, V, tau=fifo[0]), driver=drv))
        fifo.append(out.motor_torque_Nm)
        fifo.popleft()
        rows.append((S, out.motor_torque_Nm, out.solver_status))
        S += V * dt
        t += dt
    return np.array(rows)


def test_slip_reference_table_from_tyre_and_casadi_matches_numpy():
    tab = load_slip_reference(ROOT / "configs/tables/slip_reference_tell_ev.yaml")
    k = peak_longitudinal_slip(VEH.tyre, 4000.0, 0.3, kappa_max=0.6, n=2401)
    assert tab.value(0.3, 4000.0) == pytest.approx(tab.margin * k / (1 + k), rel=1e-3)
    assert tab.value(0.3, 4000.0) < tab.value(1.0, 4000.0) < 0.2      # low mu -> lower peak slip
    mu, fz = ca.SX.sym("mu"), ca.SX.sym("fz")
    f = ca.Function("s", [mu, fz], [tab.casadi_expr(mu, fz)])
    for m_, z_ in [(0.35, 3300.0), (0.05, 500.0), (1.15, 6800.0), (0.71, 4123.0)]:
        assert float(f(m_, z_)) == pytest.approx(tab.value(m_, z_), abs=1e-12)


@pytest.mark.slow
def test_preview_reduces_torque_before_the_drop_reactive_does_not():
    pre = approach(make("pre_nmpc"))
    rea = approach(make("nmpc"))
    assert np.all(pre[:, 2] == SOLVER_OK) and np.all(rea[:, 2] == SOLVER_OK)
    far = pre[:, 0] < 8.0
    assert np.all(pre[far, 1] > 0.97 * TAU_DRIVER)              # no intervention far from the drop
    before = (pre[:, 0] > 8.5) & (pre[:, 0] < 10.0)
    assert pre[before, 1].min() < 0.9 * TAU_DRIVER               # pre-emptive reduction
    # preview horizon 0.25 s * 3 m/s + dx_delay 0.3 m: reduction starts within ~1.1 m of the drop
    first = pre[np.argmax(pre[:, 1] < 0.97 * TAU_DRIVER), 0]
    assert 8.6 < first < 10.0
    assert np.all(rea[rea[:, 0] < 10.0, 1] > 0.97 * TAU_DRIVER)  # reactive: nothing before S = 10
    assert rea[rea[:, 0] >= 10.0, 1].min() < 0.9 * TAU_DRIVER    # ... then it reacts


def test_the_localisation_margin_shows_the_drop_that_much_earlier():
    drv = DriverDemand(motor_torque_Nm=TAU_DRIVER, valid=True)
    for margin in (0.0, 2.0):
        ctrl = make("pre_nmpc", localisation_margin_m=margin)
        p = ctrl.step(ControlInput(t_s=1.0, estimate=estimate(1.0, 9.5 - margin), driver=drv)).prediction
        assert p["mu_preview"][0] == 1.0 and p["mu_preview"][-1] == 0.3       # the same preview, 2 m earlier
        assert np.flatnonzero(p["mu_preview"] < 1.0)[0] == \
            np.flatnonzero(p["S_m"] + margin >= 10.0)[0]


def test_prediction_arrays_and_output_limits():
    ctrl = make("pre_nmpc")
    drv = DriverDemand(motor_torque_Nm=TAU_DRIVER, valid=True)
    out = ctrl.step(ControlInput(t_s=1.0, estimate=estimate(1.0, 9.5), driver=drv))
    N = ctrl.N
    p = out.prediction
    for key in ("t_s", "S_m", "mu_preview", "sigma_ref", "slip_ratio_FL", "slip_ratio_FR", "tau_m_Nm"):
        assert p[key].shape == (N + 1,), key
    for key in ("eps_FL", "eps_FR"):
        assert p[key].shape == (N,), key
    assert p["t_s"][0] == 1.0 and p["t_s"][-1] == pytest.approx(1.0 + 0.25)
    # S_fut = S + V t (10) and the map is sampled at S_fut + V dt_delay (9), (11); dt_delay includes
    # the configured one-tick bus transport margin
    dt_delay = ctrl.cfg.delay_compensation_s + ctrl.cfg.delay_margin_s
    assert np.allclose(p["S_m"], 9.5 + 3.0 * (np.arange(N + 1) * 0.025 + dt_delay))
    assert p["mu_preview"][0] == 1.0 and p["mu_preview"][-1] == 0.3
    assert 0.0 <= out.motor_torque_Nm <= TAU_DRIVER and out.brake_pressure_bar == 0.0
    assert np.all(p["eps_FL"] >= -1e-9)
    assert out.info["dx_delay_m"] == pytest.approx(3.0 * dt_delay)
    # reactive: constant current mu along the horizon, no delay shift
    out2 = make("nmpc").step(ControlInput(t_s=1.0, estimate=estimate(1.0, 9.5), driver=drv))
    assert np.all(out2.prediction["mu_preview"] == 1.0) and out2.info["dx_delay_m"] == 0.0
    # driver requests regen/zero: passed through
    drv0 = DriverDemand(motor_torque_Nm=-50.0, valid=True)
    assert ctrl.step(ControlInput(t_s=1.01, estimate=estimate(1.01, 9.53), driver=drv0)).motor_torque_Nm == -50.0


def test_forced_solver_failure_then_fallback_then_recovery():
    ctrl = make("pre_nmpc")
    drv = DriverDemand(motor_torque_Nm=TAU_DRIVER, valid=True)
    S, outs = 9.7, []
    for k in range(6):
        if k == 2:
            ctrl.solver.inject_failure(2)
        outs.append(ctrl.step(ControlInput(t_s=0.01 * k, estimate=estimate(0.01 * k, S), driver=drv)))
        S += 0.03
    st = [o.solver_status for o in outs]
    assert st == [SOLVER_OK, SOLVER_OK, SOLVER_FAILED, SOLVER_FALLBACK, SOLVER_OK, SOLVER_OK]
    # FAILED: first input of the previous solution shifted by one call (finite, within limits)
    assert np.isfinite(outs[2].motor_torque_Nm) and 0.0 <= outs[2].motor_torque_Nm <= TAU_DRIVER
    assert outs[2].motor_torque_Nm < 0.97 * TAU_DRIVER         # still the reduced, pre-emptive value
    assert outs[3].motor_torque_Nm == TAU_DRIVER               # FALLBACK: driver request passes
    assert outs[4].motor_torque_Nm < 0.97 * TAU_DRIVER         # recovered, intervening again


def test_invalid_estimate_passes_driver_request():
    ctrl = make("nmpc")
    est = estimate(0.0, 5.0)
    est.valid["speed_mps"] = False
    out = ctrl.step(ControlInput(t_s=0.0, estimate=est, driver=DriverDemand(motor_torque_Nm=100.0, valid=True)))
    assert out.solver_status == SOLVER_FALLBACK and out.motor_torque_Nm == 100.0


@pytest.mark.slow
@pytest.mark.skipif(not compiler_available(), reason="no C compiler")
def test_codegen_and_pure_casadi_give_the_same_solution():
    """Same QP interface (casadi conic): compiled and SX-interpreted model functions agree to
    rounding; the direct HPIPM binding solves the same QPs to the IPM tolerance (1e-7)."""
    a = make("pre_nmpc", codegen=False)
    b = make("pre_nmpc", codegen=True, qp_interface="conic")
    c = make("pre_nmpc", codegen=True)
    assert a.solver.backend == "casadi" and b.solver.backend == "codegen"
    assert (a.solver.qp_interface, b.solver.qp_interface, c.solver.qp_interface) == ("conic", "conic", "direct")
    ra, rb, rc = approach(a, S_end=9.6), approach(b, S_end=9.6), approach(c, S_end=9.6)
    assert np.max(np.abs(ra[:, 1] - rb[:, 1])) < 1e-9
    assert np.max(np.abs(a.solver.X - b.solver.X)) < 1e-9 * np.max(np.abs(a.solver.X))
    assert np.all(rc[:, 2] == SOLVER_OK)
    assert np.max(np.abs(rc[:, 1] - rb[:, 1])) < 0.5                # Nm, of ~150 Nm requests
    assert np.max(np.abs(c.solver.X - b.solver.X)) < 1e-3 * np.max(np.abs(b.solver.X))


@pytest.mark.skipif(not compiler_available(), reason="no C compiler: no compiled tick")
def test_the_delay_predictor_runs_in_the_solver_tick_bit_for_bit():
    """With compiled model functions and the direct HPIPM binding the delay predictor runs inside the solver's
    one C call per tick: after every warm tick the solver's x0 is, bit for bit, what the compiled predictor
    gives from Python on the same inputs with the motor torque clipped to [0, max]; a prediction that is not
    finite leaves the measured state (the Python path's rule)."""
    c = make("pre_nmpc", codegen=True)
    assert c._nd > 0 and c._pred_in_tick
    sol, lay = c.solver, c._lay
    fifo = deque([TAU_DRIVER] * 10)
    drv = DriverDemand(motor_torque_Nm=TAU_DRIVER, valid=True)
    checked = 0
    for k in range(120):
        t, S = 0.01 * k, 6.0 + 0.03 * k
        out = c.step(ControlInput(t_s=t, estimate=estimate(t, S, tau=fifo[0]), driver=drv))
        fifo.append(out.motor_torque_Nm)
        fifo.popleft()
        if k == 0:
            continue                   # the cold start predicts from Python (it needs x0 before the tick)
        ref = np.array(c._pred(c._pred_x0, c._UP, sol.variant)).ravel()
        for j, i in enumerate(lay.x_tau):
            ref[i] = min(max(ref[i], 0.0), c._tmax[j])
        assert np.array_equal(sol.x0, ref), k
        assert not np.array_equal(sol.x0, c._pred_x0)      # the prediction moved it: not the measured state
        checked += 1
    assert checked == 119
    c._req_hist[0, :] = np.nan      # requests in the pipe (the tick copies them into the predictor's inputs): a
                                    # prediction that cannot be finite
    x_meas = c._pred_x0.copy()
    sol.step(x_meas + 1.0)
    assert np.array_equal(sol.x0, x_meas)
