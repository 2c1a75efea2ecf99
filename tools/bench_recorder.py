"""Benchmark: caller-side cost of the Rerun recorder in a paced 100 Hz loop.

Per tick: 60 scalars + 3 series (NMPC prediction FL/FR, mu ahead, V_max ahead; 20 points)
+ 1 pose, with the "save" sink, against the same loop with the "off" recorder, in blocks
alternating off/save in one run.  Also times a fixed synthetic control workload in each tick
and the tick wake-up lateness, to show interference from the recorder's background thread (GIL).

    .venv/bin/python tools/bench_recorder.py [--block-s 5] [--blocks 2] [--out /tmp/bench.rrd]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time

import numpy as np

from hil_runtime.recorder import RerunSink, make_recorder

TICK_S = 0.01
N_SCALARS = 60
HORIZON = 20


def workload(a: np.ndarray) -> float:
    """Fixed stand-in for a control step (about 0.1-0.3 ms of numpy)."""
    s = 0.0
    for _ in range(20):
        s += float(np.dot(a, a))
    return s


def run_block(rec, seconds: float, t_start: float) -> dict[str, np.ndarray]:
    n = int(round(seconds / TICK_S))
    names = [f"runtime/rx/MSG{i // 6}/Signal{i}" for i in range(N_SCALARS)]
    x_h = np.linspace(0.0, 0.5, HORIZON)  # horizon time [s]
    x_d = x_h * 20.0  # distance ahead [m]
    a = np.random.default_rng(0).standard_normal(2000)
    rec_cost, work, late = np.zeros(n), np.zeros(n), np.zeros(n)
    next_wake = time.perf_counter()
    for k in range(n):
        next_wake += TICK_S
        delay = next_wake - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        late[k] = time.perf_counter() - next_wake
        t = t_start + k * TICK_S
        w0 = time.perf_counter()
        workload(a)
        work[k] = time.perf_counter() - w0
        values = {p: np.sin(t + i) for i, p in enumerate(names)}  # built by the runtime anyway
        pred = np.cos(x_h + t)
        slip, mu, v_max = {"FL": pred, "FR": -pred}, {"mu": 0.5 + 0.4 * pred}, {"v_max": 20 + pred}
        c0 = time.perf_counter()
        rec.scalars(t, values)
        rec.series(t, "runtime/nmpc/pred/slip", x_h, slip)
        rec.series(t, "runtime/preview/mu", x_d, mu)
        rec.series(t, "runtime/preview/v_max_mps", x_d, v_max)
        rec.pose(t, "world/car", 20 * t, 0.0, 0.01 * t, 4.6, 1.8)
        rec_cost[k] = time.perf_counter() - c0
    return {"rec": rec_cost, "work": work, "late": late}


def pct(a: np.ndarray, q: float) -> float:
    return float(np.percentile(a, q))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--block-s", type=float, default=5.0, help="seconds per block (default 5)")
    ap.add_argument("--blocks", type=int, default=2, help="off/save block pairs (default 2)")
    ap.add_argument("--flush-period-s", type=float, default=None, help="Recorder flush_period_s")
    ap.add_argument("--out", default=None, help=".rrd path for the save sink (default: temp file)")
    args = ap.parse_args()
    out = args.out or os.path.join(tempfile.mkdtemp(prefix="bench_rec_"), "bench.rrd")

    off = make_recorder("off", "bench")
    kw = {} if args.flush_period_s is None else {"flush_period_s": args.flush_period_s}
    save = make_recorder(RerunSink("save", path=out), "bench", blueprint="traction", **kw)
    res = {"off": [], "save": []}
    t0 = 0.0
    cpu0 = save.stats.background_cpu_s
    for _ in range(args.blocks):
        for name, rec in (("off", off), ("save", save)):
            res[name].append(run_block(rec, args.block_s, t0))
            t0 += args.block_s
    save.close()
    st = save.stats
    agg = {k: {m: np.concatenate([b[m] for b in v]) for m in ("rec", "work", "late")} for k, v in res.items()}

    print(f"100 Hz loop, {args.blocks} x {args.block_s:.0f} s per recorder, per tick: {N_SCALARS} scalars, "
          f"3 series x {HORIZON} pts (4 curves), 1 pose")
    print(f"{'recorder':8s} {'calls/tick med us':>18s} {'p99 us':>8s} {'max us':>8s} {'share med':>10s} "
          f"{'share p99':>10s} | {'work med us':>11s} {'p99':>7s} | {'late med us':>11s} {'p99':>7s}")
    for k in ("off", "save"):
        r, w, lt = (agg[k][m] * 1e6 for m in ("rec", "work", "late"))
        print(f"{k:8s} {pct(r, 50):18.1f} {pct(r, 99):8.1f} {r.max():8.1f} {pct(r, 50) / 1e4:10.2%} "
              f"{pct(r, 99) / 1e4:10.2%} | {pct(w, 50):11.1f} {pct(w, 99):7.1f} | {pct(lt, 50):11.1f} "
              f"{pct(lt, 99):7.1f}")
    save_s = args.blocks * args.block_s
    print(f"save sink: {st.samples_dropped} dropped of {st.calls} calls, {st.samples_logged} rows in "
          f"{st.batches_sent} batches / {st.sends} send_columns; background thread CPU "
          f"{(st.background_cpu_s - cpu0) / save_s:.1%} of one core while recording (approx.); "
          f"queue high water {st.queue_high_water}; file {os.path.getsize(out) / 1e6:.1f} MB at {out}")
    print(f"recorder.stats (caller side, per call): mean {st.call_mean_us:.1f} us, p99 {st.call_p99_us:.1f} us, "
          f"max {st.call_max_us:.1f} us")
    share = pct(agg["save"]["rec"], 99) / TICK_S
    print(f"target: recorder p99 per tick < 5 % of the 10 ms tick -> {'met' if share < 0.05 else 'NOT met'} "
          f"({share:.2%})")


if __name__ == "__main__":
    main()
