"""`hil sweep FILE` (a parameter sweep of lockstep runs on Dask) and `hil sweep plot TABLE`."""
from __future__ import annotations

import logging
import tempfile
from pathlib import Path

from ..studies.sweep.design import load_sweep
from ..studies.sweep.plots import plot_table
from ..studies.sweep.runner import SweepRun, run_sweep
from ..studies.sweep.table import CSV_NAME
from .common import UsageError, out_dir, removes_empty_run_dir

RUN_ONLY = (("workers", "--workers"), ("scheduler", "--scheduler"), ("out", "--out"), ("keep_runs", "--keep-runs"),
            ("quick", "--quick"), ("compare_workers", "--compare-workers"))


def cmd_sweep(args) -> int:
    if args.file == "plot":
        return _plot(args)
    return _sweep(args)


@removes_empty_run_dir     # a run folder left empty by an error is removed
def _sweep(args) -> int:
    if args.table is not None:
        raise UsageError(f"hil sweep {args.file} {args.table}", "one sweep file (`hil sweep plot TABLE` plots a table)")
    if args.workers is not None and args.workers < 1:
        raise UsageError(f"--workers {args.workers}", "expected at least 1 worker process")
    if not getattr(args, "verbose", 0):     # the scheduler's start/stop chatter: -v shows it
        import distributed  # noqa: F401  (deferred: dask; its import sets its loggers' levels: set ours after it)
        logging.getLogger("distributed").setLevel(logging.WARNING)
    sweep = load_sweep(args.file, quick=args.quick)
    out = out_dir(args, f"sweep_{sweep.name}")
    res = run_sweep(sweep, out, SweepRun(workers=args.workers, scheduler=args.scheduler, keep_runs=args.keep_runs,
                                         plot_x=args.x, plot_y=args.y))
    if args.compare_workers:
        _compare_workers(sweep, res, args.compare_workers)
    return 0 if res.failed == 0 else 1


def _compare_workers(sweep, res, workers: int) -> None:
    """The same cases again on ``workers`` local workers (a throw-away folder): the throughput ratio."""
    if not res.ran:
        print("throughput: nothing ran in this call (all resumed): nothing to compare")
        return
    with tempfile.TemporaryDirectory(prefix="hil_sweep_compare_") as tmp:
        other = run_sweep(sweep, tmp, SweepRun(workers=workers, plots=False), log=lambda text: None)
    print(f"throughput: {res.runs_per_min:.1f} runs/min on {res.workers} worker(s), {other.runs_per_min:.1f} runs/min "
          f"on {other.workers}: ratio {res.runs_per_min / other.runs_per_min:.2f} ({res.ran} and {other.ran} runs)")


def _plot(args) -> int:
    if args.table is None:
        raise UsageError("hil sweep plot", "give the TABLE: a sweep folder's table.csv or table.parquet")
    for dest, flag in RUN_ONLY:
        if getattr(args, dest):
            raise UsageError(flag, "only for `hil sweep FILE`, not for `hil sweep plot`")
    table = Path(args.table)
    if table.is_dir():
        table = table / CSV_NAME
    for p in plot_table(table, x=args.x, y=args.y):
        print(p)
    return 0


def register(sub):
    p = sub.add_parser("sweep", help="a parameter sweep of lockstep runs on Dask (configs/sweeps/*.yaml); "
                                     "`hil sweep plot TABLE` plots its table",
                       description="hil sweep FILE: every case of a sweep file, one lockstep run each, on a local "
                                   "Dask cluster or --scheduler; the table (table.csv as rows arrive, table.parquet) "
                                   "and plots go to the sweep folder; --out with an existing sweep folder resumes it. "
                                   "hil sweep plot TABLE: the plots of a saved table. Exit code 1 if a run failed.")
    p.add_argument("file", metavar="FILE|plot", help="a sweep file (path or name in configs/sweeps), or `plot`")
    p.add_argument("table", nargs="?", default=None, metavar="TABLE",
                   help="plot: the table (table.csv, table.parquet or the sweep folder)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="local worker processes, one thread each (default: the number of CPUs)")
    p.add_argument("--scheduler", default=None, metavar="ADDR",
                   help="a running Dask scheduler, tcp://HOST:PORT (default: $DASK_SCHEDULER_ADDRESS, else local)")
    p.add_argument("--out", type=Path, default=None,
                   help="sweep folder (default: runs/<time>_sweep_<name>); an existing one is resumed")
    p.add_argument("--keep-runs", action="store_true", help="keep each run's folder under OUT/runs/ (default: removed)")
    p.add_argument("--quick", action="store_true", help="the file's quick: subset (CI-sized)")
    p.add_argument("--compare-workers", type=int, default=None, metavar="N",
                   help="afterwards run the same cases on N local workers and print the throughput ratio")
    p.add_argument("--x", action="append", default=None, metavar="KEY",
                   help="plot over this swept key (twice: a heatmap over both; default: the sweep's keys)")
    p.add_argument("--y", default=None, metavar="METRIC",
                   help="the metric to plot (default: peak_driven_slip_after_drop or max_abs_beta_deg)")
    p.set_defaults(func=cmd_sweep)
