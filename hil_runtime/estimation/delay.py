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

from ..codegen import compiled_or_interpreted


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
    period; the prior until ``identified``). The bank's update is one compiled function (``codegen``; casadi's
    virtual machine without a compiler or with ``codegen`` off: the same numbers)."""

    def __init__(self, period_s: float, time_constant_s: float, prior_s: float,
                 cfg: DelayEstimateConfig = DelayEstimateConfig(), codegen: bool = True):
        self.period_s, self.prior_s, self.cfg = period_s, prior_s, cfg
        self.n = int(round(cfg.max_delay_s / period_s))
        self._a = 1.0 - math.exp(-period_s / max(time_constant_s, 1e-6))
        self._forget = math.exp(-period_s / cfg.forget_s)
        # the state [requests (newest last), model outputs per candidate [Nm], forgotten squared errors [Nm^2]]
        # in two buffers the compiled update (``_update_function``) writes in turn: one read, the other written
        n1 = self.n + 1
        self._states = (np.zeros(3 * n1), np.zeros(3 * n1))
        self._rm = np.zeros(2)                       # [request, measured] [Nm] of the update
        self._out = np.zeros(2)                      # [best candidate, the second-smallest error [Nm^2]]
        fun = _update_function(self.n, self._a, self._forget)
        fun = compiled_or_interpreted(fun) if codegen else fun
        self._evals, self._keep = [], []             # the two updates (state 0 -> 1, 1 -> 0), their buffers
        for src, dst in ((0, 1), (1, 0)):
            buf, ev = fun.buffer()
            for i, arr in enumerate((self._states[src], self._rm)):
                buf.set_arg(i, memoryview(arr))
            for i, arr in enumerate((self._states[dst], self._out)):
                buf.set_res(i, memoryview(arr))
            self._evals.append(ev)
            self._keep.append(buf)
        self._parts = [(st[:n1], st[n1:2 * n1], st[2 * n1:]) for st in self._states]   # views per buffer
        self._cur = 0                                # the buffer that holds the state
        self._started = False
        self._best = int(round(prior_s / period_s))
        self.identified = False

    @property
    def delay_s(self) -> float:
        """The estimate [s]: the best candidate once identified, else the prior."""
        return self._best * self.period_s if self.identified else self.prior_s

    @property
    def _J(self) -> np.ndarray:
        """The forgotten squared errors per candidate [Nm^2] (a view of the current state)."""
        return self._parts[self._cur][2]

    def reset(self) -> None:
        self._started = False
        self._J[:] = 0.0
        self.identified = False

    def update(self, request_Nm: float, measured_Nm: float) -> float:
        if not (math.isfinite(request_Nm) and math.isfinite(measured_Nm)):
            return self.delay_s                      # a gap in the data: keep the estimate
        if not self._started:                        # the models start where the motor is
            hist, x, _ = self._parts[self._cur]
            hist[:] = measured_Nm
            x[:] = measured_Nm
            self._started = True
        rm = self._rm
        rm[0] = request_Nm
        rm[1] = measured_Nm
        self._evals[self._cur]()                     # the bank of models one period on, into the other buffer
        self._cur = cur = 1 - self._cur
        J = self._parts[cur][2]
        best = int(self._out[0])
        if not self.identified:
            # identified once the best candidate is unique: until the motor answers a change, every
            # delay longer than the time since the change fits equally well (zero error, a tie)
            second = self._out[1]
            if second - J[best] >= self.cfg.min_spread_Nm2:
                self.identified, self._best = True, best
        elif J[best] < self.cfg.switch_ratio * J[self._best]:
            self._best = best
        return self.delay_s


def _update_function(n: int, a: float, forget: float) -> ca.Function:
    """One period of the bank of n + 1 models: ([requests (newest last), outputs x, errors J] (3 (n + 1)),
    [request, measured] [Nm]) -> (the same state one period on, [argmin J (the first), the second-smallest J]):
    the history shifted by the request; candidate d's x += a (request of d periods earlier - x); J = forget J +
    (measured - x)^2; in numpy's order of operations (the numbers of the numpy version before it)."""
    n1 = n + 1
    st, rm = ca.SX.sym("state", 3 * n1), ca.SX.sym("rm", 2)
    hist = ca.vertcat(st[1:n1], rm[0])
    x, J = st[n1:2 * n1], st[2 * n1:]
    x = x + (hist[::-1] - x) * a
    e = rm[1] - x
    J = J * forget + e * e
    low = J[0]
    for i in range(1, n1):
        low = ca.fmin(low, J[i])
    best = ca.SX(n)
    for i in range(n, -1, -1):                     # the first index at the minimum (numpy's argmin)
        best = ca.if_else(J[i] == low, i, best)
    rest = [ca.if_else(best == i, ca.inf, J[i]) for i in range(n1)]   # J without (one) minimum
    second = rest[0]
    for r in rest[1:]:
        second = ca.fmin(second, r)
    return ca.Function(f"delay_bank_{n}", [st, rm], [ca.vertcat(hist, x, J), ca.vertcat(best, second)],
                       ["state", "rm"], ["state_next", "best_second"])


__all__ = ["DelayEstimateConfig", "DelayEstimator"]
