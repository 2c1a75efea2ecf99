"""`hil run`: the runtime as its own process on a CAN bus (vcan0, udp_multicast, hardware), lockstep with
`hil sim` or in real time."""
from __future__ import annotations

from dataclasses import replace

from ..canio.bus import add_bus_arguments
from ..nodeio import ProcessOptions
from ..xcp.protection import required_key
from .common import (add_cal_args, add_scenario_args, bus_config, out_dir, recorder_for, removes_empty_run_dir,
                     run_plan, save_cal)


@removes_empty_run_dir
def cmd_run(args) -> int:
    from ..plan import RunOptions   # deferred: casadi (the NMPC builds and vehicle models)
    from ..runtime.app import main_run
    protected = args.xcp and not args.xcp_unprotected
    xcp_key = required_key(None) if protected else None      # before anything is built: a one-line error
    plan, _ = run_plan(args)
    out = out_dir(args, f"run_{plan.scenario.name}_{plan.controller}")
    options = RunOptions(bus_log_name=args.bus_log, cal_file=args.cal, xcp_key=xcp_key,
                         xcp=replace(plan.interface.xcp, enabled=True, protected=protected) if args.xcp else None)
    process = ProcessOptions(realtime=args.realtime, wait_s=args.wait_s, rt_priority=args.rt_priority,
                             rt_cpus=tuple(args.rt_cpus) if args.rt_cpus else None, rt_no_gc=args.rt_no_gc)
    summary = main_run(plan, bus_config(args), args, out, options, process, recorder_for(args, plan, out, "runtime"))
    save_cal(args, plan.controller, summary)
    return summary["exit_code"]


def register(sub):
    p = sub.add_parser("run", help="the runtime on a CAN bus (vcan0, udp_multicast, hardware)")
    add_scenario_args(p)
    p.add_argument("--realtime", action="store_true", help="wall-clock ticks (default: lockstep with `hil sim`)")
    p.add_argument("--wait-s", type=float, default=60.0, help="lockstep: wait this long for `hil sim` [s]")
    p.add_argument("--rt-priority", type=int, default=None, metavar="1-99",
                   help="real time: SCHED_FIFO priority where the OS permits (reported)")
    p.add_argument("--rt-cpus", type=lambda s: [int(c) for c in s.split(",")], default=None, metavar="CPU[,CPU]",
                   help="real time: pin the loop to these CPUs (reported)")
    p.add_argument("--rt-no-gc", action="store_true", help="real time: no automatic garbage collection during the run")
    add_cal_args(p, xcp=True)
    add_bus_arguments(p)
    p.set_defaults(func=cmd_run)
