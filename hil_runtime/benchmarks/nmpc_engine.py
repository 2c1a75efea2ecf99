"""`hil bench nmpc`: the NMPC engine per control step, and its QP alone in each QP form.

Four OCPs: traction (pre_nmpc, H_P = 250 ms) N = 10 and 50, dt_nmpc (H_P = 3.4 s) N = 17 and 34, and the
traction OCP of a dual-motor awd car (N = 10: two torque inputs, ten states) beside them,
each in its benchmark closed loop against its own model (``traction_nmpc``, ``braking_nmpc``).
1. ``step()`` per control step with the configured condensing (auto): median and p99 of the
   controller's step and of the solver's part of it (``shift`` + ``step``: the part the targets
   are judged on), the one C call per tick (model, checks, QP, step) and the controller's Python
   around the solver (the rest: per step, step minus solver, its median), traction with what the runtime
   gives it (the measured acceleration, the requests sent: its delay estimator runs).
2. The loop's QPs recorded and solved again by each QP form and each HPIPM/BLASFEO build,
   interleaved QP by QP (the same work at the same moment of a shared machine): uncondensed with
   x0 as a zero-width box (no x0 elimination), uncondensed with x0 eliminated,
   partial condensing to N/2 stages, full condensing, and the last three with the slack inputs as
   HPIPM soft constraints (``nmpc.slacks``); each with the casadi wheel's build and with
   acados' AVX2 build (``nmpc.blas_builds``, where this CPU runs it); median / p99 per QP, median
   iterations, ratio of medians to the first form of the casadi build.
The targets (``TARGETS_US``) are acados' times per control step on the same OCPs, taken on another
host (where they come from: docs/code-notes.md; acados on this host: tools/bench_acados.py).
"""
from __future__ import annotations

import time

import numpy as np

from ..nmpc import blas_builds, hpipm_direct
from ..nmpc.rti import STAGE_OUTPUTS
from ..timing import host_noise
from . import braking_nmpc, traction_nmpc

# target per OCP [us]: acados' time per control step on the same OCP, taken on another host (docs/code-notes.md)
TARGETS_US = {("traction", 10): 220, ("traction", 50): 360, ("dt_nmpc", 17): 1500, ("dt_nmpc", 34): 2800}
# the same loop on the dual-motor awd car (two torque inputs, four wheels: 10 states); no acados target
AWD_VEHICLE = "tesla_model3_awd"
OCPS = (*TARGETS_US, ("traction_awd", 10))
P99_OVER_MEDIAN_MAX = 2.5          # a target is met only with p99 <= this x median (no long tail)
# each benchmark loop runs this many times from its reset (the same steps: checked); 'work p99/med' takes
# each step's fastest run, which a host interruption rarely hits in all of them
REPEATS = 3
FORMS = (("none, x0 as box", "none", 0, False, False), ("none", "none", 0, True, False),
         ("partial N/2", "partial", 0, True, False), ("full", "full", 0, True, False),
         ("none, soft", "none", 0, True, True), ("partial N/2, soft", "partial", 0, True, True),
         ("full, soft", "full", 0, True, True))


def _timed_tick(solver, out: list, solver_out: list):
    """Wrap the solver's one C call per tick so that its wall time [us] is appended to ``out``, and
    the solver's own part of a control step (``shift`` + ``step``: bounds and parameters written by
    the controller, the warm start shifted, the tick, the step copied out; what the targets are
    judged on) so that it is appended to ``solver_out``."""
    tick, shift, step = solver._direct.tick, solver.shift, solver.step
    pending = [0.0]

    def timed(inject=False):
        t0 = time.perf_counter()
        rc = tick(inject)
        out.append((time.perf_counter() - t0) * 1e6)
        return rc

    def timed_shift(*a, **kw):
        t0 = time.perf_counter()
        shift(*a, **kw)
        pending[0] = time.perf_counter() - t0

    def timed_step(*a, **kw):
        t0 = time.perf_counter()
        rc = step(*a, **kw)
        solver_out.append((time.perf_counter() - t0 + pending[0]) * 1e6)
        pending[0] = 0.0
        return rc
    solver._direct.tick, solver.shift, solver.step = timed, timed_shift, timed_step


def _loop(kind: str, N: int, record: int):
    """(controller, step times [us] (REPEATS, steps), C tick times [us], solver times [us] (one per solver
    step), recorded stage blocks, per run the steps' first inputs) of one benchmark loop run REPEATS times."""
    recorded, ticks, solver_times, runs, firsts = [], [], [], [], []

    def keep(ctrl):
        if len(recorded) < record:
            recorded.append(ctrl.solver.stage_blocks(copy=True))
        firsts[-1].append(ctrl.solver.U[:, 0].copy())

    if kind in ("traction", "traction_awd"):
        ctrl = traction_nmpc.make_controller(N, vehicle=AWD_VEHICLE if kind == "traction_awd" else "tell_ev")
        ctrl.predictions = False        # as the runtime runs it without a recorder (``runtime.build``): no horizon view
        traction_nmpc.closed_loop(ctrl, 50, runtime_inputs=True)     # warm-up
        _timed_tick(ctrl.solver, ticks, solver_times)
        for _ in range(REPEATS):        # each from ``reset``: the same steps
            firsts.append([])
            runs.append(traction_nmpc.closed_loop(ctrl, 1500, after_step=keep, runtime_inputs=True)[0])
    else:
        for _ in range(REPEATS):        # a new controller each: the same steps
            firsts.append([])
            start = [len(ticks), len(solver_times)]

            def keep_timed(ctrl, start=start):
                if start:                                          # this run's warm-up ticks out
                    del ticks[start[0]:-1], solver_times[start[1]:-1]
                    start.clear()
                keep(ctrl)
            ctrl, times, _ = braking_nmpc.closed_loop(N, steps=600, after_step=keep_timed,
                                                      on_controller=lambda c: _timed_tick(c.solver, ticks,
                                                                                          solver_times))
            runs.append(times * 1e6)
    return ctrl, np.asarray(runs), np.asarray(ticks), np.asarray(solver_times), recorded, firsts


def work_times(runs, firsts, what: str) -> np.ndarray:
    """Each step's time [us] in its fastest run, of runs of the same steps: ``runs`` (runs, steps) times,
    ``firsts`` per run the steps' first inputs; RuntimeError naming ``what`` where the runs' inputs differ (then
    they are not the same steps)."""
    first = np.asarray(firsts[0])
    if any(not np.array_equal(first, np.asarray(f)) for f in firsts[1:]):
        raise RuntimeError(f"{what}: the benchmark loop's {len(firsts)} runs differ (the first inputs of a "
                           "step): not reproducible, the 'work' column would compare different steps")
    return np.asarray(runs).min(axis=0)


def _view_cost_us(ctrl, steps: int = 600) -> float:
    """What the traction controller's horizon view (``ControlOutput.prediction``, built only when a recorder
    draws it) adds to a step [us]: the same closed loop (deterministic from ``reset``) run without and with
    it, the median over steps of the paired difference."""
    runs = []
    for on in (False, True):
        ctrl.predictions = on
        runs.append(traction_nmpc.closed_loop(ctrl, steps)[0])
    ctrl.predictions = False
    return float(np.median(runs[1] - runs[0]))


def _builds() -> list:
    """The HPIPM/BLASFEO builds to compare: the casadi wheel's, and acados' where this machine runs it."""
    builds = [blas_builds.casadi_build()]
    try:
        builds.append(blas_builds.acados_build())
    except RuntimeError as exc:
        print(f"acados' AVX2 build not compared: {exc}")
    return [b for b in builds if b is not None]


def _qp_forms(solver, recorded, rounds: int, builds):
    """Per (build, QP form): solve times [us] and iterations over the recorded QPs, interleaved QP by QP."""
    forms = []
    for build in builds:
        for label, cond, n2, elim, soft in FORMS:
            qp, blocks, _ = solver.direct_qp(cond, n2, elim, build=build, soft=soft)
            forms.append((f"{build.name}: {label}", qp, blocks))
    times = {f[0]: [] for f in forms}
    iters = {f[0]: [] for f in forms}
    for _ in range(rounds):
        for data in recorded:
            for label, qp, blocks in forms:
                for k in STAGE_OUTPUTS:
                    blocks[k][...] = data[k]
                t0 = time.perf_counter()
                qp.solve()
                times[label].append((time.perf_counter() - t0) * 1e6)
                iters[label].append(qp.info[1])
    return {label: (np.asarray(times[label]), np.asarray(iters[label]), qp.cond_stages) for label, qp, _ in forms}


def main(rounds: int = 2, record: int = 300) -> None:
    builds = _builds()
    print(f"HPIPM and BLASFEO in use: {blas_builds.selected().describe()} ($HIL_BLASFEO: "
          f"{', '.join(blas_builds.CHOICES)}; docs/perf_nmpc.md)")
    print("per control step, configured condensing. 'solver': the solver's part of the step (shift + step:")
    print("bounds and parameters written, warm start shifted, the tick, the step copied out), judged against")
    print(f"'target' [us] (acados on the same OCP, another host); 'met' also needs its p99 <= "
          f"{P99_OVER_MEDIAN_MAX:g} x median);")
    print("'C tick': the stage inputs (compiled preview), model + QP in one C call; 'controller': the controller's")
    print("Python around the solver (median over steps of step - solver) and its share of the step median; traction")
    print("as the runtime runs it (measured a_x, the requests sent) without a recorder, '+view': what the horizon")
    print("view adds when a recorder draws it (dt_nmpc builds it always).")
    print("acados itself on this host, same OCPs and recorded inputs: tools/bench_acados.py (docs/perf_acados.md)")
    noise = host_noise.measure(1.0)
    print(f"host (this thread's CPU, a busy loop of clock reads for 1 s): {noise.describe()}; 'hit': the share of")
    print("steps of the median's length one lands in (where it is over 1 %, the p99 holds such steps). Each loop")
    print(f"runs {REPEATS} times (the same steps); 'step' over all runs, 'work p99/med' of each step's fastest run")
    print("(what the steps' own work spreads, with the host's interruptions mostly out)")
    print(f"{'OCP':>14} {'condensing':>20} {'step med/p99':>13} {'solver med/p99':>15} {'p99/med':>7} "
          f"{'target':>6}          {'C tick':>7} {'controller':>10} {'share':>6} {'+view':>6} {'step p99/med':>12} "
          f"{'hit':>5} {'work p99/med':>12}")
    qp_rows = []
    for kind, N in OCPS:
        ctrl, runs, ticks, solver_t, recorded, firsts = _loop(kind, N, record)
        t, work = runs.ravel(), work_times(runs, firsts, f"{kind} N={N}")
        sol = ctrl.solver
        stages = sol.opts.qp_cond_stages or hpipm_direct.default_cond_stages(N)
        mode = sol.condensing + (f" to {stages}" if sol.condensing == "partial" else "") + \
            (", soft" if sol.soft_slacks else "")
        med, p99 = float(np.median(t)), float(np.percentile(t, 99))
        smed, sp99 = float(np.median(solver_t)), float(np.percentile(solver_t, 99))
        # the controller's part: per step (one solver step each), else the difference of the medians
        cmed = float(np.median(t - solver_t)) if t.size == solver_t.size else med - smed
        tgt = TARGETS_US.get((kind, N))
        met = tgt is not None and smed <= tgt and sp99 <= P99_OVER_MEDIAN_MAX * smed
        verdict = ("met" if met else "not met") if tgt is not None else "-"
        view = f"{_view_cost_us(ctrl):6.0f}" if kind.startswith("traction") else f"{'-':>6}"
        print(f"{kind + ' N=' + str(N):>14} {mode:>20} {med:6.0f}/{p99:<6.0f} {smed:7.0f}/{sp99:<7.0f} "
              f"{sp99 / smed:7.2f} {tgt if tgt is not None else '-':>6}  {verdict:>7} {np.median(ticks):7.0f} "
              f"{cmed:10.0f} {cmed / med:6.0%} {view} {p99 / med:12.2f} {noise.hit_share(med):5.1%} "
              f"{np.percentile(work, 99) / np.median(work):12.2f}", flush=True)
        qp_rows.append((kind, N, _qp_forms(sol, recorded, rounds, builds)))
    print(f"QP alone on the recorded QPs of those loops, interleaved ({rounds} rounds); "
          f"'vs first': median over that of {FORMS[0][0]!r} with the casadi build:")
    print(f"{'OCP':>14} {'build: QP form':>32} {'stages':>6} {'median_us':>10} {'p99_us':>8} {'iters':>5} "
          f"{'vs first':>8}")
    for kind, N, res in qp_rows:
        base = float(np.median(res[f"casadi: {FORMS[0][0]}"][0]))
        for label, (t, it, stages) in res.items():
            print(f"{kind + ' N=' + str(N):>14} {label:>32} {stages:6d} {np.median(t):10.1f} "
                  f"{np.percentile(t, 99):8.1f} {np.median(it):5.0f} {np.median(t) / base:8.2f}")


if __name__ == "__main__":
    main()
