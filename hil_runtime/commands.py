"""The `hil` sub-commands beyond `dbc`, `list`, `completion`: demo, sim, run, compare, bench, view.

Every command that makes a run folder removes it again when it fails before writing anything.
"""
from __future__ import annotations

import functools
import math
import time
from dataclasses import replace
from pathlib import Path

from .canio.bus import add_bus_arguments
from .control.registry import CONTROLLER_NAMES as CONTROLLER_CHOICES


class UsageError(ValueError):
    """A command-line value that does not fit; the message starts with the flag."""

    def __init__(self, flag: str, message: str):
        self.flag = flag
        super().__init__(f"{flag}: {message}")


def _scenario(args):
    """(scenario with the command-line overrides, controller, run file); everything is checked
    here, before anything is built or compiled, and errors name the flag or the file and key."""
    from .config.loader import ConfigError
    from .config.scenario import load_run_file, load_scenario
    from .control.factory import check_controller
    run = load_run_file(args.run_file) if getattr(args, "run_file", None) else None
    name = args.scenario or (run.scenario if run else "mu_step")
    sc = load_scenario(name)
    overrides, flags = {}, {}
    delay_ms = getattr(args, "delay_ms", None)
    if delay_ms is not None:
        overrides["powertrain_delay_s"] = delay_ms / 1000.0
        flags["powertrain_delay_s"] = f"--delay-ms {delay_ms:g}"
    elif run is not None and run.powertrain_delay_s is not None:
        overrides["powertrain_delay_s"] = run.powertrain_delay_s
        flags["powertrain_delay_s"] = f"{args.run_file}: powertrain_delay_s"
    duration = getattr(args, "duration_s", None)
    if duration is not None:
        if not (math.isfinite(duration) and duration > 0):
            raise UsageError(f"--duration-s {duration:g}", "expected a positive duration in seconds "
                             f"(scenario {sc.name} runs {sc.duration_s:g} s without it)")
        overrides["duration_s"] = duration
        flags["duration_s"] = f"--duration-s {duration:g}"
    if getattr(args, "perfect_sensors", False):
        overrides["perfect_sensors"] = True
    if getattr(args, "a_priori_map", False):
        overrides["friction"] = replace(sc.friction, known_to_runtime=True)
    if run is not None and (run.safety or run.faults):    # a run file adds its own safety keys and faults
        from .faults.inject import parse_faults
        parse_faults(list(run.faults), str(args.run_file))   # errors name the run file
        overrides["safety"] = {**sc.safety, **run.safety}
        overrides["faults"] = [*sc.faults, *run.faults]
    if overrides:
        sc = replace(sc, **overrides)
        problem = sc.validate()
        if problem:
            key, message = problem
            if key in flags:
                raise UsageError(flags[key], f"out of range: {key} {message}")
            raise ConfigError(sc.source, key, message)
    if args.controller:
        controller, where = args.controller, None
    elif run is not None and run.controller:
        controller, where = run.controller, (str(args.run_file), "controller")
    else:
        controller, where = sc.controller, (sc.source, "controller")
    try:
        check_controller(controller, sc.kind, sc.controller_overrides, source=sc.source)
    except ConfigError as exc:
        if exc.path != "controller":
            raise
        msg = exc.message
        if where is None:
            raise UsageError(f"--controller {controller}", f"{msg} (scenario {sc.name})") from None
        raise ConfigError(where[0], where[1], f"{msg} (scenario {sc.name})") from None
    return sc, controller, run


def _out_dir(args, name: str) -> Path:
    from .paths import new_run_dir
    if getattr(args, "out", None):
        p = Path(args.out)
        if not p.exists():
            p.mkdir(parents=True)
            _created(args).append(p)
        return p
    p = new_run_dir(name)
    _created(args).append(p)
    return p


def _created(args) -> list:
    if not hasattr(args, "_created_dirs"):
        args._created_dirs = []
    return args._created_dirs


def removes_empty_run_dir(fn):
    """Decorator for command handlers: a run folder the command made and left empty is removed on failure."""
    @functools.wraps(fn)
    def wrapper(args):
        try:
            return fn(args)
        except BaseException:
            from .paths import remove_if_empty
            for d in _created(args):
                remove_if_empty(d)
            raise
    return wrapper


def _add_scenario_args(p, default_controller=None):
    p.add_argument("scenario", nargs="?", default=None,
                   help="scenario name in configs/scenarios or a YAML path (default: mu_step)")
    p.add_argument("--run-file", help="a run file (configs/runs/*.yaml) picking scenario, controller, bus")
    p.add_argument("--controller", choices=CONTROLLER_CHOICES, default=default_controller,
                   help="controller (default: the scenario's): passive (any scenario), nmpc and pre_nmpc "
                        "(traction scenarios), dt_nmpc (braking scenarios)")
    p.add_argument("--delay-ms", type=float, default=None, help="powertrain pure delay [ms] (overrides the scenario)")
    p.add_argument("--duration-s", type=float, default=None, help="simulated duration [s]")
    p.add_argument("--perfect-sensors", action="store_true",
                   help="no sensor errors beyond the scenario's own sensors: entries (docs/sensors.md)")
    p.add_argument("--a-priori-map", action="store_true",
                   help="program the road's friction map into the runtime (default: only V2X patches from the bus)")
    p.add_argument("--out", help="run folder (default: runs/<timestamp>_<scenario>)")
    p.add_argument("--bus-log", default="bus.log",
                   help="bus log file name in the run folder; the suffix picks the python-can format "
                        "(.log candump: can.player and cantools decode read it; .asc, .blf, .trc, .csv, .mf4)")
    p.add_argument("--rerun", default=None,
                   help="off | save [PATH.rrd] | serve | spawn | connect URL (demo default: save, run/sim: off); "
                        "serve also saves recording.rrd in the run folder unless --no-save")
    p.add_argument("--no-save", action="store_true", help="with --rerun serve: do not also save the recording")
    p.add_argument("--recording-id", default=None,
                   help="Rerun recording id: give `hil run` and `hil sim` the same one to get one recording")
    add_map_arguments(p)


def add_map_arguments(p):
    """--map/--dbc: the interface map both nodes speak (python-can's -i/--interface names the bus)."""
    p.add_argument("--map", dest="interface_map", default=None, metavar="MAP",
                   help="interface map binding the runtime's inputs and outputs to DBC signals: a name under "
                        "configs/interfaces/ or a YAML path (default: hil_vehicle, the project's own DBC)")
    p.add_argument("--dbc", default=None, metavar="FILE", help="the DBC for the map (default: the map's dbc: key)")


def interface_choice(args, run=None) -> tuple[str | None, str | None]:
    """(map, DBC) from the command line, else the run file, else the defaults (None)."""
    m = getattr(args, "interface_map", None) or (run.interface_map if run is not None else None)
    d = getattr(args, "dbc", None) or (run.dbc if run is not None else None)
    return m, d


def run_plan(args):
    """(the run's plan, its run file): the scenario with the run file's and the command line's overrides,
    resolved once (every section typed and checked, errors naming the flag or the file and key) before
    anything is built or compiled."""
    from .plan import resolve
    sc, controller, run = _scenario(args)
    imap, dbc = interface_choice(args, run)
    return resolve(sc, controller, interface=imap, dbc=dbc), run


@removes_empty_run_dir
def cmd_demo(args) -> int:
    from .plan import RunOptions, resolve
    from .session import run_lockstep
    plan, run = run_plan(args)
    sc, controller = plan.scenario, plan.controller
    imap, dbc = interface_choice(args, run)
    out = _out_dir(args, f"{sc.name}_{controller}")
    print(f"hil demo: scenario {sc.name} ({sc.description}), controller {controller}, lockstep on a virtual bus"
          + (f", interface map {plan.interface.source}" if imap or dbc else ""))
    res = run_lockstep(plan, out, RunOptions(rerun=_rerun_spec(args, "save"), bus_log_name=args.bus_log,
                                             cal_file=args.cal))
    _save_cal(args, controller, res.summary["runtime"])
    base = None
    if res.summary["exit_code"]:                 # Ctrl-C / SIGTERM / an error: the files are written
        from .report import print_summary
        print_summary(res, None)
        print(f"run ended: {res.summary['exit_reason']}")
        return res.summary["exit_code"]
    if controller != "passive" and not args.no_baseline:
        base = run_lockstep(resolve(sc, "passive", interface=imap, dbc=dbc), out / "passive_baseline")
    from .report import print_summary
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


def _bus_cfg(args):
    from .config.scenario import load_run_file
    if getattr(args, "run_file", None):
        return load_run_file(args.run_file).bus
    return None


def _save_cal(args, controller: str, runtime_summary: dict) -> None:
    """--save-cal: the calibration values the run ended with, as a file --cal loads."""
    if not getattr(args, "save_cal", None):
        return
    from .runtime.calibration import calibration_groups, write_cal_file
    from .xcp.image import calibration_entries
    values = runtime_summary.get("calibration", {}).get("values", {})
    path = write_cal_file(args.save_cal, values, calibration_entries(calibration_groups(controller)))
    print(f"calibration saved: {path} ({len(values)} values)")


def _add_cal_args(p, xcp: bool = False) -> None:
    p.add_argument("--cal", type=Path, default=None, metavar="FILE",
                   help="calibration file (YAML name: value, `hil a2l` names) applied at the first tick")
    p.add_argument("--save-cal", type=Path, default=None, metavar="FILE",
                   help="write the calibration values the run ended with (loads with --cal)")
    if xcp:
        p.add_argument("--xcp", action="store_true",
                       help="serve XCP on CAN for live calibration and DAQ (CAN IDs: the map's xcp: section)")


def _rerun_spec(args, default: str) -> str:
    """The --rerun sink spec (RerunSink.parse), with --no-save applied to serve."""
    spec = args.rerun or default
    if getattr(args, "no_save", False) and spec.strip().lower().startswith("serve"):
        spec += " nosave"
    return spec


def _recorder(args, plan, out, role):
    """`--rerun` for the two-process commands (default off); None when off."""
    spec = _rerun_spec(args, "off")
    if spec == "off":
        return None
    from .recorder.session import make_recorders
    sc = plan.scenario
    rt, truth, rrd = make_recorders(spec, out, sc, plan.plant_vehicle, plan.track, plan.controller, role=role,
                                    recording_id=args.recording_id, realtime=args.realtime,
                                    gps_origin_deg=sc.gps_origin_deg)
    if rrd:
        print(f"recording to {rrd}")
    return rt if role == "runtime" else truth


@removes_empty_run_dir
def cmd_run(args) -> int:
    from .nodeio import ProcessOptions
    from .plan import RunOptions
    from .runtime.app import main_run
    plan, _ = run_plan(args)
    out = _out_dir(args, f"run_{plan.scenario.name}_{plan.controller}")
    options = RunOptions(bus_log_name=args.bus_log, cal_file=args.cal,
                         xcp=replace(plan.interface.xcp, enabled=True) if args.xcp else None)
    process = ProcessOptions(realtime=args.realtime, wait_s=args.wait_s, rt_priority=args.rt_priority,
                             rt_cpus=tuple(args.rt_cpus) if args.rt_cpus else None, rt_no_gc=args.rt_no_gc)
    summary = main_run(plan, _bus_cfg(args), args, out, options, process, _recorder(args, plan, out, "runtime"))
    _save_cal(args, plan.controller, summary)
    return summary["exit_code"]


@removes_empty_run_dir
def cmd_sim(args) -> int:
    from sim_ecu.app import main_sim  # `hil sim` composes the simulator (DESIGN §3)

    from .nodeio import ProcessOptions
    from .plan import RunOptions
    plan, _ = run_plan(args)
    out = _out_dir(args, f"sim_{plan.scenario.name}")
    summary = main_sim(plan.sim, _bus_cfg(args), args, out, RunOptions(bus_log_name=args.bus_log),
                       ProcessOptions(realtime=args.realtime, wait_s=args.wait_s), _recorder(args, plan, out, "truth"))
    return summary["exit_code"]


@removes_empty_run_dir
def cmd_compare(args) -> int:
    from .compare import run_compare
    run_compare(args.set_file, out=_out_dir(args, Path(args.set_file).stem), quick=args.quick)
    return 0


def cmd_bench(args) -> int:
    from .benchmarks import run_bench
    return run_bench(args.what, args)


def cmd_interface_check(args) -> int:
    """`hil interface check MAP [DBC]`: resolve the map, check it for the controllers, print the table; with
    `--log FILE`: check a recorded bus log against the map (exit 1 when a mapped message in it fails)."""
    from .config.loader import ConfigError
    from .config.vehicle import load_vehicle
    from .control.registry import CONTROLLER_NAMES, NEEDED_INPUTS
    from .interface import vehicle_interface
    from .paths import resolve_config
    from .plan import checked_interface
    if args.write_cycles and not args.log:
        raise UsageError("--write-cycles", "needs --log FILE: the cycle times are the log's median periods")
    vehicle = load_vehicle(resolve_config(args.vehicle, "vehicles"))
    if args.log:
        from .interface import logcheck
        imap = args.map
        if args.write_cycles:
            out = Path(args.write_cycles)
            print("\n".join(logcheck.write_cycles(resolve_config(args.map, "interfaces"), args.dbc_file, args.log,
                                                   out)))
            imap = out
        iface = vehicle_interface(imap, args.dbc_file, vehicle)
        key, key_source = logcheck.log_key(iface, args.log)
        report = logcheck.check_log(iface, logcheck.iter_log(args.log), key)
        print(logcheck.format_report(report, args.log, key_source))
        return 0 if report.passed else 1
    iface = vehicle_interface(args.map, args.dbc_file, vehicle)
    names = [args.controller] if args.controller else list(CONTROLLER_NAMES)
    served = {}
    for name in names:
        try:
            checked_interface(iface, vehicle, name)
            served[name] = "ok"
        except ConfigError as exc:
            if args.controller:
                raise
            served[name] = f"not served: {exc.message}"
    print(iface.format())
    print(f"vehicle {vehicle.name}: wheel radius {vehicle.wheel.radius_m:g} m")
    for name, text in served.items():
        print(f"controller {name}: {text} (needs {', '.join(NEEDED_INPUTS[name])})")
    if not any(t == "ok" for t in served.values()):
        raise ConfigError(iface.source, "inputs", "the map serves none of the controllers")
    return 0


def _interface(sub):
    p = sub.add_parser("interface", help="interface maps: `hil interface check MAP [DBC]` prints the resolved table, "
                                           "`--log FILE` checks a bus log against it")
    s = p.add_subparsers(dest="interface_command", metavar="ACTION", required=True)
    c = s.add_parser("check", help="resolve MAP against DBC, check units, ranges and the controllers' inputs")
    c.add_argument("map", metavar="MAP", help="a name under configs/interfaces/ or a YAML path")
    c.add_argument("dbc_file", nargs="?", default=None, metavar="DBC", help="the DBC (default: the map's dbc: key)")
    c.add_argument("--controller", choices=CONTROLLER_CHOICES, default=None,
                   help="check for this controller only (an unmet input is then an error)")
    c.add_argument("--vehicle", default="tell_ev", help="vehicle file for the wheel radius and actuator ranges")
    c.add_argument("--log", default=None, metavar="FILE",
                   help="check a recorded bus log (any python-can format) against the map: checksums, counters, "
                        "lengths, ranges, no-value conventions, cycle times; exit 1 when a mapped message fails")
    c.add_argument("--write-cycles", default=None, metavar="OUT.yaml",
                   help="with --log: write a copy of the map with cycle_s from the log's median periods (1 ms) for "
                        "cyclic messages with no cycle time in the DBC or the map, then check against it "
                        "(a YAML dump: the map's comments are lost)")
    c.set_defaults(func=cmd_interface_check)


def cmd_key_new(args) -> int:
    """`hil key new FILE`: a random 128-bit V2X SecOC key as hex, readable by the owner only."""
    import os

    from .canio.secoc import KEY_FILE_ENV, throwaway_key
    path = Path(args.file)
    if path.exists() and not args.force:
        raise UsageError("FILE", f"{path} exists (--force replaces it; both nodes must then get the new key)")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(throwaway_key().hex() + "\n")
    os.chmod(path, 0o600)
    print(f"wrote a 128-bit V2X key to {path} (mode 0600); give it to both `hil sim` and `hil run`:\n"
          f"  export {KEY_FILE_ENV}={path.resolve()}")
    return 0


def _key(sub):
    p = sub.add_parser("key", help="the V2X SecOC key two processes share: `hil key new FILE`")
    s = p.add_subparsers(dest="key_command", metavar="ACTION", required=True)
    c = s.add_parser("new", help="write a random 128-bit key (hex, mode 0600) for $HIL_V2X_KEY_FILE")
    c.add_argument("file", metavar="FILE", help="where to write it, e.g. ~/.config/hil/v2x.key")
    c.add_argument("--force", action="store_true", help="replace an existing file")
    c.set_defaults(func=cmd_key_new)


def cmd_view(args) -> int:
    from .recorder.view import view_file
    return view_file(args.file)


def _demo(sub):
    p = sub.add_parser("demo", help="closed loop in one process: simulated car + runtime on a virtual bus")
    _add_scenario_args(p)
    p.add_argument("--no-baseline", action="store_true", help="skip the passive comparison run")
    _add_cal_args(p)
    p.set_defaults(func=cmd_demo)


def _run(sub):
    p = sub.add_parser("run", help="the runtime on a CAN bus (vcan0, udp_multicast, hardware)")
    _add_scenario_args(p)
    p.add_argument("--realtime", action="store_true", help="wall-clock ticks (default: lockstep with `hil sim`)")
    p.add_argument("--wait-s", type=float, default=60.0, help="lockstep: wait this long for `hil sim` [s]")
    p.add_argument("--rt-priority", type=int, default=None, metavar="1-99",
                   help="real time: SCHED_FIFO priority where the OS permits (reported)")
    p.add_argument("--rt-cpus", type=lambda s: [int(c) for c in s.split(",")], default=None, metavar="CPU[,CPU]",
                   help="real time: pin the loop to these CPUs (reported)")
    p.add_argument("--rt-no-gc", action="store_true", help="real time: no automatic garbage collection during the run")
    _add_cal_args(p, xcp=True)
    add_bus_arguments(p)
    p.set_defaults(func=cmd_run)


def _sim(sub):
    p = sub.add_parser("sim", help="the simulated vehicle ECU on a CAN bus")
    _add_scenario_args(p)
    p.add_argument("--realtime", action="store_true", help="wall-clock ticks (default: lockstep with `hil run`)")
    p.add_argument("--wait-s", type=float, default=60.0, help="lockstep: wait this long for `hil run`")
    add_bus_arguments(p)
    p.set_defaults(func=cmd_sim)


def _compare(sub):
    p = sub.add_parser("compare", help="run a scenario set and print the comparison table + plots")
    p.add_argument("set_file", help="e.g. configs/scenarios/mu_step_delay_sweep.yaml")
    p.add_argument("--quick", action="store_true", help="the reduced set (CI-sized)")
    p.add_argument("--out", help="output folder")
    p.set_defaults(func=cmd_compare)


def _bench(sub):
    p = sub.add_parser("bench", help="benchmarks: nmpc (time per control step), loop (real-time factor)")
    p.add_argument("what", choices=("nmpc", "loop", "codec", "recorder"))
    p.add_argument("--steps", type=int, default=1000)
    p.set_defaults(func=cmd_bench)


def _view(sub):
    p = sub.add_parser("view", help="open a saved .rrd recording in the Rerun viewer")
    p.add_argument("file")
    p.set_defaults(func=cmd_view)


REGISTER = [_demo, _run, _sim, _compare, _bench, _view, _interface, _key]
REGISTER += __import__("hil_runtime.commands_plot", fromlist=["REGISTER"]).REGISTER   # hil plot, hil export
REGISTER += __import__("hil_runtime.commands_replay", fromlist=["REGISTER"]).REGISTER  # hil replay
REGISTER += [__import__("hil_runtime.faults.matrix", fromlist=["register"]).register]   # hil faults
REGISTER += [__import__("hil_runtime.control.show", fromlist=["register"]).register]   # hil config show
REGISTER += __import__("hil_runtime.commands_sweep", fromlist=["REGISTER"]).REGISTER  # hil sweep
