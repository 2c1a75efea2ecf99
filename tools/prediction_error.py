"""Prediction error of the traction NMPC's integrator variants against a fine RK4 reference.

The benchmark closed loop (``hil_runtime.benchmarks.traction_nmpc``, pre_nmpc, N = 10) is run once; at every
tick each shooting interval of the solver's plan (x_n, u_n, p_n) is integrated over T_s by each integrator
variant of the solver and by RK4 with 1000 substeps (25 µs steps), and the difference of the end states is
reported per state (median and max over all intervals, in the state's unit), plus the error of the smoothed
slip ratio sigma the constraint (7) bounds; "as run": each tick's intervals by the variant the controller ran
(the coarse RK4 variants are only run where the speed keeps them stable, ros2 only where the slip is calm):

    .venv/bin/python tools/prediction_error.py [--ticks 600]
"""
from __future__ import annotations

import argparse

import numpy as np

from hil_runtime.benchmarks import traction_nmpc
from hil_runtime.control.traction_model import smoothed_slip
from hil_runtime.nmpc.ocp import SolverOptions, discretize, variant_name, variant_options


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ticks", type=int, default=600, help="closed-loop ticks sampled (default 600)")
    ap.add_argument("--every", type=int, default=5, help="every how many ticks the plan is sampled (default 5)")
    args = ap.parse_args()
    ctrl = traction_nmpc.make_controller(10)
    sol, m, cfg = ctrl.solver, ctrl.ocp.model, ctrl.cfg
    samples, ticks = [], [0]

    def keep(c):
        if ticks[0] % args.every == 0:
            samples.append((sol.X.copy(), sol.U.copy(), sol.P.copy(), int(sol.variant[0])))
        ticks[0] += 1
    traction_nmpc.closed_loop(ctrl, args.ticks, after_step=keep)
    ref = discretize(m, ctrl.Ts, SolverOptions(integrator="rk4", substeps=1000))
    variants = {variant_name(v): discretize(m, ctrl.Ts, v) for v in variant_options(sol.opts)}
    names_v = list(variants)
    xs, ws = list(ctrl._lay.x_s), list(ctrl._lay.x_w)
    err = {k: [] for k in [*variants, "as run"]}
    sig = {k: [] for k in err}
    for X, U, P, used in samples:
        for n in range(sol.N):
            x, u, p = X[:, n], U[:, n], P[:, n]
            want = np.array(ref(x, u, p)).ravel()
            s_want = smoothed_slip(want[xs], want[ws], ctrl._R, cfg.slip_smoothing_m2ps2)
            for k, f in variants.items():
                got = np.array(f(x, u, p)).ravel()
                e = np.abs(got - want)
                se = np.max(np.abs(smoothed_slip(got[xs], got[ws], ctrl._R, cfg.slip_smoothing_m2ps2) - s_want))
                err[k].append(e)
                sig[k].append(se)
                if k == names_v[used]:          # the variant the controller ran at this tick
                    err["as run"].append(e)
                    sig["as run"].append(se)
    names = [f"{n} [{unit}]" for n, unit in zip(m.x_names, m.x_units)]
    print(f"{len(samples)} plans x {sol.N} intervals of {ctrl.Ts * 1e3:g} ms from the benchmark loop "
          f"({args.ticks} ticks); |variant - RK4 x 1000| at the interval's end, median / max:")
    print(f"{'variant':>9} " + " ".join(f"{n:>22}" for n in names) + f" {'sigma [-]':>20}")
    for k in err:
        e = np.array(err[k])
        cells = " ".join(f"{np.median(e[:, i]):10.2e}/{e[:, i].max():<11.2e}" for i in range(e.shape[1]))
        s = np.array(sig[k])
        print(f"{k:>9} {cells} {np.median(s):9.2e}/{s.max():<10.2e}")


if __name__ == "__main__":
    main()
