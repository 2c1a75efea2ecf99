"""The DT-NMPC's curvature preview (curvature_sampling "interval") and speed limit as one compiled function.

Per tick, per node n of the horizon (``BrakingNMPC._preview``): K of (16)/(17), the signed curvature of
largest |K| over [S_fut,n - V T_s, S_fut,n + V T_s]; K_ref of the steering, the mean curvature over stage n of
the plan a preview time ahead; (driver model) K_car, the mean over stage n at the car; each from ``SUB`` points
of its stretch, the path's curvature linearly interpolated (0 beyond its ends); then V_max,n (16). It runs in
the solver's tick (``nmpc.stage_inputs``). The operations are numpy's (``np.interp``'s formula, the pairwise
sum of ``np.add.reduce``), so the results are bit for bit those of the numpy version before it.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from ..models.constants import G_MPS2

SUB = np.linspace(0.0, 1.0, 17)      # sample points per stretch, as fractions of it


def path_table(s_m: np.ndarray, k_1pm: np.ndarray) -> np.ndarray:
    """The path's curvature as the function's table: [s (n), K (n), slopes (n; the last 0)], with np.interp's
    slopes (K[i+1] - K[i]) / (s[i+1] - s[i])."""
    s, k = np.asarray(s_m, float), np.asarray(k_1pm, float)
    slopes = np.zeros_like(s)
    slopes[:-1] = (k[1:] - k[:-1]) / (s[1:] - s[:-1])
    return np.concatenate([s, k, slopes])


def _interp(x: ca.MX, table: ca.MX, n_path: int) -> ca.MX:
    """np.interp(x, s, K, left=0, right=0) of the table of ``path_table`` (x a column)."""
    s, k, slopes = table[:n_path], table[n_path:2 * n_path], table[2 * n_path:]
    j = ca.low(s, x, {"lookup_mode": "binary"})
    inside = slopes[j] * (x - s[j]) + k[j]
    last = ca.if_else(x == s[n_path - 1], k[n_path - 1], inside)
    return ca.if_else(x > s[n_path - 1], 0.0, ca.if_else(x < s[0], 0.0, last))


def _stage_lengths(starts: ca.MX, end: ca.MX) -> ca.MX:
    """[starts[1:], end] - starts as one vector operation (casadi would simplify the scalar (a + b) - a to b)."""
    ext = ca.vertcat(starts, end)
    return ext[1:] - ext[:-1]


def _pairwise_sum(rows: list) -> ca.MX:
    """The sum of ``rows`` (17 row vectors) in the order of numpy's pairwise summation (8 accumulators)."""
    m = len(rows)
    if m < 8:
        out = rows[0]
        for r in rows[1:]:
            out = out + r
        return out
    acc = list(rows[:8])
    i = 8
    while i < m - m % 8:
        acc = [acc[j] + rows[i + j] for j in range(8)]
        i += 8
    out = ((acc[0] + acc[1]) + (acc[2] + acc[3])) + ((acc[4] + acc[5]) + (acc[6] + acc[7]))
    for r in rows[i:]:
        out = out + r
    return out


def curvature_preview_function(n: int, n_path: int, step_s: float, preview_s: float, driver: bool,
                               v_veh_max_mps: float, k_floor_1pm: float) -> ca.Function:
    """(S_fut [m] (n), the plan [S_n; V_n] [m; m/s] (2 n: the last plan's before its shift, or S_fut and V),
    q = [V [m/s], safety factor F_s [-]], mu [-] (n), the path table (3 n_path, ``path_table``)) -> (K, K_ref,
    K_car (zeros without the driver model) [1/m], V_max [m/s]), each n."""
    S_fut, plan, q = ca.MX.sym("S_fut", n), ca.MX.sym("plan", 2 * n), ca.MX.sym("q", 2)
    mu, table = ca.MX.sym("mu", n), ca.MX.sym("path", 3 * n_path)
    V, sf = q[0], q[1]
    Sn, Vn = plan[:n], plan[n:]
    a = V * step_s
    s0_k = S_fut - a                                   # block 0: [S_fut - V T_s, S_fut + V T_s]
    ds_k = (S_fut + a) - s0_k
    end = Sn[n - 1] + Vn[n - 1] * step_s               # one stage past the plan's last node [m]
    s0_r = Vn * preview_s + Sn                         # block 1: stage n, preview_s ahead
    s0s, dss = [s0_k, s0_r], [ds_k, _stage_lengths(s0_r, end + Vn[n - 1] * preview_s)]
    if driver:                                         # block 2: stage n at the car
        s0s.append(Sn)
        dss.append(_stage_lengths(Sn, end))
    s0, ds = ca.vertcat(*s0s).T, ca.vertcat(*dss).T    # rows: one per stretch -> here columns
    m, B = SUB.size, len(s0s) * n
    points = ca.repmat(ds, m, 1) * ca.repmat(ca.DM(SUB), 1, B) + ca.repmat(s0, m, 1)   # (m, B): ds sub + s0
    k = ca.reshape(_interp(ca.vec(points), table, n_path), m, B)
    rows = [k[i, :] for i in range(m)]
    kk = [r[:, :n] for r in rows]                      # block 0: the signed K of largest |K| (the first such)
    absk = [ca.fabs(r) for r in kk]
    top = absk[0]
    for r in absk[1:]:
        top = ca.fmax(top, r)
    K = kk[m - 1]
    for i in range(m - 2, -1, -1):
        K = ca.if_else(absk[i] == top, kk[i], K)
    means = _pairwise_sum([r[:, n:] for r in rows]) / float(m)
    K_ref = means[:, :n]
    K_car = means[:, n:] if driver else ca.DM.zeros(1, n)
    K = K.T
    vmax = ca.fmin(v_veh_max_mps, ca.sqrt(sf * mu * G_MPS2 / ca.fmax(ca.fabs(K), k_floor_1pm)))
    return ca.Function(f"dt_curvature_preview_{n}_{n_path}_{int(driver)}", [S_fut, plan, q, mu, table],
                       [K, K_ref.T, K_car.T, vmax], ["S_fut", "plan", "q", "mu", "path"],
                       ["K", "K_ref", "K_car", "V_max"])


__all__ = ["SUB", "curvature_preview_function", "path_table"]
