"""`hil config show CONTROLLER [--scenario S] [--set KEY=VALUE]`: the resolved controller config, one line
per key with the source of its value (the resolution itself: ``hil_runtime.control.show``)."""
from __future__ import annotations

from ..config.controllers import CONTROLLER_NAMES
from ..control.show import parse_sets, show_lines


def cmd_config_show(args) -> int:
    if args.controller == "passive":
        print("passive: no config (the driver's request passes through)")
        return 0
    print("\n".join(show_lines(args.controller, args.scenario, parse_sets(args.set))))
    return 0


def register(sub):
    p = sub.add_parser("config", help="controller configs: `hil config show CONTROLLER` (values and their sources)")
    what = p.add_subparsers(dest="config_command", required=True)
    s = what.add_parser("show", help="the resolved config of a controller, each value with where it came from")
    s.add_argument("controller", choices=CONTROLLER_NAMES)
    s.add_argument("--scenario", help="resolve as for this scenario (its vehicle, delay, controller_overrides)")
    s.add_argument("--set", action="append", metavar="KEY=VALUE", help="command-line override (YAML value); repeatable")
    s.set_defaults(func=cmd_config_show)
