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

from . import __version__

EXIT_ERROR = 2
LIST_KINDS = ("scenarios", "sets", "controllers", "vehicles", "tracks", "runs", "interfaces")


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


def cmd_dbc(args) -> int:
    from .canio.protocol import Protocol, format_report
    protocol = Protocol.load(args.dbc)
    if protocol.messages and not any(m.cycle_time_s for m in protocol.messages):
        raise ValueError(f"{protocol.path}: no message has a cycle time (GenMsgCycleTime, BA_DEF_/BA_ near the "
                         "end of the file); is the DBC complete?")
    print(format_report(protocol, args.bitrate_bps))
    return 0


def _description(path: Path, data: dict) -> str:
    """The YAML's ``description:``, else its first comment line."""
    desc = data.get("description") if isinstance(data, dict) else None
    if not desc:   # the first sentence of the leading comment block
        block = []
        for line in path.read_text().splitlines():
            if not line.strip().startswith("#"):
                break
            block.append(line.strip().lstrip("#").strip())
        desc = re.split(r"(?<=[a-z0-9)\]]\.)\s+(?=[A-Z])", " ".join(block), maxsplit=1)[0]
    desc = " ".join(str(desc or "").split())
    return desc if len(desc) <= 110 else desc[:107] + "..."


def list_entries(kind: str) -> list[tuple[str, str, Path | None]]:
    """(name, one-line description, file) of every config of ``kind`` (``./configs`` first)."""
    import yaml

    from .control.factory import CONTROLLER_KINDS
    from .paths import config_roots
    folder = "scenarios" if kind == "sets" else kind
    seen: dict[str, tuple[str, str, Path | None]] = {}
    if kind == "controllers":
        seen["passive"] = ("passive", "[traction, braking] the driver's request passes through (no config file)", None)
    for root in config_roots():
        for p in sorted((root / folder).glob("*.yaml")):
            if p.stem in seen:
                continue          # shadowed by the preferred copy
            try:
                data = yaml.safe_load(p.read_text()) or {}
            except yaml.YAMLError:
                data = {}
            is_set = isinstance(data, dict) and ("runs" in data or "full" in data) and "vehicle" not in data
            if folder == "scenarios" and is_set != (kind == "sets"):
                continue
            desc = _description(p, data)
            if kind == "scenarios":
                desc = f"[{data.get('kind', 'traction')}, {data.get('controller', 'passive')}] {desc}"
            elif kind == "controllers" and p.stem in CONTROLLER_KINDS:
                desc = f"[{', '.join(CONTROLLER_KINDS[p.stem])}] {desc}"
            seen[p.stem] = (p.stem, desc, p)
    return sorted(seen.values())


def cmd_list(args) -> int:
    from .paths import config_roots
    kinds = [args.kind] if args.kind else list(LIST_KINDS)
    roots = config_roots()
    if not args.names:
        print("configs: " + (", ".join(str(r) for r in roots) or "none found") + " (first one wins)")
    for kind in kinds:
        entries = list_entries(kind)
        if args.names:
            print("\n".join(name for name, _, _ in entries))
            continue
        print(f"{kind}:")
        if not entries:
            print(f"  (none found in configs/{'scenarios' if kind == 'sets' else kind}/)")
            if kind == "interfaces":
                import can
                print(f"  python-can's -i/--interface takes: {', '.join(sorted(can.VALID_INTERFACES))}")
        width = max((len(n) for n, _, _ in entries), default=0)
        for name, desc, path in entries:
            where = "" if path is None or not roots or path.is_relative_to(roots[0]) else f"  ({path.parent})"
            print(f"  {name:<{width}}  {desc}{where}")
    return 0


def _subcommands(ap: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for a in ap._actions:
        if isinstance(a, argparse._SubParsersAction):
            return dict(a.choices)
    return {}


def bash_completion(ap: argparse.ArgumentParser) -> str:
    """A bash completion script for ``ap`` (options, choices; scenario and set names from `hil list`)."""
    def words(p):
        return " ".join(s for a in p._actions for s in a.option_strings)

    def value_cases(p):
        out = []
        for a in p._actions:
            if a.option_strings and a.nargs != 0:
                w = f'compgen -W "{" ".join(map(str, a.choices))}"' if a.choices else "compgen -f"
                out.append(f'      {"|".join(a.option_strings)}) COMPREPLY=($({w} -- "$cur")); return;;')
        return out

    def positional(p):
        pos = [a for a in p._actions if not a.option_strings and not isinstance(a, argparse._SubParsersAction)]
        if not pos:
            return '""'
        a = pos[0]
        if a.choices:
            return f'"{" ".join(map(str, a.choices))}"'
        kind = {"scenario": "scenarios", "set_file": "sets"}.get(a.dest)
        return f'"$(hil list {kind} --names 2>/dev/null)"' if kind else '""'

    subs = _subcommands(ap)
    lines = ["# bash completion for hil (generated by `hil completion bash`)",
             "# use: source <(hil completion bash)   or save it to ~/.local/share/bash-completion/completions/hil",
             "_hil() {", '  local cur="${COMP_WORDS[COMP_CWORD]}" prev="${COMP_WORDS[COMP_CWORD-1]}" cmd="" w',
             '  for w in "${COMP_WORDS[@]:1:COMP_CWORD-1}"; do [[ $w != -* ]] && { cmd=$w; break; }; done',
             '  case "$cmd" in',
             f'    "") COMPREPLY=($(compgen -W "{" ".join(subs)} {words(ap)}" -- "$cur"));;']
    for name, p in subs.items():
        lines += [f"    {name})", '      case "$prev" in', *value_cases(p), "      esac",
                  f'      if [[ $cur == -* ]]; then COMPREPLY=($(compgen -W "{words(p)}" -- "$cur"))',
                  f'      else COMPREPLY=($(compgen -W {positional(p)} -- "$cur") $(compgen -f -- "$cur")); fi;;']
    lines += ["  esac", "}", "complete -o filenames -F _hil hil", ""]
    return "\n".join(lines)


def cmd_completion(args) -> int:
    print(bash_completion(build_parser()), end="")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = HilParser(prog="hil", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--version", action="version", version=f"hil_runtime {__version__}")
    ap.add_argument("-v", "--verbose", action="count", default=0, help="more log output (-vv for debug)")
    ap.add_argument("--debug", action="store_true", help="show the Python traceback of an error")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("dbc", help="print the protocol and its bus load")
    p.add_argument("--dbc", default=None, help="DBC file (default: ./dbc/hil_vehicle.dbc, else the shipped one)")
    p.add_argument("--bitrate-bps", type=int, default=500_000, help="nominal bit rate for the load figure")
    p.set_defaults(func=cmd_dbc)

    p = sub.add_parser("list", help="scenarios, controllers, vehicles, tracks, sets, runs, interfaces (one line each)")
    p.add_argument("kind", nargs="?", choices=LIST_KINDS, help="what to list (default: everything)")
    p.add_argument("--names", action="store_true", help="names only, one a line (for scripts and completion)")
    p.set_defaults(func=cmd_list)

    p = sub.add_parser("completion", help="print a shell completion script: source <(hil completion bash)")
    p.add_argument("shell", choices=("bash",), help="bash (zsh: autoload bashcompinit && bashcompinit first)")
    p.set_defaults(func=cmd_completion)

    for register in _extra_commands():
        register(sub)
    for p in sub.choices.values():   # `hil run ... --debug` as well as `hil --debug run ...`
        if not any("--debug" in a.option_strings for a in p._actions):
            p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                           help="show the Python traceback of an error")
    return ap


def _extra_commands():
    """Sub-commands that live in their own modules (imported lazily by their handlers)."""
    from . import commands, commands_xcp
    return commands.REGISTER + commands_xcp.REGISTER


def format_error(exc: BaseException) -> str:
    """One line for ``exc``: our own errors as they are; others with their type and the innermost
    frame of hil_runtime / sim_ecu where they came from."""
    from .canio.bus import BusOpenError
    from .commands import UsageError
    from .config.loader import ConfigError
    from .paths import ConfigNotFound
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
    pkg_roots = (str(Path(__file__).resolve().parent), str(Path(__file__).resolve().parent.parent / "sim_ecu"))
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
    from .paths import announce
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
