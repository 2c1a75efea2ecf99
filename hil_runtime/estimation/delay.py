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

import numpy as np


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
    period; the prior until ``identified``)."""

    def __init__(self, period_s: float, time_constant_s: float, prior_s: float,
                 cfg: DelayEstimateConfig = DelayEstimateConfig()):
        self.period_s, self.prior_s, self.cfg = period_s, prior_s, cfg
        self.n = int(round(cfg.max_delay_s / period_s))
        self._a = 1.0 - math.exp(-period_s / max(time_constant_s, 1e-6))
        self._forget = math.exp(-period_s / cfg.forget_s)
        self._hist = np.zeros(self.n + 1)            # requests, newest last
        self._x = np.zeros(self.n + 1)               # model outputs per candidate [Nm]
        self._J = np.zeros(self.n + 1)               # forgotten squared errors [Nm^2]
        self._e = np.zeros(self.n + 1)               # this update's errors [Nm], then their squares [Nm^2]
        # views: the shift of the history, and the history newest first (candidate d: the request d periods back)
        self._older, self._newer, self._newest_first = self._hist[:-1], self._hist[1:], self._hist[::-1]
        self._started = False
        self._best = int(round(prior_s / period_s))
        self.identified = False

    @property
    def delay_s(self) -> float:
        """The estimate [s]: the best candidate once identified, else the prior."""
        return self._best * self.period_s if self.identified else self.prior_s

    def reset(self) -> None:
        self._started = False
        self._J[:] = 0.0
        self.identified = False

    def update(self, request_Nm: float, measured_Nm: float) -> float:
        if not (math.isfinite(request_Nm) and math.isfinite(measured_Nm)):
            return self.delay_s                      # a gap in the data: keep the estimate
        if not self._started:                        # the models start where the motor is
            self._hist[:] = measured_Nm
            self._x[:] = measured_Nm
            self._started = True
        self._older[...] = self._newer
        self._hist[-1] = request_Nm
        x, e = self._x, self._e
        np.subtract(self._newest_first, x, out=e)    # candidate d sees the request of d periods earlier
        e *= self._a
        x += e
        np.subtract(measured_Nm, x, out=e)
        J = self._J
        J *= self._forget
        e *= e
        J += e
        best = int(J.argmin())
        if not self.identified:
            # identified once the best candidate is unique: until the motor answers a change, every
            # delay longer than the time since the change fits equally well (zero error, a tie)
            second = np.partition(J, 1)[1]
            if second - J[best] >= self.cfg.min_spread_Nm2:
                self.identified, self._best = True, best
        elif J[best] < self.cfg.switch_ratio * J[self._best]:
            self._best = best
        return self.delay_s


__all__ = ["DelayEstimateConfig", "DelayEstimator"]
