"""The traction NMPC's per-tick decisions as one compiled function, run in the solver's tick.

From the few numbers the controller writes each tick (``FEED``: the estimate's S, V and a_x with their validity,
the driver's demand, the requests sent last period, the ros2 rule's verdict) and the measured state, it computes
in this order:
1. the online delay estimate per motor (``estimation.delay``: the whole update, on the estimator's own state),
   dt_delay = the largest + the margin, and from it the preview's lookup times t_fut + dt_delay and which of the
   delay predictor's periods run (those within dt_delay, the last ones);
2. the friction preview (``traction_preview``) at those times;
3. the driven wheels' loads (``WheelLoads``: from the measured a_x, or before it is valid from the motors'
   torque, capped at node 0's friction);
4. the integrator variant by speed and the largest load (the step schedule's table) and, where the ros2 rule
   allows it, the ros2 variant in place of the dearer RK4 ones.
Each is the operations the Python version did, in its order (bit for bit; tests/test_stage_inputs.py). The
controller copies the results into P, the predictor's rows and the variant (``nmpc.stage_inputs.Copy``).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import casadi as ca
import numpy as np

from ..estimation.delay import state_layout
from ..models.constants import G_MPS2
from .traction_model import WheelLoads, wheel_torque_Nm
from .traction_preview import TABLE_CAPACITY, preview_function

# the controller's per-tick numbers, in this order; then the driver's demand per motor [Nm], then per delay
# estimator [the request sent last period [Nm], 1 where it and the motor's measured torque are there]
FEED = ("s_map_m",       # S + the map's offset [m]
        "speed_mps",     # V [m/s]
        "ax_mps2",       # the measured a_x [m/s^2] (0 where not valid)
        "ax_ok",         # 1: the measured a_x is valid
        "motor_ok",      # 1: the (first) motor's measured torque is valid
        "implicit_ok")   # 1: the ros2 rule allows the ros2 variant this tick (``TractionNMPC._implicit_allowed``)


@dataclass(frozen=True)
class TickSpec:
    """What the function is built from, fixed at the controller's construction."""
    nx: int                              # states
    x_tau: tuple                         # rows of the motor torques in x (one per motor)
    t_fut_s: tuple                       # the preview nodes' times [s]
    period_s: float                      # control period [s]
    n_periods: int                       # the delay predictor's periods (0: no predictor)
    offsets_m: tuple                     # the friction parameters' offsets from the first [m]
    preview: bool                        # the friction preview (else the current friction, an input)
    preview_accel: bool                  # S_fut with + 1/2 a t^2 (a = max(a_x, 0))
    margin_s: float                      # added to the estimated delay [s]
    estimators: tuple                    # estimation.delay.DelayEstimator per motor (empty: a fixed dt_delay)
    loads: WheelLoads                    # the driven wheels' loads
    use_measured_ax: bool                # the loads from the measured a_x (else from the torque)
    gear_ratios: tuple                   # per motor [-]
    radius_m: float                      # wheel radius [m]
    mass_kg: float                       # vehicle mass [kg]
    # the step schedule: (loads of its rows [N], per row the (variant, from speed [m/s]) in order, the RK4
    # variants ros2 replaces (ascending), ros2's variant index or None); None: one variant
    schedule: Optional[tuple] = None


def feed_size(spec: TickSpec) -> int:
    """Numbers in the feed: ``FEED``, the demand per motor, two per delay estimator."""
    return len(FEED) + len(spec.x_tau) + 2 * len(spec.estimators)


def tick_function(spec: TickSpec) -> tuple[ca.Function, list, list]:
    """(function, input names, output names). Inputs: x (nx), feed (``feed_size``), then with the preview and no
    estimator T [s] (the lookup times, fixed), edges, mu_table, cap; without the preview mu_now (one per friction
    parameter); then each estimator's state. Outputs: with the preview positions [m] and mu [-] (nodes and
    periods x parameters), fz [N] (per driven wheel); with a schedule variant ([variant, the RK4 variant: the
    one a failed ros2 tick runs again with]); each estimator's next state; with estimators delay ([dt_delay [s],
    1 if every estimator is identified]) and with the predictor switch (1 per period that runs)."""
    n_nodes, nd, m = len(spec.t_fut_s), spec.n_periods, len(spec.x_tau)
    x, feed = ca.MX.sym("x", spec.nx), ca.MX.sym("feed", feed_size(spec))
    ins, outs = [("x", x), ("feed", feed)], []
    s_map, V, ax, ax_ok = (feed[i] for i in range(4))          # FEED's first four
    est_outs = []
    dt = None
    if spec.estimators:
        dt, T, est_ins, est_outs, switch = _delay(spec, x, feed)
    if spec.preview:
        if dt is None:
            T = ca.MX.sym("T", n_nodes + nd)
            ins.append(("T", T))
        edges, mus = ca.MX.sym("edges", TABLE_CAPACITY + 2), ca.MX.sym("mu_table", TABLE_CAPACITY + 2)
        cap = ca.MX.sym("cap")
        ins += [("edges", edges), ("mu_table", mus), ("cap", cap)]
        a = ca.if_else(ax_ok, ca.fmax(0.0, ax), 0.0) if spec.preview_accel else ca.MX(0.0)
        Q, MU = preview_function(n_nodes, nd, spec.offsets_m)(T, ca.vertcat(s_map, V, a), edges, mus, cap)
        outs += [("positions", Q), ("mu", MU)]
        mu0 = MU[0, 0]
    else:
        mu_now = ca.MX.sym("mu_now", len(spec.offsets_m))
        ins.append(("mu_now", mu_now))
        mu0 = mu_now[0]
    # the loads and the variant as SX functions inside the MX one: the same operations, and in casadi's virtual
    # machine (no compiler) a few SX instructions instead of ~200 MX nodes
    nf = len(FEED)
    fz = _sx_call("traction_loads", lambda xs, f, m0: ca.vertcat(*_loads(
        spec, xs, f[2], f[3], f[4], [f[nf + k] for k in range(m)], m0)), x, feed, mu0)
    outs.append(("fz", fz))
    if spec.schedule is not None:
        def variant(fzs, f):
            fz_max = fzs[0]
            for i in range(1, fzs.numel()):
                fz_max = ca.fmax(fz_max, fzs[i])
            return _variant(spec.schedule, 0.9 * f[1], fz_max, f[5])
        outs.append(("variant", _sx_call("traction_variant", variant, fz, feed)))
    if spec.estimators:
        ins += est_ins
        outs += est_outs
        flags = [nxt[state_layout(de.n)["identified"]] for de, (_, nxt) in zip(spec.estimators, est_outs)]
        ident = flags[0]
        for f in flags[1:]:
            ident = ca.logic_and(ident, f)
        outs.append(("delay", ca.vertcat(dt, ident)))
        if nd:
            outs.append(("switch", switch))
    fun = ca.Function(f"traction_tick_{n_nodes}_{nd}_{m}_{len(spec.estimators)}_{int(spec.preview)}",
                      [v for _, v in ins], [v for _, v in outs], [n for n, _ in ins], [n for n, _ in outs])
    return fun, [n for n, _ in ins], [n for n, _ in outs]


def _delay(spec: TickSpec, x, feed):
    """dt_delay [s] from the estimators (each updated with the request sent last period and the motor's measured
    torque, where both are there), the lookup times T [s] (t_fut + dt_delay, then the predictor's periods'
    midpoints, 0 for a period that does not run), the estimators' state inputs and next-state outputs, and the
    predictor's switch row."""
    base = len(FEED) + len(spec.x_tau)
    est_ins, est_outs, delays = [], [], []
    for k, de in enumerate(spec.estimators):
        st = ca.MX.sym(f"delay_state_{k}", de.state.size)
        nxt, d = de.function(st, ca.vertcat(feed[base + 2 * k], x[spec.x_tau[k]], feed[base + 2 * k + 1]))
        est_ins.append((f"delay_state_{k}", st))
        est_outs.append((f"delay_state_next_{k}", nxt))
        delays.append(d)
    dt = delays[0]
    for d in delays[1:]:
        dt = ca.fmax(dt, d)
    dt = dt + spec.margin_s
    T = ca.DM(list(spec.t_fut_s)) + dt
    switch = None
    nd = spec.n_periods
    if nd:
        n_on = ca.fmin(nd, _round_half_even(dt / spec.period_s))
        j = ca.DM(np.arange(nd, dtype=float)) - (nd - n_on)   # index among the periods that run (from 0)
        switch = j >= 0
        T = ca.vertcat(T, ca.if_else(switch, (j + 0.5) * spec.period_s, 0.0))
    return dt, T, est_ins, est_outs, switch


def _sx_call(name: str, build, *args):
    """``build`` on SX symbols shaped like the MX ``args``, as one SX function called on them."""
    syms = [ca.SX.sym(f"{name}_{i}", a.size1(), a.size2()) for i, a in enumerate(args)]
    return ca.Function(name, syms, [build(*syms)])(*args)


def _round_half_even(v):
    """Python's round() of v >= 0 (ties to even): floor, plus one above a half or at a half with an odd floor
    (v - floor(v) is exact)."""
    r = ca.floor(v)
    frac = v - r
    up = ca.logic_or(frac > 0.5, ca.logic_and(frac == 0.5, ca.fmod(r, 2.0) == 1.0))
    return r + up


def _loads(spec: TickSpec, x, ax, ax_ok, motor_ok, tau_d, mu0) -> list:
    """The driven wheels' loads [N] at the measured a_x, or (not valid yet: a slower IMU frame at start-up) at the
    motors' actual torque (else the driver's demand, which the powertrain's delay has not delivered yet) over
    R m, capped at node 0's friction x g."""
    taus = tau_d
    if spec.use_measured_ax:
        taus = [ca.if_else(motor_ok, x[i], t) for i, t in zip(spec.x_tau, tau_d)]
    total = wheel_torque_Nm(taus, spec.gear_ratios, ca.fmax)
    ax_used = ca.fmin(total / spec.radius_m / spec.mass_kg, mu0 * G_MPS2)
    if spec.use_measured_ax:
        ax_used = ca.if_else(ax_ok, ax, ax_used)
    return spec.loads(ax_used, ca.fmax, ca.fmin)


def _variant(schedule, Vq, fz, implicit_ok):
    """[variant, the RK4 variant] for 0.9 V = ``Vq`` [m/s] and the largest load ``fz`` [N]: the table row at the
    next load above fz, in it the first variant (fewest substeps first) from whose speed on it is stable; the
    ros2 variant instead where it replaces that one and ``implicit_ok``."""
    fzs, rows, dearer, implicit = schedule
    per_row = []
    for row in rows:
        i = ca.SX(0.0)
        for k, v in reversed(row):
            i = ca.if_else(Vq >= v, float(k), i)
        per_row.append(i)
    rk4 = per_row[-1]
    for j in range(len(fzs) - 2, -1, -1):         # bisect_left: the first row whose load is >= fz
        rk4 = ca.if_else(fzs[j] >= fz, per_row[j], rk4)
    variant = rk4
    if implicit is not None and dearer:
        replaced = rk4 == float(dearer[0])
        for d in dearer[1:]:
            replaced = ca.logic_or(replaced, rk4 == float(d))
        variant = ca.if_else(ca.logic_and(implicit_ok, replaced), float(implicit), rk4)
    return ca.vertcat(variant, rk4)


__all__ = ["FEED", "TickSpec", "feed_size", "tick_function"]
