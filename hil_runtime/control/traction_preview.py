"""The traction NMPC's friction preview as one compiled function, run in the solver's tick.

Per tick the preview reads the friction map at the N + 1 preview nodes (10)-(11) and, with the delay
predictor, at the middle of each control period in the powertrain's pipe: S + V tt + 1/2 a tt^2 at
tt = t_fut + dt_delay, and S + t (V + 1/2 a t) at the period midpoints t; a further friction parameter (awd's
rear axle) at its offset. The map is a table (``FrictionMap.lookup_table``: the map eroded by the
localisation margin) of at most ``TABLE_CAPACITY`` edges; then every mu is capped (``map_check``).
The function computes exactly the operations the numpy version did, so the results are bit for bit
those of before (docs/perf_nmpc.md, "The controller's Python").
"""
from __future__ import annotations

import logging

import casadi as ca
import numpy as np

log = logging.getLogger(__name__)

# edges of the friction table the compiled preview holds: a map with more (after erosion) is coarsened,
# never upwards in mu (``fill_table``); 4096 edges are a 40 km road in 10 m pieces
TABLE_CAPACITY = 4096


def preview_function(n_nodes: int, n_periods: int, offsets_m, capacity: int = TABLE_CAPACITY) -> ca.Function:
    """(T [s] (n_nodes + n_periods: tt of the nodes, then the periods' midpoints), q = [S + map offset [m],
    V [m/s], a [m/s^2]], edges [m] (capacity + 2: -inf, the table's edges, +inf padding), mu [-] (capacity + 2),
    cap [-] (1; inf: none)) -> (positions [m], mu [-]), each (n_nodes + n_periods, one column per friction
    parameter at ``offsets_m`` [m] from the first, which is 0)."""
    M = n_nodes + n_periods
    T, q = ca.MX.sym("T", M), ca.MX.sym("q", 3)
    edges, mus, cap = ca.MX.sym("edges", capacity + 2), ca.MX.sym("mu_table", capacity + 2), ca.MX.sym("cap")
    s0, V, a = q[0], q[1], q[2]
    half_a = 0.5 * a
    tt, tp = T[:n_nodes], T[n_nodes:]
    parts = [(tt * half_a) * tt + tt * V]          # 1/2 a tt^2 + V tt (with a = 0: V tt, the same bits)
    if n_periods:
        parts.append((tp * half_a + V) * tp)       # t (V + 1/2 a t)
    W = ca.vertcat(*parts) + s0
    cols = [W] + [W + off for off in offsets_m[1:]]
    Q = ca.horzcat(*cols)
    lows = [ca.low(edges, c, {"lookup_mode": "binary"}) for c in cols]
    MU = ca.fmin(ca.horzcat(*[mus[i] for i in lows]), cap)
    return ca.Function(f"traction_preview_{n_nodes}_{n_periods}_{len(cols)}", [T, q, edges, mus, cap], [Q, MU],
                       ["T", "q", "edges", "mu_table", "cap"], ["positions", "mu"])


def fill_table(edges_buf: np.ndarray, mu_buf: np.ndarray, edges: np.ndarray, mus: np.ndarray) -> bool:
    """Write a lookup table (edges [m], mu [-] one longer: mu[i] holds from edge i-1 to edge i) into the compiled
    preview's buffers: -inf in front, +inf padding behind (the last mu repeated). More edges than the buffers
    hold: neighbouring pieces merged two by two, each at the lower mu of the two (a coarser map, never more grip
    than the map says). Returns True when it had to coarsen."""
    capacity = edges_buf.size - 2
    coarse = False
    while edges.size > capacity:
        coarse = True
        # merge piece pairs: keep every second edge; a merged piece's mu is the lower of the pieces it covers
        keep = edges[1::2]
        m = np.minimum(mus[0:-1:2][:keep.size], mus[1::2][:keep.size])
        mus = np.concatenate([m, [mus[2 * keep.size:].min()]])
        edges = keep
    n = edges.size
    edges_buf[0] = -np.inf
    edges_buf[1:n + 1] = edges
    edges_buf[n + 1:] = np.inf
    mu_buf[:n + 1] = mus
    mu_buf[n + 1:] = mus[-1]
    return coarse


__all__ = ["TABLE_CAPACITY", "fill_table", "preview_function"]
