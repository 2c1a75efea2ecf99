"""Online powertrain delay estimate: the estimator on a delayed first-order motor, and pre_nmpc with a
delay mismatch in the closed loop (sim_ecu + runtime on a virtual bus, the estimate from the
torque request and MOTOR_STATUS)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from hil_runtime.config.loader import ConfigError
from hil_runtime.config.scenario import load_scenario
from hil_runtime.estimation.delay import DelayEstimateConfig, DelayEstimator
from hil_runtime.plan import resolve
from hil_runtime.harness.lockstep import run_lockstep

TS = 0.01


def _motor(requests, delay_ticks: int, T: float = 0.02, start: float = 0.0):
    """Measured torque per tick of a pure delay then a first-order lag (exact ZOH discretisation)."""
    a, x, out = 1.0 - math.exp(-TS / T), start, []
    for k in range(len(requests)):
        out.append(x)
        u = requests[k - delay_ticks] if k >= delay_ticks else start
        x += a * (u - x)
    return np.array(out)


@pytest.mark.parametrize("delay_ticks", [0, 5, 15, 27])
def test_estimate_is_the_true_delay_once_the_motor_answers(delay_ticks):
    rng = np.random.default_rng(delay_ticks)
    req = np.repeat(rng.uniform(0.0, 200.0, 30), 20)          # steps every 0.2 s
    req[:5] = 0.0
    meas = _motor(req, delay_ticks)
    de = DelayEstimator(TS, 0.02, prior_s=0.1)
    est = [de.update(req[k - 1], meas[k]) for k in range(1, len(req))]
    first_change = int(np.argmax(np.abs(np.diff(req)) > 0)) + 1   # tick of the first new request
    right = np.isclose(est, delay_ticks * TS)
    at = int(np.argmax(right)) + 1                                   # tick of the first right estimate
    answers = first_change + delay_ticks                             # tick of the motor's first response
    assert est[0] == pytest.approx(0.1) and not right[0]             # the prior (none of the delays) before it
    assert np.all(right[at - 1:])                                    # and it stays
    assert answers <= at <= answers + round(0.1 / TS)                # within 0.1 s of the first response (1 tick)
    assert de.identified


def test_no_excitation_keeps_the_prior_and_gaps_are_skipped():
    de = DelayEstimator(TS, 0.02, prior_s=0.12)
    for _ in range(200):
        de.update(50.0, 50.0)                                     # constant torque: nothing to tell apart
    assert not de.identified and de.delay_s == pytest.approx(0.12)
    assert de.update(float("nan"), 50.0) == pytest.approx(0.12)


def test_config_is_checked(tmp_path):
    assert DelayEstimateConfig(max_delay_s=2.0).validate()[0] == "max_delay_s"
    with pytest.raises(ConfigError, match="delay_estimate_max_s"):
        run_lockstep(resolve(load_scenario("mu_step", duration_s=0.1), "pre_nmpc",
                             cli_overrides={"delay_estimate_max_s": 0.0}), tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize("plant_delay_s", [0.05, 0.15])
def test_pre_nmpc_told_100ms_keeps_slip_low_with_the_estimate(plant_delay_s, tmp_path):
    """Controller configured for 100 ms, plant at 50 / 150 ms, the defaults (map over V2X, realistic sensors):
    with the estimate the peak slip after the mu drop stays < 0.05, and the estimate is right within 0.1 s of the
    motor's first response to a changed request (measured: on that tick).
    Without it (and without the localisation margin, which also covers a late preview) > 0.1 at 150 ms."""
    sc = load_scenario("mu_step", powertrain_delay_s=plant_delay_s, controller_delay_s=0.1)
    off = {"delay_estimate": False, "localisation_margin_m": 0.0}
    res = {on: run_lockstep(resolve(sc, "pre_nmpc", cli_overrides={"delay_estimate": True} if on else off),
                            tmp_path / f"est{on}") for on in (False, True)}
    peak = {on: r.summary["metrics"]["peak_front_slip_after_drop"] for on, r in res.items()}
    rt = res[True].runtime
    assert peak[True] < 0.05
    if plant_delay_s > 0.1:
        assert peak[False] > 0.1                                  # the mismatch alone spins the wheels
    est, t = rt["info_delay_estimate_s"], rt["t_s"]
    ok = np.isclose(est, plant_delay_s + 0.01)                      # + delay_margin_s (transport), as configured
    changed = int(np.argmax(np.abs(np.diff(rt["torque_request_Nm"])) > 1.0))
    actual = rt["motor_torque_actual_Nm"]                           # MOTOR_STATUS, as the runtime reads it
    answered = t[changed + int(np.argmax(np.abs(actual[changed:] - actual[changed]) > 1.0))]
    assert ok[-1] and np.all(ok[np.argmax(ok):])                   # converged and stays
    assert answered > t[changed] + plant_delay_s - 1e-9             # (the response cannot come before the delay)
    assert 0.0 <= t[np.argmax(ok)] - answered <= 0.1
