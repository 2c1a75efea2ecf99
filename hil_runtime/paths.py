"""Where the DBC and configs are, and where runs write their files.

Short names (``mu_step``, ``tell_ev``) resolve under ``configs/<kind>/``, searched in this order:
``./configs`` of the working directory (so edits in a checkout take effect even with an
installed package), the checkout the package was imported from, the copy installed inside the
package. The DBC likewise: ``./dbc``, the checkout's, the installed copy. With
``announce(True)`` (the CLI does this) the first use of each folder is said on stderr.
"""
from __future__ import annotations

import difflib
import os
import sys
import time
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent
DEFAULT_DBC = "hil_vehicle.dbc"          # the protocol's file name under dbc/
_announce = False
_announced: set[Path] = set()


class ConfigNotFound(FileNotFoundError):
    """A config name or path that matches no file; the message lists the valid names."""


def announce(on: bool = True) -> None:
    """Print (once per folder, to stderr) which configs/ or dbc/ copy a name resolved to."""
    global _announce
    _announce = on


def _note(root: Path, what: str) -> None:
    if _announce and root not in _announced:
        _announced.add(root)
        where = ("working directory" if root.parent == Path.cwd().resolve()
                 else "installed package" if root.parent == PACKAGE else "checkout")
        print(f"hil: {what} from {root} ({where})", file=sys.stderr, flush=True)


def _roots(name: str) -> list[Path]:
    """Existing ``name`` folders (configs, dbc) in search order, without duplicates."""
    out: list[Path] = []
    for c in (Path.cwd() / name, PACKAGE.parent / name, PACKAGE / name):
        c = c.resolve()
        if c.is_dir() and c not in out:
            out.append(c)
    return out


def config_roots() -> list[Path]:
    """Every ``configs/`` folder searched, preferred first."""
    return _roots("configs")


def configs_dir() -> Path:
    """The preferred ``configs/`` folder (``./configs`` when present)."""
    roots = config_roots()
    return roots[0] if roots else PACKAGE / "configs"


def dbc_dir() -> Path:
    """The preferred ``dbc/`` folder that holds the protocol (``./dbc`` when present)."""
    for root in _roots("dbc"):
        if (root / DEFAULT_DBC).is_file():
            _note(root, "DBC")
            return root
    return PACKAGE / "dbc"


def config_names(kind: str) -> list[str]:
    """Short names under ``configs/<kind>/`` of every root (sorted, unique)."""
    return sorted({p.stem for root in config_roots() for p in (root / kind).glob("*.yaml")})


def resolve_config(path: str | Path, kind: str) -> Path:
    """A config by path, or by short name under ``configs/<kind>/`` (``mu_step`` -> configs/scenarios/mu_step.yaml)."""
    p = Path(path)
    if p.is_file():
        return p
    fname = p.name if p.suffix else p.name + ".yaml"
    if len(p.parts) <= 1 or "configs" in p.parts:
        for root in config_roots():
            cand = root / kind / fname
            if cand.is_file():
                _note(root, "configs")
                return cand
    raise ConfigNotFound(_not_found(str(path), kind))


def _not_found(name: str, kind: str) -> str:
    names = config_names(kind)
    what = {"runs": "run file", "scenarios": "scenario", "controllers": "controller", "vehicles": "vehicle",
            "tracks": "track", "tables": "table"}.get(kind, kind)
    msg = f"{what} {name!r}: no such file and no configs/{kind}/{Path(name).stem}.yaml"
    close = difflib.get_close_matches(Path(name).stem, names, n=3, cutoff=0.5)
    if close:
        msg += f"; did you mean {' or '.join(repr(c) for c in close)}?"
    if names:
        msg += f" (valid names: {', '.join(names)}; `hil list {kind}`)"
    return msg


def cache_dir() -> Path:
    """Compiled code (solvers, plant): $HIL_CACHE_DIR, else ~/.cache/hil_runtime/codegen (never in git)."""
    d = Path(os.environ.get("HIL_CACHE_DIR") or Path.home() / ".cache" / "hil_runtime" / "codegen")
    d.mkdir(parents=True, exist_ok=True)
    return d


def runs_root() -> Path:
    """Where generated files go: $HIL_RUNS_DIR, else ./runs (never in git)."""
    return Path(os.environ.get("HIL_RUNS_DIR") or Path.cwd() / "runs")


def new_run_dir(name: str, root: str | Path | None = None) -> Path:
    """``runs/<timestamp>_<name>/`` under ``root`` (default: ``runs_root()``)."""
    base = Path(root) if root else runs_root()
    stamp = time.strftime("%Y%m%d-%H%M%S")
    d = base / f"{stamp}_{name}"
    k = 1
    while d.exists():
        k += 1
        d = base / f"{stamp}_{name}_{k}"
    d.mkdir(parents=True)
    return d


def remove_if_empty(d: str | Path) -> bool:
    """Remove run folder ``d`` if it holds nothing but empty files/folders (a failed run); True if removed."""
    d = Path(d)
    if not d.is_dir():
        return False
    items = sorted(d.rglob("*"), key=lambda q: len(q.parts), reverse=True)
    if any(q.is_file() and q.stat().st_size > 0 for q in items):
        return False
    for q in items:
        q.rmdir() if q.is_dir() else q.unlink()
    d.rmdir()
    return True
