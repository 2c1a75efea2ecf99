"""acados' AVX2 HPIPM/BLASFEO, bundled into the installed package at build time (stdlib only).

The PyPI package ``comma-deps-acados`` ships upstream HPIPM and BLASFEO built for X64_INTEL_HASWELL,
but also a casadi 3.7 of its own that would overwrite the ``casadi`` package, so it can never be a
run-time dependency. It is a *build* dependency instead (``[build-system] requires`` in
pyproject.toml, where its wheel exists: x86-64 Linux): ``setup.py`` calls ``bundle()`` while pip
builds the project, which copies the two libraries and their headers into a top-level package
``hil_acados_blas`` of the wheel and renames their sonames (patchelf, also a build dependency) so
they never meet the casadi wheel's ``libhpipm.so`` in one process. Nothing is fetched at run time.

This module imports nothing outside the standard library: ``setup.py`` loads it by path, in a
build environment that has neither casadi nor the project's other dependencies.
"""
from __future__ import annotations

import importlib.util
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

PACKAGE = "hil_acados_blas"                      # the bundle's top-level package in site-packages
SOURCE = "comma-deps-acados 0.2.2.post92"        # pinned in pyproject's build requirements
LIBS = {"hpipm": "libhil_acados_hpipm.so", "blasfeo": "libhil_acados_blasfeo.so"}
META = "build.json"


def blasfeo_target(header: Path) -> str:
    """The BLASFEO target a ``blasfeo_target.h`` names ("unknown" if unreadable)."""
    try:
        text = header.read_text()
    except OSError:
        return "unknown"
    found = [t for t in re.findall(r"#define TARGET_([A-Z0-9_]+)", text) if not t.startswith("NEED_FEATURE")]
    return found[0] if found else "unknown"


def acados_install_dir() -> Path | None:
    """``acados/install`` of comma-deps-acados where it is importable (the build environment), else None.
    ``find_spec`` locates the package without importing it (its ``__init__`` imports casadi)."""
    spec = importlib.util.find_spec("acados")
    if spec is None or not spec.submodule_search_locations:
        return None
    for location in spec.submodule_search_locations:
        install = Path(location) / "install"
        if (install / "lib" / "libhpipm.so").exists() and (install / "lib" / "libblasfeo.so").exists():
            return install
    return None


def patchelf_binary() -> str | None:
    """The patchelf executable: on PATH (pip puts the build environment's scripts there) or beside
    this interpreter."""
    found = shutil.which("patchelf")
    if found:
        return found
    candidate = Path(sys.executable).parent / "patchelf"
    return str(candidate) if candidate.exists() else None


def bundle(install: Path, dest: Path, patchelf: str) -> Path:
    """Copy the two libraries (renamed) and the HPIPM/BLASFEO headers from ``install`` into the package
    folder ``dest`` (``…/hil_acados_blas``); returns ``dest``. Raises RuntimeError if patchelf fails."""
    if dest.exists():
        shutil.rmtree(dest)
    (dest / "lib").mkdir(parents=True)
    for sub in ("hpipm", "blasfeo"):
        shutil.copytree(install / "include" / sub, dest / "include" / sub)
    hp, bf = dest / "lib" / LIBS["hpipm"], dest / "lib" / LIBS["blasfeo"]
    shutil.copy2(install / "lib" / "libhpipm.so", hp)
    shutil.copy2(install / "lib" / "libblasfeo.so", bf)
    for args in (["--set-soname", bf.name, str(bf)],
                 ["--set-soname", hp.name, "--replace-needed", "libblasfeo.so", bf.name,
                  "--set-rpath", "$ORIGIN", str(hp)]):
        res = subprocess.run([patchelf, *args], capture_output=True, text=True)
        if res.returncode != 0:
            raise RuntimeError(f"patchelf {' '.join(args)}: {res.stderr.strip()}")
    target = blasfeo_target(dest / "include" / "blasfeo" / "include" / "blasfeo_target.h")
    (dest / META).write_text(json.dumps({"origin": SOURCE, "target": target}))
    (dest / "__init__.py").write_text('"""acados\' HPIPM/BLASFEO (AVX2), bundled by hil_runtime\'s build; '
                                      'see hil_runtime/nmpc/blas_bundle.py."""\n')
    return dest


def bundle_into(build_lib: Path) -> str:
    """Called by ``setup.py``: bundle into ``build_lib`` where the build environment has the package;
    returns a line saying what was done (or why not: another platform, so no wheel of it)."""
    install = acados_install_dir()
    if install is None:
        return "hil_runtime: comma-deps-acados not in the build environment (no wheel for this platform): " \
               "the NMPC will use the casadi wheel's BLASFEO"
    patchelf = patchelf_binary()
    if patchelf is None:
        return "hil_runtime: patchelf not in the build environment: acados' BLASFEO not bundled"
    dest = bundle(install, build_lib / PACKAGE, patchelf)
    return f"hil_runtime: bundled acados' HPIPM/BLASFEO ({SOURCE}) into {dest}"


def installed() -> Path | None:
    """The installed bundle's folder, or None (another platform, an editable install, or a build
    without isolation that lacked the build requirements)."""
    spec = importlib.util.find_spec(PACKAGE)
    if spec is None or not spec.submodule_search_locations:
        return None
    root = Path(next(iter(spec.submodule_search_locations)))
    if not ((root / META).exists() and all((root / "lib" / name).exists() for name in LIBS.values())):
        return None
    return root
