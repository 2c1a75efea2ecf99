#!/usr/bin/env python3
"""Benchmark the real-time scheduler against a naive time.sleep(period) loop.

Runs the RealtimeClock scheduler for --seconds at --tick-ms with a small dummy task, then,
in the same process, a naive `task(); time.sleep(period)` loop for the same time. Prints the
scheduler's slack and wake-up jitter, and both loops' period error and drift.

    .venv/bin/python tools/bench_scheduler.py --seconds 5 --tick-ms 10
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from hil_runtime.timing import RealtimeClock, Scheduler, realtime_process


def dummy_task(_k: int, _t: float, _a=np.arange(256.0)) -> None:
    float(np.dot(_a, _a))                              # a few us of work


def pct(a, q) -> float:
    return float(np.percentile(a, q)) if len(a) else float("nan")


def bench_scheduler(seconds: float, tick_s: float, spin_us: float):
    n = int(round(seconds / tick_s))
    wake_ns = np.zeros(n, dtype=np.int64)
    idx = np.full(n, -1, dtype=np.int64)
    i = [0]

    def stamp(k: int, t: float) -> None:
        wake_ns[i[0]] = time.monotonic_ns()
        idx[i[0]] = k
        i[0] += 1

    clock = RealtimeClock(tick_s, spin_margin_s=spin_us * 1e-6)
    s = Scheduler(clock, stats_window=n)
    s.add_task("stamp", stamp)
    s.add_task("dummy", dummy_task)
    s.run(duration_s=seconds)
    m = i[0]
    w, k = wake_ns[:m], idx[:m]
    consecutive = np.diff(k) == 1
    period_err_us = (np.diff(w)[consecutive] - clock.tick_ns) / 1e3
    drift_us = ((w[-1] - w[0]) - (k[-1] - k[0]) * clock.tick_ns) / 1e3
    return s.stats, period_err_us, drift_us


def bench_naive(seconds: float, tick_s: float):
    n = int(round(seconds / tick_s))
    wake_ns = np.zeros(n, dtype=np.int64)
    for j in range(n):
        wake_ns[j] = time.monotonic_ns()
        dummy_task(j, 0.0)
        time.sleep(tick_s)
    period_err_us = (np.diff(wake_ns) - round(tick_s * 1e9)) / 1e3
    drift_us = ((wake_ns[-1] - wake_ns[0]) - (n - 1) * round(tick_s * 1e9)) / 1e3
    return period_err_us, drift_us


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument("--seconds", type=float, default=5.0, help="duration of each loop, s")
    ap.add_argument("--tick-ms", type=float, default=10.0, help="base tick, ms")
    ap.add_argument("--spin-us", type=float, default=200.0, help="spin margin before each release, us")
    ap.add_argument("--priority", type=int, default=None, help="request SCHED_FIFO at this priority")
    ap.add_argument("--cpus", type=str, default=None, help="CPU affinity, e.g. 1 or 0,1")
    ap.add_argument("--no-gc", action="store_true", help="gc.disable() during the runs")
    a = ap.parse_args(argv)
    tick_s = a.tick_ms * 1e-3
    cpus = None if a.cpus is None else [int(c) for c in a.cpus.split(",")]

    with realtime_process(a.priority, cpus, a.no_gc) as rep:
        print(f"realtime settings applied: {rep.as_dict()}")
        stats, s_err, s_drift = bench_scheduler(a.seconds, tick_s, a.spin_us)
        n_err, n_drift = bench_naive(a.seconds, tick_s)

    d = stats.summary()
    print(f"\n== scheduler (RealtimeClock, tick {a.tick_ms:g} ms, spin {a.spin_us:g} us, "
          f"{a.seconds:g} s) ==")
    print(stats.format())
    print(f"\nslack          median {d['slack_median_us']:9.1f} us   p99 (worst side) "
          f"{d['slack_p99_us']:9.1f} us   min {d['slack_min_us']:9.1f} us")
    print(f"wake-up jitter median {d['lateness_median_us']:9.1f} us   p99 "
          f"{d['lateness_p99_us']:9.1f} us   max {d['lateness_max_us']:9.1f} us")
    print(f"overruns {d['overruns']}   skipped ticks {d['skipped_ticks']}")

    s_abs, n_abs = np.abs(s_err), np.abs(n_err)
    print(f"\n== period error |actual - {a.tick_ms:g} ms| (us) ==")
    print(f"{'loop':28s}{'median':>10s}{'p99':>10s}{'drift over run':>17s}")
    print(f"{'scheduler (deadline+spin)':28s}{pct(s_abs, 50):10.1f}{pct(s_abs, 99):10.1f}"
          f"{s_drift:14.1f} us")
    print(f"{'naive time.sleep(period)':28s}{pct(n_abs, 50):10.1f}{pct(n_abs, 99):10.1f}"
          f"{n_drift:14.1f} us")
    print(f"ratio naive/scheduler: median {pct(n_abs, 50) / max(pct(s_abs, 50), 1e-3):.1f}x, "
          f"p99 {pct(n_abs, 99) / max(pct(s_abs, 99), 1e-3):.1f}x")


if __name__ == "__main__":
    main()
