"""`hil sim`: the simulated vehicle ECU as its own process on a CAN bus (the other node of `hil run`)."""
from __future__ import annotations

from ..canio.bus import add_bus_arguments
from ..nodeio import ProcessOptions
from .common import add_scenario_args, bus_config, out_dir, recorder_for, removes_empty_run_dir, run_plan


@removes_empty_run_dir
def cmd_sim(args) -> int:
    from sim_ecu.app import main_sim  # `hil sim` composes the simulator (DESIGN §3); deferred: casadi (plant model)

    from ..plan import RunOptions     # deferred: casadi (the vehicle models)
    plan, _ = run_plan(args)
    out = out_dir(args, f"sim_{plan.scenario.name}")
    process = ProcessOptions(realtime=args.realtime, wait_s=args.wait_s)
    summary = main_sim(plan.sim, bus_config(args), args, out, RunOptions(bus_log_name=args.bus_log), process,
                       recorder_for(args, plan, out, "truth"))
    return summary["exit_code"]


def register(sub):
    p = sub.add_parser("sim", help="the simulated vehicle ECU on a CAN bus")
    add_scenario_args(p)
    p.add_argument("--realtime", action="store_true", help="wall-clock ticks (default: lockstep with `hil run`)")
    p.add_argument("--wait-s", type=float, default=60.0, help="lockstep: wait this long for `hil run`")
    add_bus_arguments(p)
    p.set_defaults(func=cmd_sim)
