"""`hil faults [SET]`: a fault-injection matrix on one scenario, one lockstep run per row, and its table
(the study itself: ``hil_runtime.studies.fault_matrix``)."""
from __future__ import annotations

import os
from pathlib import Path

from ..paths import new_run_dir
from ..studies.fault_matrix import run_fault_set


def cmd_faults(args) -> int:
    out = Path(args.out) if args.out else new_run_dir(f"faults_{Path(args.set_file).stem}")
    out.mkdir(parents=True, exist_ok=True)
    rows = run_fault_set(args.set_file, out, quick=args.quick, jobs=args.jobs)
    return 1 if any(r["crash"] or r["bad_frames_sent"] for r in rows) else 0


def register(sub) -> None:
    p = sub.add_parser("faults", help="run a fault-injection matrix on a scenario and print the table")
    p.add_argument("set_file", nargs="?", default="mu_step_pre_nmpc",
                   help="a fault set in configs/faults (default: mu_step_pre_nmpc; also mu_step_rwd_pre_nmpc, "
                        "u_turn_dt_nmpc)")
    p.add_argument("--quick", action="store_true", help="only the set's quick rows")
    p.add_argument("-j", "--jobs", type=int, default=os.cpu_count() or 1,
                   help="runs at a time, one worker process each (default: the number of CPUs)")
    p.add_argument("--out", help="output folder (default: runs/<timestamp>_faults_<set>)")
    p.set_defaults(func=cmd_faults)
