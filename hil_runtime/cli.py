"""`hil`: the command line of hil_runtime.

    hil dbc                  the protocol: messages, IDs, senders, cycle times, signals, bus load
    hil demo                 closed loop in one process (virtual bus, lockstep), summary + files
    hil sim / hil run        the simulated vehicle ECU and the runtime as two processes on any bus
    hil compare SCENARIO     a set of runs and the comparison table + plots
    hil bench nmpc|loop      benchmarks (timing lives here, not in tests)
    hil view FILE.rrd        open a saved recording in the Rerun viewer

Bus arguments are python-can's own (--interface/--channel/--bitrate/--bus-kwargs).
"""
from __future__ import annotations

import argparse
import logging
import sys

from . import __version__


def cmd_dbc(args) -> int:
    from .canio.protocol import Protocol, format_report
    protocol = Protocol.load(args.dbc)
    print(format_report(protocol, args.bitrate_bps))
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="hil", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--version", action="version", version=f"hil_runtime {__version__}")
    ap.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("dbc", help="print the protocol and its bus load")
    p.add_argument("--dbc", default=None, help="DBC file (default: the shipped dbc/hil_vehicle.dbc)")
    p.add_argument("--bitrate-bps", type=int, default=500_000, help="nominal bit rate for the load figure")
    p.set_defaults(func=cmd_dbc)

    for register in _extra_commands():
        register(sub)
    return ap


def _extra_commands():
    """Sub-commands that live in their own modules (imported lazily by their handlers)."""
    from . import commands
    return commands.REGISTER


def main(argv=None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING - 10 * min(args.verbose, 2),
                        format="%(levelname)s %(name)s: %(message)s")
    if not getattr(args, "func", None):
        ap.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except (FileNotFoundError, ValueError, ConnectionError) as exc:
        # config errors, bad files and unopenable buses: one clear line, no traceback
        print(f"hil: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
