"""On-board estimate of the tyre-road friction under the driven wheels, from what the car measures.

Method (docs/friction-estimate.md has the sources, assumptions and the measured lag):
1. utilised force from the wheel dynamics (Rajamani et al. 2012): per driven wheel
   F_x = (T_j - J_w dw_j/dt) / R - f_R F_z,j, T_j the drive torque at the wheel (the caller's
   driveline model: motor torque, gear, differential, carrier inertia, brakes), dw/dt a backward
   difference of the measured wheel speed;
2. the tyre's transient slip kappa' (first-order relaxation, Pacejka 2006 section 7.2):
   sigma_r dkappa'/dt = (w R - V) - (|V| + v_decay) kappa', integrated exactly over the tick, within
   the sliding limit |kappa'| <= max(kappa_peak, |kappa_ss|);
3. the frictions that explain both: the mu with h(mu) = F_x,MF(kappa', F_z,j, mu) / F_z,j = F_x / F_z,j
   (the Magic Formula with mu scaling the peak: h rises monotonically in mu, so bisection) for
   F_x / F_z +- util_bound and kappa' +- the slip error of speed_bound_mps: an interval [mu_lo, mu_hi];
4. a scalar Kalman filter per wheel (random walk on mu; measurement the mu of the nominal values,
   the interval as its +- 2 sigma) where the interval is narrow, i.e. the tyre works near its peak (cf.
   Gustafsson 1997: the filter only learns when the tyre is excited); then the estimate is kept
   inside the interval (a linear tyre still bounds mu from below), so it holds where nothing is
   learnt and never stays below what the road is seen to transmit.
Before the first update the estimate is the prior (``identified`` false). Pure maths, no I/O.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

from ..config.vehicle import Tyre
from ..models.tyre import peak_longitudinal_slip, pure_longitudinal_force


@dataclass(frozen=True)
class FrictionEstimateConfig:
    """How the on-board friction estimate works; units in the names, '-' for friction."""
    prior_mu: float = 1.0                   # before any update [-] (the nominal map's dry tarmac)
    mu_min: float = 0.05                    # range of the estimate [-]
    mu_max: float = 1.5
    min_speed_mps: float = 1.0              # below: no update (the slip is not defined at standstill)
    min_slip: float = 0.005                 # |kappa'| below: no update (no excitation)
    relaxation_decay_mps: float = 0.1       # v_decay in the transient slip (finite at standstill)
    util_bound: float = 0.04                # error bound (~2 sigma) of F_x / F_z (model, sensors, timing) [-]
    speed_bound_mps: float = 0.02           # error bound of the slip speed w R - V (speed sensor, latency) [m/s]
    random_walk_per_sqrt_s: float = 0.5     # how fast the road's mu may change: std per sqrt(s) [-]
    max_measurement_std: float = 0.25       # a tick's mu less certain than this: the tyre is linear, no update [-]
    load_filter_s: float = 0.03             # a_x -> load transfer through the body's pitch (first order) [s]
    bisection_steps: int = 14               # (mu_max - mu_min) / 2^14 < 1e-4

    def validate(self):
        if not 0.0 < self.mu_min < self.prior_mu <= self.mu_max:
            return ("prior_mu", "expected 0 < mu_min < prior_mu <= mu_max")
        if self.util_bound <= 0 or self.random_walk_per_sqrt_s <= 0 or self.speed_bound_mps < 0:
            return ("util_bound", "expected util_bound, random_walk_per_sqrt_s > 0 and speed_bound_mps >= 0")
        if self.max_measurement_std <= 0:
            return ("max_measurement_std", "expected > 0")


def utilised_friction(drive_torque_Nm: float, wheel_accel_rad_s2: float, load_N: float, radius_m: float,
                      inertia_kgm2: float, rolling_resistance_coeff: float) -> float:
    """F_x / F_z [-] of one wheel from its dynamics J dw/dt = T - R F_x - R f_R F_z."""
    fx = (drive_torque_Nm - inertia_kgm2 * wheel_accel_rad_s2) / radius_m - rolling_resistance_coeff * load_N
    return fx / max(load_N, 1.0)


def relaxed_slip(kappa_prev: float, slip_speed_mps: float, speed_mps: float, dt_s: float,
                 relaxation_length_m: float, decay_mps: float, kappa_peak: float) -> float:
    """kappa' after ``dt_s`` of sigma dkappa'/dt = V_s - (|V| + v_decay) kappa' with V_s, V held (exact),
    within the sliding limit |kappa'| <= max(kappa_peak, |kappa_ss|) (the carcass deflects no further than
    at the force peak, so a wheel that stops spinning grips again at once)."""
    vd = abs(speed_mps) + decay_mps
    kss = slip_speed_mps / vd
    k = kss + (kappa_prev - kss) * math.exp(-vd * dt_s / relaxation_length_m)
    lim = max(kappa_peak, abs(kss))
    return min(max(k, -lim), lim)


def _inverse(h, u: float, lo: float, hi: float, steps: int) -> float:
    """The mu in [lo, hi] with h(mu) = u for h rising in mu (clamped to the range)."""
    if h(lo) >= u:
        return lo
    if h(hi) <= u:
        return hi
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        if h(mid) < u:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def friction_interval(tyre: Tyre, kappa: float, load_N: float, mu_util: float, util_bound: float,
                      slip_bound: float, cfg: FrictionEstimateConfig):
    """(mu, mu_lo, mu_hi): the friction in [mu_min, mu_max] for which the tyre at slip ``kappa`` and load
    ``load_N`` [N] gives the utilised friction ``mu_util``, and the range for which a slip within ``kappa`` +-
    ``slip_bound`` and load ``load_N`` [N] gives a utilised friction within ``mu_util`` +- ``util_bound``
    (traction or braking alike). Wide where the tyre is linear (there the force hardly depends on mu);
    None when no mu explains it (the wrong sign, or more force than the tyre gives at mu_max)."""
    k, u = abs(kappa), mu_util if kappa >= 0 else -mu_util
    if u + util_bound <= 0.0:
        return None
    lo, hi, n = cfg.mu_min, cfg.mu_max, cfg.bisection_steps
    ends = []
    for kk in (max(k - slip_bound, 1e-4), k + slip_bound):
        def h(mu, kk=kk):
            return float(pure_longitudinal_force(tyre, kk, load_N, mu)) / load_N
        ends += [_inverse(h, u - util_bound, lo, hi, n), _inverse(h, u + util_bound, lo, hi, n)]
    if min(ends) >= hi:
        return None

    def h0(mu):
        return float(pure_longitudinal_force(tyre, k, load_N, mu)) / load_N
    return _inverse(h0, u, lo, hi, n), min(ends), max(ends)


class FrictionEstimator:
    """mu [-] under each driven wheel, updated once per tick.

    ``driven``: wheel indices (0..3 = FL, FR, RL, RR) the caller gives torques and loads for, in that
    order. ``update`` returns the lowest estimate over them (the one a single-mu controller can trust)."""

    def __init__(self, tyre: Tyre, radius_m: float, wheel_inertia_kgm2: float, rolling_resistance_coeff: float,
                 driven: Sequence[int], cfg: FrictionEstimateConfig = FrictionEstimateConfig()):
        """``kappa_peak`` of the sliding limit: the slip at the force peak at the nominal load, mu 1."""
        self.tyre, self.cfg = tyre, cfg
        self.kappa_peak = peak_longitudinal_slip(tyre, tyre.nominal_load_N, 1.0)
        self.R, self.J, self.fR = radius_m, wheel_inertia_kgm2, rolling_resistance_coeff
        self.driven = tuple(driven)
        self.reset()

    def reset(self) -> None:
        n, cfg = len(self.driven), self.cfg
        self.mu = [cfg.prior_mu] * n          # per driven wheel [-]
        self._P = [0.0] * n                   # variance of each [-^2]
        self._kappa = [0.0] * n               # transient slip kappa'
        self._w_prev: list | None = None
        self.identified = False
        self.updated = False                  # this tick moved at least one wheel's estimate

    @property
    def mu_min_wheel(self) -> float:
        return min(self.mu)

    def update(self, dt_s: float, speed_mps: float, wheel_speed_rad_s: Sequence[float],
               drive_torque_Nm: Sequence[float], load_N: Sequence[float]) -> float:
        """One tick: ``dt_s`` [s], vehicle speed [m/s], all four wheel speeds [rad/s], the drive torque at each
        driven wheel [Nm] as the mean over the tick (the wheel's acceleration is the difference of its speed
        over the tick) and its load [N] (both in ``driven``'s order). Returns the lowest estimate [-]."""
        cfg, R = self.cfg, self.R
        w = [float(wheel_speed_rad_s[i]) for i in self.driven]
        self.updated = False
        if not all(math.isfinite(x) for x in (*w, speed_mps, *drive_torque_Nm, *load_N)) or dt_s <= 0:
            self._w_prev = None                # a gap: start the derivative again
            return self.mu_min_wheel
        prev, self._w_prev = self._w_prev, w
        q = cfg.random_walk_per_sqrt_s ** 2 * dt_s
        for j in range(len(w)):
            k0 = self._kappa[j]
            self._kappa[j] = relaxed_slip(k0, w[j] * R - speed_mps, speed_mps, dt_s,
                                          self.tyre.relaxation_length_m, cfg.relaxation_decay_mps, self.kappa_peak)
            self._P[j] = min(self._P[j] + q, (cfg.mu_max - cfg.mu_min) ** 2)
            kappa = 0.5 * (k0 + self._kappa[j])    # over the tick, as the torque and dw/dt (a difference) are
            if prev is None or abs(speed_mps) < cfg.min_speed_mps or abs(kappa) < cfg.min_slip:
                continue
            fz, wdot = float(load_N[j]), (w[j] - prev[j]) / dt_s
            util = utilised_friction(float(drive_torque_Nm[j]), wdot, fz, R, self.J, self.fR)
            found = friction_interval(self.tyre, kappa, fz, util, cfg.util_bound,
                                      cfg.speed_bound_mps / (abs(speed_mps) + cfg.relaxation_decay_mps), cfg)
            if found is None:
                continue
            mu_meas, lo, hi = found
            std = 0.25 * (hi - lo)                 # the bounds as +- 2 sigma
            if std <= cfg.max_measurement_std:     # the tyre is excited: a Kalman update
                gain = self._P[j] / (self._P[j] + std * std)
                self.mu[j] += gain * (mu_meas - self.mu[j])
                self._P[j] *= 1.0 - gain
                self.identified = True
            # never outside what this tick's force allows (a linear tyre still bounds mu from below)
            mu = min(max(self.mu[j], lo), hi)
            self.updated = self.updated or mu != self.mu[j] or std <= cfg.max_measurement_std
            self.mu[j] = mu
        return self.mu_min_wheel


__all__ = ["FrictionEstimateConfig", "FrictionEstimator", "friction_interval", "relaxed_slip",
           "utilised_friction"]
