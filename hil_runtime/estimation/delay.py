"""Online estimate of the powertrain's pure delay from the torque request and the measured motor torque.

A bank of models, one per candidate delay d = 0, 1, ..., n control periods: the request delayed by d
through the motor's first-order lag (time constant T, exact discretisation a = 1 - exp(-Ts / T)),
each compared with the measured torque; the estimate is the candidate with the smallest
exponentially forgotten squared error. Why a bank and not a cross-correlation: the plant is exactly
a pure delay in front of a first-order lag, so the right candidate's error is zero where the
request changes, and a few control periods after the first torque change identify it.
Before the request has changed enough to tell the candidates apart (``identified`` false) the
estimate is the prior (the configured delay).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..codegen import bind_function_buffer, compiled_or_interpreted


@dataclass(frozen=True)
class DelayEstimateConfig:
    """How the delay is estimated; every field has its unit in its name."""
    max_delay_s: float = 0.3            # largest candidate delay [s]
    forget_s: float = 2.0               # time constant of the error's forgetting [s]
    min_spread_Nm2: float = 25.0        # identified once the second-best error exceeds the best by this [Nm^2]
    switch_ratio: float = 0.8           # a new candidate is taken when its error is below this share of the current's

    def validate(self):
        if not 0.0 < self.max_delay_s <= 1.0:
            return ("max_delay_s", "expected 0 to 1 s")
        if self.forget_s <= 0.0:
            return ("forget_s", "expected > 0 s")
        if not 0.0 < self.switch_ratio <= 1.0:
            return ("switch_ratio", "expected 0 < ratio <= 1")


class DelayEstimator:
    """Pure delay [s] of request -> motor torque, updated once per control period ``period_s`` [s].

    ``update(request_Nm, measured_Nm)``: ``request_Nm`` is the request sent in the previous period,
    ``measured_Nm`` the motor torque measured now. Returns the delay estimate [s] (a multiple of the
    period; the prior until ``identified``). The whole update (the bank and the choice of candidate) is one
    casadi function (``function``: (state, [request, measured, ok]) -> (next state, delay)), compiled where
    ``codegen`` and a compiler are there (else casadi's virtual machine: the same numbers); the traction
    controller calls the same function inside its compiled tick, on ``state`` and ``next``."""

    def __init__(self, period_s: float, time_constant_s: float, prior_s: float,
                 cfg: DelayEstimateConfig = DelayEstimateConfig(), codegen: bool = True):
        self.period_s, self.prior_s, self.cfg = period_s, prior_s, cfg
        self.n = int(round(cfg.max_delay_s / period_s))
        a = 1.0 - math.exp(-period_s / max(time_constant_s, 1e-6))
        self.function = estimator_function(self.n, a, math.exp(-period_s / cfg.forget_s), period_s, prior_s, cfg)
        # the state (``state_layout``): the update reads ``state`` and writes ``next``; ``commit`` moves it on
        self.state, self.next = np.zeros(self.function.nnz_in(0)), np.zeros(self.function.nnz_in(0))
        self._lay = state_layout(self.n)
        self.next[self._lay["kept"]] = int(round(prior_s / period_s))
        self.rm = np.zeros(3)                        # [request [Nm], measured [Nm], ok (1: update)]
        self._delay = np.zeros(1)
        self._codegen = codegen
        self._eval = None                            # built at the first update (the traction tick has its own)

    @property
    def identified(self) -> bool:
        """The best candidate is unique (the motor has answered a change of the request)."""
        return bool(self.next[self._lay["identified"]])

    @property
    def delay_s(self) -> float:
        """The estimate [s]: the best candidate once identified, else the prior."""
        return float(self.next[self._lay["kept"]] * self.period_s) if self.identified else self.prior_s

    @property
    def _J(self) -> np.ndarray:
        """The forgotten squared errors per candidate [Nm^2] (a view of the latest state)."""
        return self.next[self._lay["J"]]

    def commit(self) -> None:
        """The latest state becomes the one the next update reads (a tick that runs the update twice, e.g. a
        retried solve, reads the same state both times)."""
        self.state[...] = self.next

    def reset(self) -> None:
        lay = self._lay
        self.next[lay["J"]] = 0.0
        self.next[lay["started"]] = self.next[lay["identified"]] = 0.0

    def update(self, request_Nm: float, measured_Nm: float) -> float:
        self.commit()
        rm = self.rm
        rm[0], rm[1], rm[2] = request_Nm, measured_Nm, 1.0
        if self._eval is None:
            fun = compiled_or_interpreted(self.function) if self._codegen else self.function
            self._buf, self._eval = bind_function_buffer(fun, [self.state, self.rm], [self.next, self._delay])
        self._eval()
        return float(self._delay[0])


def state_layout(n: int) -> dict:
    """Where the estimator's state keeps what, for n + 1 candidates: the requests (newest last) [Nm], each
    candidate's model output x [Nm] and forgotten squared error J [Nm^2] (slices), and the flags started,
    identified and the kept candidate's index (positions)."""
    n1 = n + 1
    return {"hist": slice(0, n1), "x": slice(n1, 2 * n1), "J": slice(2 * n1, 3 * n1), "started": 3 * n1,
            "identified": 3 * n1 + 1, "kept": 3 * n1 + 2}


def estimator_function(n: int, a: float, forget: float, period_s: float, prior_s: float,
                       cfg: DelayEstimateConfig) -> ca.Function:
    """One period of the estimator with n + 1 candidates: (state (``state_layout``), [request, measured [Nm],
    ok]) -> (the state one period on, the delay estimate [s]). With ok (and both torques finite): the models
    start where the motor is (first update), the history shifts by the request, candidate d's x += a (request
    of d periods earlier - x), J = forget J + (measured - x)^2; the best candidate (the first minimum of J) is
    identified once the second-smallest J exceeds it by ``min_spread_Nm2``, afterwards taken where its J is
    below ``switch_ratio`` x the kept one's. Without: the state as it was (a gap in the data)."""
    lay = state_layout(n)
    n1 = n + 1
    st, rm = ca.SX.sym("state", 3 * n1 + 3), ca.SX.sym("rm", 3)
    req, meas = rm[0], rm[1]
    go = ca.logic_and(rm[2] != 0, ca.logic_and(ca.fabs(req) < ca.inf, ca.fabs(meas) < ca.inf))   # both finite
    started, identified, kept = st[lay["started"]], st[lay["identified"]], st[lay["kept"]]
    start = ca.repmat(meas, n1, 1)
    hist = ca.if_else(started, st[lay["hist"]], start)
    x = ca.if_else(started, st[lay["x"]], start)
    hist = ca.vertcat(hist[1:], req)
    x = x + (hist[::-1] - x) * a
    e = meas - x
    J = st[lay["J"]] * forget + e * e
    low = J[0]
    for i in range(1, n1):
        low = ca.fmin(low, J[i])
    best = ca.SX(n)
    for i in range(n, -1, -1):                     # the first index at the minimum (numpy's argmin)
        best = ca.if_else(J[i] == low, i, best)
    rest = [ca.if_else(best == i, ca.inf, J[i]) for i in range(n1)]   # J without (one) minimum: the second
    second = rest[0]
    for r in rest[1:]:
        second = ca.fmin(second, r)
    J_kept = J[0]
    for i in range(1, n1):
        J_kept = ca.if_else(kept == i, J[i], J_kept)
    unique = second - low >= cfg.min_spread_Nm2    # J[best] is the minimum itself
    kept_new = ca.if_else(identified, ca.if_else(low < cfg.switch_ratio * J_kept, best, kept),
                          ca.if_else(unique, best, kept))
    identified_new = ca.logic_or(identified, unique)
    nxt = ca.if_else(go, ca.vertcat(hist, x, J, 1.0, identified_new, kept_new), st)
    delay = ca.if_else(nxt[lay["identified"]], nxt[lay["kept"]] * period_s, prior_s)
    return ca.Function(f"delay_estimator_{n}", [st, rm], [nxt, delay], ["state", "rm"], ["state_next", "delay_s"])


__all__ = ["DelayEstimateConfig", "DelayEstimator", "estimator_function", "state_layout"]
