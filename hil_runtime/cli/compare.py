"""`hil compare SET`: a scenario set's runs, the comparison table and its plots."""
from __future__ import annotations

from pathlib import Path

from .common import out_dir, removes_empty_run_dir


@removes_empty_run_dir
def cmd_compare(args) -> int:
    from ..studies.compare import run_compare   # deferred: casadi (the runs' NMPC builds)
    run_compare(args.set_file, out=out_dir(args, Path(args.set_file).stem), quick=args.quick)
    return 0


def register(sub):
    p = sub.add_parser("compare", help="run a scenario set and print the comparison table + plots")
    p.add_argument("set_file", help="e.g. configs/scenarios/mu_step_delay_sweep.yaml")
    p.add_argument("--quick", action="store_true", help="the reduced set (CI-sized)")
    p.add_argument("--out", help="output folder")
    p.set_defaults(func=cmd_compare)
