"""`hil replay`: a recorded bus log through the runtime, with --check against the runtime's own frames."""
from __future__ import annotations

import json
from pathlib import Path

from ..config.scenario import load_scenario
from ..control.show import parse_sets
from ..nodeio import RunEnd
from .common import UsageError, add_map_arguments, out_dir, removes_empty_run_dir, rerun_spec


@removes_empty_run_dir     # a run folder left empty by an error is removed
def cmd_replay(args) -> int:
    # deferred: casadi (the plan, the replayed runtime and its NMPC builds)
    from ..harness.replay import format_report, map_of_log, replay, scenario_of_log, solver_note, solver_of_log
    from ..plan import resolve
    from ..runtime.app import write_run_files
    log = Path(args.log)
    if not log.exists():
        raise UsageError(f"hil replay {args.log}", "no such bus log")
    found_sc, found_ctrl = scenario_of_log(log)
    name = args.scenario or found_sc
    if not name:
        raise UsageError(f"hil replay {args.log}", "no summary.json beside the log names its scenario: "
                         "give --scenario NAME")
    sc = load_scenario(name)
    controller = args.controller or found_ctrl or sc.controller
    overrides = parse_sets(args.set)
    if not args.interface_map and not args.dbc:      # the map the recorded run spoke, if its summary says
        args.interface_map, args.dbc = map_of_log(log)
    plan = resolve(sc, controller, interface=args.interface_map, dbc=args.dbc, cli_overrides=overrides or None)
    out = out_dir(args, f"replay_{sc.name}_{controller}")
    recorder = None
    spec = rerun_spec(args, "off")
    if spec != "off":
        from ..recorder.session import RecordingOptions, make_recorders   # deferred: rerun-sdk
        recorder, _, rrd = make_recorders(spec, out, sc, plan.plant_vehicle, plan.track, controller,
                                          interface=plan.interface,
                                          options=RecordingOptions(role="runtime", gps_origin_deg=sc.gps_origin_deg))
        if rrd:
            print(f"recording to {rrd}")
    print(f"hil replay: {log} through {controller} on scenario {sc.name}"
          f"{' with ' + ', '.join(f'{k}={v!r}' for k, v in overrides.items()) if overrides else ''}", flush=True)
    try:
        report, node = replay(log, plan, out, recorder=recorder, duration_s=args.duration_s)
    finally:
        if recorder is not None:
            recorder.close()
    write_run_files(node, out, RunEnd())
    (out / "replay.json").write_text(json.dumps(report.to_dict(), indent=2, default=str))
    print(format_report(report, args.check))
    note = solver_note(solver_of_log(log), node.summary().get("solver"))
    if note:
        print(note)
    print(f"files: {out} (bus.log: what the replayed runtime sent; replay.json)")
    if args.check:
        if not report.recorded_runtime_frames:
            return 1
        return 0 if report.identical else 1
    return 0


def register(sub):
    p = sub.add_parser("replay", help="a recorded bus log (.log .asc .blf .trc .mf4 ...) through the runtime; "
                                      "--check compares with the runtime's frames in the log")
    p.add_argument("log", metavar="LOG", help="bus log of any python-can format (hil demo/run write bus.log)")
    p.add_argument("--scenario", default=None,
                   help="scenario of the drive (default: from summary.json beside the log)")
    p.add_argument("--controller", default=None, help="controller to replay (default: the recorded one)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", default=[],
                   help="change a key of the controller file for the replay (repeatable), e.g. --set weight_torque=2")
    p.add_argument("--check", action="store_true",
                   help="compare the replayed requests with the log's; exit 1 on the first difference")
    p.add_argument("--duration-s", type=float, default=None, help="replay only the first seconds")
    p.add_argument("--rerun", default="off", help="off (default) | save | serve | spawn | connect URL | save PATH")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: runs/<time>_replay_...)")
    add_map_arguments(p)
    p.set_defaults(func=cmd_replay)
