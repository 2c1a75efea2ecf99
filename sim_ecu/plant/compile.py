"""Optional C compilation of casadi Functions, cached on disk, with the SX virtual machine as fallback.

``compiled(f)`` generates C for ``f``, builds it with gcc (-O2, no fast-math, so results equal the
virtual machine's IEEE arithmetic) into ``$HIL_CASADI_CACHE`` (default ``~/.cache/hil_runtime/casadi``,
or the temp dir if home is not writable), keyed by a hash of the source, and loads it with
``casadi.external``. A later process with the same model loads the library without compiling.
Any failure (no gcc, read-only disk) returns ``f`` unchanged.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca


def cache_dir() -> Path:
    env = os.environ.get("HIL_CASADI_CACHE")
    if env:
        return Path(env)
    home = Path.home() / ".cache" / "hil_runtime" / "casadi"
    try:
        home.mkdir(parents=True, exist_ok=True)
        if os.access(home, os.W_OK):
            return home
    except OSError:
        pass
    return Path(tempfile.gettempdir()) / "hil_runtime_casadi"


def compiler_available() -> bool:
    return shutil.which("gcc") is not None


def compiled(f: ca.Function) -> ca.Function:
    """``f`` as a compiled external Function, or ``f`` itself if compiling is not possible."""
    if not compiler_available():
        return f
    try:
        name = f.name()
        cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        cg.add(f)
        src = cg.dump()
        key = hashlib.sha256(src.encode()).hexdigest()[:16]
        d = cache_dir()
        d.mkdir(parents=True, exist_ok=True)
        so = d / f"{name}_{key}.so"
        if not so.exists():
            with tempfile.TemporaryDirectory(dir=d) as tmp:
                c_file = Path(tmp) / f"{name}.c"
                c_file.write_text(src)
                tmp_so = Path(tmp) / f"{name}.so"
                subprocess.run(["gcc", "-O2", "-fPIC", "-shared", str(c_file), "-o", str(tmp_so), "-lm"],
                               check=True, capture_output=True, timeout=300)
                os.replace(tmp_so, so)  # atomic: concurrent builders cannot see a half-written file
        return ca.external(name, str(so))
    except (OSError, subprocess.SubprocessError, RuntimeError):
        return f
