"""What the `hil` sub-commands share: the scenario and run-plan arguments, the run folder, the
calibration and Rerun options, and the one-line usage error.

Every command that makes a run folder removes it again when it fails before writing anything
(``removes_empty_run_dir``).
"""
from __future__ import annotations

import functools
import math
from dataclasses import replace
from pathlib import Path

from ..config.loader import ConfigError
from ..config.scenario import load_run_file, load_scenario
from ..control.factory import check_controller
from ..control.registry import CONTROLLER_NAMES as CONTROLLER_CHOICES
from ..faults.inject import parse_faults
from ..paths import new_run_dir, remove_if_empty
from ..runtime.calibration import calibration_groups, write_cal_file
from ..xcp.image import calibration_entries


class UsageError(ValueError):
    """A command-line value that does not fit; the message starts with the flag."""

    def __init__(self, flag: str, message: str):
        self.flag = flag
        super().__init__(f"{flag}: {message}")


def scenario_from_args(args):
    """(scenario with the command-line overrides, controller, run file); everything is checked
    here, before anything is built or compiled, and errors name the flag or the file and key."""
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


def interface_choice(args, run=None) -> tuple[str | None, str | None]:
    """(map, DBC) from the command line, else the run file, else the defaults (None)."""
    m = getattr(args, "interface_map", None) or (run.interface_map if run is not None else None)
    d = getattr(args, "dbc", None) or (run.dbc if run is not None else None)
    return m, d


def run_plan(args):
    """(the run's plan, its run file): the scenario with the run file's and the command line's overrides,
    resolved once (every section typed and checked, errors naming the flag or the file and key) before
    anything is built or compiled."""
    from ..plan import resolve   # deferred: the plan builds the casadi vehicle models
    sc, controller, run = scenario_from_args(args)
    imap, dbc = interface_choice(args, run)
    return resolve(sc, controller, interface=imap, dbc=dbc), run


def bus_config(args):
    """The run file's bus: section (None without --run-file: python-can's own arguments and config)."""
    if getattr(args, "run_file", None):
        return load_run_file(args.run_file).bus
    return None


def out_dir(args, name: str) -> Path:
    """--out, else a new runs/<timestamp>_<name>; a folder made here is noted for ``removes_empty_run_dir``."""
    if getattr(args, "out", None):
        p = Path(args.out)
        if not p.exists():
            p.mkdir(parents=True)
            created_dirs(args).append(p)
        return p
    p = new_run_dir(name)
    created_dirs(args).append(p)
    return p


def created_dirs(args) -> list:
    """The run folders this command made (kept on ``args``)."""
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
            for d in created_dirs(args):
                remove_if_empty(d)
            raise
    return wrapper


def add_scenario_args(p, default_controller=None):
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


def add_cal_args(p, xcp: bool = False) -> None:
    p.add_argument("--cal", type=Path, default=None, metavar="FILE",
                   help="calibration file (YAML name: value, `hil a2l` names) applied at the first tick")
    p.add_argument("--save-cal", type=Path, default=None, metavar="FILE",
                   help="write the calibration values the run ended with (loads with --cal)")
    if xcp:
        p.add_argument("--xcp", action="store_true",
                       help="serve XCP on CAN for live calibration and DAQ (CAN IDs: the map's xcp: section); "
                            "writes and DAQ need the seed & key of $HIL_XCP_KEY_FILE")
        p.add_argument("--xcp-unprotected", action="store_true",
                       help="with --xcp: no seed & key (anyone on the bus may write values and start DAQ)")


def save_cal(args, controller: str, runtime_summary: dict) -> None:
    """--save-cal: the calibration values the run ended with, as a file --cal loads."""
    if not getattr(args, "save_cal", None):
        return
    values = runtime_summary.get("calibration", {}).get("values", {})
    path = write_cal_file(args.save_cal, values, calibration_entries(calibration_groups(controller)))
    print(f"calibration saved: {path} ({len(values)} values)")


def rerun_spec(args, default: str) -> str:
    """The --rerun sink spec (RerunSink.parse), with --no-save applied to serve."""
    spec = args.rerun or default
    if getattr(args, "no_save", False) and spec.strip().lower().startswith("serve"):
        spec += " nosave"
    return spec


def recorder_for(args, plan, out, role):
    """`--rerun` for the two-process commands (default off); None when off."""
    spec = rerun_spec(args, "off")
    if spec == "off":
        return None
    from ..recorder.session import RecordingOptions, make_recorders   # deferred: rerun-sdk
    sc = plan.scenario
    opts = RecordingOptions(role=role, recording_id=args.recording_id, realtime=args.realtime,
                            gps_origin_deg=sc.gps_origin_deg)
    rt, truth, rrd = make_recorders(spec, out, sc, plan.plant_vehicle, plan.track, plan.controller,
                                    interface=plan.interface, options=opts)
    if rrd:
        print(f"recording to {rrd}")
    return rt if role == "runtime" else truth


__all__ = ["CONTROLLER_CHOICES", "UsageError", "scenario_from_args", "interface_choice", "run_plan", "bus_config",
           "out_dir", "created_dirs", "removes_empty_run_dir", "add_scenario_args", "add_map_arguments",
           "add_cal_args", "save_cal", "rerun_spec", "recorder_for"]
