"""`hil list [KIND]`: scenarios, sets, controllers, vehicles, tracks, runs and interfaces, one line each
(``./configs`` first, then the installed copy)."""
from __future__ import annotations

import re
from pathlib import Path

import can
import yaml

from ..control.factory import CONTROLLER_KINDS
from ..paths import config_roots

LIST_KINDS = ("scenarios", "sets", "controllers", "vehicles", "tracks", "runs", "interfaces")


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
                print(f"  python-can's -i/--interface takes: {', '.join(sorted(can.VALID_INTERFACES))}")
        width = max((len(n) for n, _, _ in entries), default=0)
        for name, desc, path in entries:
            where = "" if path is None or not roots or path.is_relative_to(roots[0]) else f"  ({path.parent})"
            print(f"  {name:<{width}}  {desc}{where}")
    return 0


def register(sub):
    p = sub.add_parser("list", help="scenarios, controllers, vehicles, tracks, sets, runs, interfaces (one line each)")
    p.add_argument("kind", nargs="?", choices=LIST_KINDS, help="what to list (default: everything)")
    p.add_argument("--names", action="store_true", help="names only, one a line (for scripts and completion)")
    p.set_defaults(func=cmd_list)
