"""`hil interface check MAP [DBC]`: an interface map resolved against its DBC and checked for the
controllers; with `--log FILE`, a recorded bus log checked against the map."""
from __future__ import annotations

from pathlib import Path

from ..config.loader import ConfigError
from ..config.vehicle import load_vehicle
from ..control.registry import CONTROLLER_NAMES, NEEDED_INPUTS
from ..interface import logcheck, vehicle_interface
from ..paths import resolve_config
from .common import CONTROLLER_CHOICES, UsageError


def cmd_interface_check(args) -> int:
    """`hil interface check MAP [DBC]`: resolve the map, check it for the controllers, print the table; with
    `--log FILE`: check a recorded bus log against the map (exit 1 when a mapped message in it fails)."""
    from ..plan import checked_interface   # deferred: casadi (the plan builds the vehicle models)
    if args.write_cycles and not args.log:
        raise UsageError("--write-cycles", "needs --log FILE: the cycle times are the log's median periods")
    vehicle = load_vehicle(resolve_config(args.vehicle, "vehicles"))
    if args.log:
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


def register(sub):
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
