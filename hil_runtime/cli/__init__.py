"""`hil`: the command line of hil_runtime.

    hil dbc                  the protocol: messages, IDs, senders, cycle times, signals, bus load
    hil list [KIND]          scenarios, controllers, vehicles, tracks, sets, runs, interfaces
    hil demo                 closed loop in one process (virtual bus, lockstep), summary + files
    hil sim / hil run        the simulated vehicle ECU and the runtime as two processes on any bus
    hil compare SCENARIO     a set of runs and the comparison table + plots
    hil bench nmpc|loop      benchmarks (timing lives here, not in tests)
    hil view FILE.rrd        open a saved recording in the Rerun viewer
    hil a2l                  the A2L file of the XCP-on-CAN slave (--controller, --out)
    hil completion bash      a bash completion script

Bus arguments are python-can's own (--interface/--channel/--bitrate/--fd/--bus-kwargs ...).
Errors are one line (`hil: error: ...`, exit code 2); --debug shows the traceback.
"""
from __future__ import annotations

import argparse
import difflib
import logging
import os
import re
import sys
import traceback
from pathlib import Path

from .. import __version__
from ..canio.bus import BusOpenError
from ..config.loader import ConfigError
from ..paths import ConfigNotFound, announce
# one module per sub-command (binding `list`, `config`, ... here as submodules: no builtin list() below)
from . import (bench, compare, completion, config, dbc, demo, faults, interface, key, list, plot, replay, run, sim,
               sweep, view, xcp)
from .common import UsageError

EXIT_ERROR = 2

# the sub-commands in the order of `hil --help` (and of the README's synopsis); plot adds plot and export,
# xcp adds a2l and cal
COMMANDS = (dbc, list, completion, demo, run, sim, compare, bench, view, interface, key, plot, replay, faults, config,
            sweep, xcp)


class HilParser(argparse.ArgumentParser):
    """argparse with one-line errors and "did you mean" for invalid choices."""

    def error(self, message):
        m = re.search(r"invalid choice: '([^']*)' \(choose from (.*)\)", message)
        if m:
            choices = re.findall(r"'([^']*)'", m.group(2)) or [c.strip() for c in m.group(2).split(",")]
            close = difflib.get_close_matches(m.group(1), choices, n=1, cutoff=0.5)
            if close:
                message += f"; did you mean {close[0]!r}?"
        command = self.prog.removeprefix("hil").strip()          # "demo" for `hil demo`, "" for `hil` itself
        self.exit(EXIT_ERROR, f"hil: error: {command + ': ' if command else ''}{message} (see `{self.prog} --help`)\n")


def build_parser() -> argparse.ArgumentParser:
    ap = HilParser(prog="hil", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--version", action="version", version=f"hil_runtime {__version__}")
    ap.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)")
    ap.add_argument("--debug", action="store_true", help="show the Python traceback of an error")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")
    for command in COMMANDS:
        command.register(sub)
    for p in sub.choices.values():   # `hil run ... --debug` as well as `hil --debug run ...`
        if not any("--debug" in a.option_strings for a in p._actions):
            p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                           help="show the Python traceback of an error")
    return ap


def format_error(exc: BaseException) -> str:
    """One line for ``exc``: our own errors as they are; others with their type and the innermost
    frame of hil_runtime / sim_ecu where they came from."""
    text = "; ".join(line.strip() for line in str(exc).splitlines() if line.strip())
    if len(text) > 600:
        text = text[:597] + "..."
    if isinstance(exc, (ConfigError, UsageError, BusOpenError, ConfigNotFound)):
        return text
    if isinstance(exc, OSError) and exc.filename:
        return f"{exc.filename}: {exc.strerror or text}"
    if isinstance(exc, (ValueError, ConnectionError, TimeoutError)) and text:
        return text
    where = ""
    package = Path(__file__).resolve().parent.parent       # hil_runtime/ (this file is hil_runtime/cli/__init__.py)
    pkg_roots = (str(package), str(package.parent / "sim_ecu"))
    for fs in reversed(traceback.extract_tb(exc.__traceback__)):
        if fs.filename.startswith(pkg_roots):
            where = f" (at {Path(fs.filename).name}:{fs.lineno} in {fs.name})"
            break
    return f"{type(exc).__name__}: {text or repr(exc)}{where}; run with --debug for the traceback"


def main(argv=None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
    if not args.verbose:   # python-can's import-time driver warnings: the bus error says it in one line
        logging.getLogger("can").setLevel(logging.ERROR)
    announce(True)
    if not getattr(args, "func", None):
        ap.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except Exception as exc:   # every error below main: one line, the traceback only with --debug
        if getattr(args, "debug", False) or os.environ.get("HIL_DEBUG"):
            traceback.print_exc()
        print(f"hil: error: {format_error(exc)}", file=sys.stderr)
        return EXIT_ERROR


if __name__ == "__main__":
    raise SystemExit(main())
