"""Where the shipped DBC and configs are, and where runs write their files."""
from __future__ import annotations

import os
import time
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent


def _first(*cands: Path) -> Path:
    for c in cands:
        if c.exists():
            return c
    return cands[0]


def configs_dir() -> Path:
    """``configs/`` of the checkout (editable install) or the copy installed in the package."""
    return _first(PACKAGE.parent / "configs", PACKAGE / "configs")


def dbc_dir() -> Path:
    return _first(PACKAGE.parent / "dbc", PACKAGE / "dbc")


def resolve_config(path: str | Path, kind: str) -> Path:
    """A config by path, or by short name under ``configs/<kind>/`` (``mu_step`` -> configs/scenarios/mu_step.yaml)."""
    p = Path(path)
    if p.exists():
        return p
    cand = configs_dir() / kind / (p.name if p.suffix else p.name + ".yaml")
    if cand.exists():
        return cand
    raise FileNotFoundError(f"{path}: no such file, and no {cand}")


def cache_dir() -> Path:
    """Compiled solver code and other caches (never inside the git tree)."""
    d = Path(os.environ.get("HIL_CACHE_DIR") or Path.home() / ".cache" / "hil_runtime")
    d.mkdir(parents=True, exist_ok=True)
    return d


def new_run_dir(name: str, root: str | Path | None = None) -> Path:
    """``runs/<timestamp>_<name>/`` under ``root`` (default: $HIL_RUNS_DIR or ./runs)."""
    base = Path(root or os.environ.get("HIL_RUNS_DIR") or Path.cwd() / "runs")
    stamp = time.strftime("%Y%m%d-%H%M%S")
    d = base / f"{stamp}_{name}"
    k = 1
    while d.exists():
        k += 1
        d = base / f"{stamp}_{name}_{k}"
    d.mkdir(parents=True)
    return d
