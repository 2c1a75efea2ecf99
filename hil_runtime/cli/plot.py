"""`hil plot RUN_DIR...` (paper-style figures of saved runs) and `hil export RUN_DIR --csv|--mf4`."""
from __future__ import annotations

import time
from pathlib import Path

from ..analysis.export import export_csv, export_mf4
from ..analysis.figures import plot_runs


def cmd_plot(args) -> int:
    t0 = time.perf_counter()
    paths = plot_runs(args.run_dirs, out=args.out)
    for p in paths:
        print(p)
    print(f"hil plot: {len(paths)} figures from {len(args.run_dirs)} run(s) in {time.perf_counter() - t0:.1f} s")
    return 0


def cmd_export(args) -> int:
    if not (args.csv or args.mf4):
        raise ValueError("hil export: give --csv and/or --mf4")
    paths = []
    if args.csv:
        paths += export_csv(args.run_dir, args.out)
    if args.mf4:
        paths.append(export_mf4(args.run_dir, args.out))
    for p in paths:
        print(p)
    return 0


def register(sub):
    p = sub.add_parser("plot", help="paper-style figures (Fig. 3 traction; Fig. 5/6/7 braking) of saved run folders")
    p.add_argument("run_dirs", nargs="+", metavar="RUN_DIR",
                   help="run folders (runtime_trace.arrows, truth_trace.arrows, summary.json); several overlay")
    p.add_argument("--out", type=Path, default=None, help="folder for the PNGs (default: the first RUN_DIR)")
    p.set_defaults(func=cmd_plot)

    p = sub.add_parser("export", help="a run folder's traces as CSV files and/or one ASAM MDF4 (.mf4) file")
    p.add_argument("run_dir", metavar="RUN_DIR")
    p.add_argument("--csv", action="store_true", help="runtime_trace.csv and truth_trace.csv (columns: trace keys)")
    p.add_argument("--mf4", action="store_true", help="traces.mf4: groups runtime and truth, units per channel")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: RUN_DIR)")
    p.set_defaults(func=cmd_export)
