"""The `hil` sub-commands beyond `dbc`: demo, sim, run, compare, bench, view."""
from __future__ import annotations

import time
from pathlib import Path

from .canio.bus import add_bus_arguments

CONTROLLER_CHOICES = ("passive", "nmpc", "pre_nmpc", "dt_nmpc")


def _scenario(args):
    from .config.scenario import load_run_file, load_scenario
    run = None
    if getattr(args, "run_file", None):
        run = load_run_file(args.run_file)
    name = args.scenario or (run.scenario if run else "mu_step")
    overrides = {}
    delay = args.delay_ms / 1000.0 if getattr(args, "delay_ms", None) is not None else \
        (run.powertrain_delay_s if run else None)
    if delay is not None:
        overrides["powertrain_delay_s"] = delay
    if getattr(args, "duration_s", None):
        overrides["duration_s"] = args.duration_s
    sc = load_scenario(name, **overrides)
    controller = args.controller or (run.controller if run and run.controller else None) or sc.controller
    return sc, controller, run


def _out_dir(args, name: str) -> Path:
    from .paths import new_run_dir
    if getattr(args, "out", None):
        p = Path(args.out)
        p.mkdir(parents=True, exist_ok=True)
        return p
    return new_run_dir(name)


def _add_scenario_args(p, default_controller=None):
    p.add_argument("scenario", nargs="?", default=None,
                   help="scenario name in configs/scenarios or a YAML path (default: mu_step)")
    p.add_argument("--run-file", help="a run file (configs/runs/*.yaml) picking scenario, controller, bus")
    p.add_argument("--controller", choices=CONTROLLER_CHOICES, default=default_controller,
                   help="controller (default: the scenario's)")
    p.add_argument("--delay-ms", type=float, default=None, help="powertrain pure delay [ms] (overrides the scenario)")
    p.add_argument("--duration-s", type=float, default=None, help="simulated duration [s]")
    p.add_argument("--out", help="run folder (default: runs/<timestamp>_<scenario>)")
    p.add_argument("--bus-log", default="bus.log",
                   help="bus log file name in the run folder; the suffix picks the python-can format "
                        "(.log candump: can.player and cantools decode read it; .asc, .blf, .trc, .csv)")
    p.add_argument("--rerun", default=None,
                   help="off | save [PATH.rrd] | serve | spawn | connect URL (demo default: save, run/sim: off)")
    p.add_argument("--recording-id", default=None,
                   help="Rerun recording id: give `hil run` and `hil sim` the same one to get one recording")


def cmd_demo(args) -> int:
    from .session import run_lockstep
    sc, controller, _ = _scenario(args)
    out = _out_dir(args, f"{sc.name}_{controller}")
    rerun = args.rerun or "save"
    print(f"hil demo: scenario {sc.name} ({sc.description}), controller {controller}, lockstep on a virtual bus")
    res = run_lockstep(sc, controller, out, rerun=rerun, bus_log_name=args.bus_log)
    base = None
    if controller != "passive" and not args.no_baseline:
        base = run_lockstep(sc, "passive", out / "passive_baseline", rerun="off")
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


def _recorder(args, sc, controller, out, role):
    """`--rerun` for the two-process commands (default off); None when off."""
    spec = args.rerun or "off"
    if spec == "off":
        return None
    from .recorder.session import make_recorders
    from .runtime.build import scenario_track, scenario_vehicle
    vehicle = scenario_vehicle(sc)
    rt, truth, rrd = make_recorders(spec, out, sc, vehicle, scenario_track(sc, vehicle), controller, role=role,
                                    recording_id=args.recording_id, realtime=args.realtime)
    if rrd:
        print(f"recording to {rrd}")
    return rt if role == "runtime" else truth


def cmd_run(args) -> int:
    from .runtime.app import main_run
    sc, controller, _ = _scenario(args)
    out = _out_dir(args, f"run_{sc.name}_{controller}")
    main_run(sc, controller, _bus_cfg(args), args, realtime=args.realtime, out_dir=out,
             duration_s=args.duration_s, bus_log_name=args.bus_log,
             recorder=_recorder(args, sc, controller, out, "runtime"))
    return 0


def cmd_sim(args) -> int:
    from sim_ecu.app import main_sim  # `hil sim` composes the simulator (DESIGN §3)
    sc, controller, _ = _scenario(args)
    out = _out_dir(args, f"sim_{sc.name}")
    main_sim(sc, _bus_cfg(args), args, realtime=args.realtime, out_dir=out, duration_s=args.duration_s,
             wait_s=args.wait_s, bus_log_name=args.bus_log,
             recorder=_recorder(args, sc, controller, out, "truth"))
    return 0


def cmd_compare(args) -> int:
    from .compare import run_compare
    run_compare(args.set_file, out=_out_dir(args, Path(args.set_file).stem), quick=args.quick)
    return 0


def cmd_bench(args) -> int:
    from .bench import run_bench
    return run_bench(args.what, args)


def cmd_view(args) -> int:
    from .recorder.view import view_file
    return view_file(args.file)


def _demo(sub):
    p = sub.add_parser("demo", help="closed loop in one process: simulated car + runtime on a virtual bus")
    _add_scenario_args(p)
    p.add_argument("--no-baseline", action="store_true", help="skip the passive comparison run")
    p.set_defaults(func=cmd_demo)


def _run(sub):
    p = sub.add_parser("run", help="the runtime on a CAN bus (vcan0, udp_multicast, hardware)")
    _add_scenario_args(p)
    p.add_argument("--realtime", action="store_true", help="wall-clock ticks (default: lockstep with `hil sim`)")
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


REGISTER = [_demo, _run, _sim, _compare, _bench, _view]
