"""Smooth reference line y(x) through a corridor of gates, by a small convex QP (casadi + HiGHS).

Minimises sum (y'')^2 + w3 sum (y''')^2 (+ w_peak max |y''|) on a uniform x grid (approx. curvature, its rate,
its peak),
subject to: every point of the car body (a length x width rectangle, centred with heading
atan y' on the line) stays inside [y_lo + margin, y_hi - margin] wherever a bound is given.
The body constraint is linearised for small heading: a body point at longitudinal offset l from
the reference point is at y + l y' (+-width/2); ``margin_m`` covers the small-angle error.
"""
from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np


@dataclass(frozen=True)
class CarBody:
    """The car as a rectangle length x width around its reference point, ``ref_to_front_m`` behind
    the front bumper (None: mid-length)."""
    length_m: float
    width_m: float
    ref_to_front_m: float | None = None

    @property
    def front_m(self) -> float:
        """Reference point to the front bumper [m]."""
        return 0.5 * self.length_m if self.ref_to_front_m is None else self.ref_to_front_m


@dataclass(frozen=True)
class LineWeights:
    """Cost weights of ``min_curvature_line``: of sum (y''')^2 (relative to sum (y'')^2), of max |y''|."""
    jerk_weight: float = 1.0
    peak_weight: float = 0.0


def min_curvature_line(x_m: np.ndarray, y_lo_m: np.ndarray, y_hi_m: np.ndarray, body: CarBody, *,
                       margin_m: float = 0.15, y_start_m: float = 0.0, fixed_until_x_m: float | None = None,
                       weights: LineWeights = LineWeights()) -> np.ndarray:
    """y on grid ``x_m`` (uniform). Bounds y_lo/y_hi on the ``body`` at each grid x (NaN: none).
    y = y_start (straight) for x <= fixed_until_x_m; the last 3 points are equal (straight exit).
    ``weights.peak_weight`` > 0 adds peak_weight * max|y''| [per 1/m] to the cost (an epigraph variable):
    the line spreads its turning over the available length instead of concentrating it, which lowers
    the peak curvature that sets the speed limit V_max = sqrt(mu g / K)."""
    x = np.asarray(x_m, dtype=float)
    n = x.size
    dx = float(x[1] - x[0])
    jerk_weight, peak_weight = weights.jerk_weight, weights.peak_weight
    f = body.front_m
    r = body.length_m - f
    h = 0.5 * body.width_m
    # difference operators
    d2 = np.zeros((n - 2, n))
    for i in range(n - 2):
        d2[i, i:i + 3] = (1.0, -2.0, 1.0)
    d2 /= dx**2
    d3 = np.zeros((n - 3, n))
    for i in range(n - 3):
        d3[i, i:i + 4] = (-1.0, 3.0, -3.0, 1.0)
    d3 /= dx**3
    H = 2.0 * dx * (d2.T @ d2 + jerk_weight * d3.T @ d3)
    peak = peak_weight > 0.0
    nv = n + int(peak)                           # y, and with peak_weight the epigraph t >= |y''|
    H = np.pad(H, ((0, nv - n), (0, nv - n)))
    # body constraints: reference point at grid i, body point at grid j = i + k
    rows, lbs, ubs = [], [], []
    offs = np.arange(-int(np.ceil(r / dx)), int(np.ceil(f / dx)) + 1)
    bounded = np.isfinite(y_lo_m) | np.isfinite(y_hi_m)
    for i in range(1, n - 1):
        for k in offs:
            j = i + k
            if j < 0 or j >= n or not bounded[j]:
                continue
            off_m = k * dx
            row = np.zeros(nv)
            row[i] = 1.0
            row[i + 1] += off_m / (2 * dx)
            row[i - 1] -= off_m / (2 * dx)
            lo = y_lo_m[j] + h + margin_m if np.isfinite(y_lo_m[j]) else -np.inf
            hi = y_hi_m[j] - h - margin_m if np.isfinite(y_hi_m[j]) else np.inf
            rows.append(row); lbs.append(lo); ubs.append(hi)
    if peak:                                     # -t <= y''_i <= t
        for i in range(n - 2):
            for sign in (1.0, -1.0):
                row = np.zeros(nv)
                row[:n] = sign * d2[i]
                row[n] = 1.0
                rows.append(row); lbs.append(0.0); ubs.append(np.inf)
    lbx = np.full(nv, -np.inf)
    ubx = np.full(nv, np.inf)
    if fixed_until_x_m is not None:
        sel = np.concatenate((x <= fixed_until_x_m, np.zeros(nv - n, bool)))
        lbx[sel] = ubx[sel] = y_start_m
    for a, b in ((n - 1, n - 2), (n - 2, n - 3)):  # straight exit
        row = np.zeros(nv)
        row[a], row[b] = 1.0, -1.0
        rows.append(row); lbs.append(0.0); ubs.append(0.0)
    A = np.array(rows)
    Hs = ca.sparsify(ca.DM(H))
    As = ca.sparsify(ca.DM(A))
    solver = ca.conic("refline", "highs", {"h": Hs.sparsity(), "a": As.sparsity()},
                      {"error_on_fail": False, "highs": {"output_flag": False}})
    g = np.zeros(nv)
    g[n:] = peak_weight
    sol = solver(h=Hs, g=g, a=As, lba=np.array(lbs), uba=np.array(ubs), lbx=lbx, ubx=ubx)
    if not solver.stats().get("success", True):
        raise ValueError(f"min_curvature_line: QP failed ({solver.stats().get('return_status')}); "
                         "the corridor may be too narrow for the car")
    return np.asarray(sol["x"]).ravel()[:n]


__all__ = ["CarBody", "LineWeights", "min_curvature_line"]
