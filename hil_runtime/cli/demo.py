"""`hil demo`: the closed loop in one process (simulated car + runtime, lockstep on a virtual bus), the
summary against a passive baseline run, and the run folder's files."""
from __future__ import annotations

import time

from ..analysis.report import print_summary
from .common import (add_cal_args, add_scenario_args, interface_choice, out_dir, removes_empty_run_dir, rerun_spec,
                     run_plan, save_cal)


@removes_empty_run_dir
def cmd_demo(args) -> int:
    from ..harness.lockstep import run_lockstep   # deferred: casadi (the NMPC builds and vehicle models)
    from ..plan import RunOptions, resolve
    plan, run = run_plan(args)
    sc, controller = plan.scenario, plan.controller
    imap, dbc = interface_choice(args, run)
    out = out_dir(args, f"{sc.name}_{controller}")
    print(f"hil demo: scenario {sc.name} ({sc.description}), controller {controller}, lockstep on a virtual bus"
          + (f", interface map {plan.interface.source}" if imap or dbc else ""))
    res = run_lockstep(plan, out, RunOptions(rerun=rerun_spec(args, "save"), bus_log_name=args.bus_log,
                                             cal_file=args.cal))
    save_cal(args, controller, res.summary["runtime"])
    base = None
    if res.summary["exit_code"]:                 # Ctrl-C / SIGTERM / an error: the files are written
        print_summary(res, None)
        print(f"run ended: {res.summary['exit_reason']}")
        return res.summary["exit_code"]
    if controller != "passive" and not args.no_baseline:
        base = run_lockstep(resolve(sc, "passive", interface=imap, dbc=dbc), out / "passive_baseline")
    print_summary(res, base)
    if res.recorder is not None:
        rec = res.recorder.rec
        print(f"serving the recording: open {getattr(rec, 'web_url', None) or getattr(rec, 'grpc_url', '')} "
              "(Ctrl-C to stop)")
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
        finally:
            res.recorder.close()
    return 0


def register(sub):
    p = sub.add_parser("demo", help="closed loop in one process: simulated car + runtime on a virtual bus")
    add_scenario_args(p)
    p.add_argument("--no-baseline", action="store_true", help="skip the passive comparison run")
    add_cal_args(p)
    p.set_defaults(func=cmd_demo)
