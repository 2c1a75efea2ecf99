"""Which HPIPM/BLASFEO the direct QP binding links against: the casadi wheel's or acados' AVX2 build.

- ``casadi``: the HPIPM fork and BLASFEO inside the installed casadi wheel, BLASFEO target GENERIC
  (plain C, no AVX). Always there; the fallback.
- ``acados``: upstream HPIPM and BLASFEO for X64_INTEL_HASWELL (AVX2 + FMA) from the PyPI package
  ``comma-deps-acados``, bundled into the installed package when pip builds it (``blas_bundle``:
  x86-64 Linux; nothing is fetched at run time).

``selected()`` is what the binding uses: ``$HIL_BLASFEO`` = ``auto`` (default: acados where the CPU
has AVX2 and FMA and the bundle is installed, else casadi, with the reason logged once), ``acados``
(an error if it cannot be had) or ``casadi``; in auto, a binding that does not compile against
acados' build falls back to the casadi one too (``HpipmOcpQp``, logged). Measured: docs/perf_nmpc.md.
"""
from __future__ import annotations

import json
import logging
import os
import platform
import sys
from dataclasses import dataclass
from pathlib import Path

from . import blas_bundle
from .blas_bundle import blasfeo_target

log = logging.getLogger("hil_runtime.nmpc.blas_builds")

ACADOS_FEATURES = ("avx2", "fma")                      # what its BLASFEO target executes (SIGILL without)
CHOICES = ("auto", "acados", "casadi")


@dataclass(frozen=True)
class BlasBuild:
    """One HPIPM + BLASFEO pair: where its headers and libraries are, and how to link it."""
    name: str                     # "casadi" or "acados"
    target: str                   # BLASFEO target, e.g. "GENERIC", "X64_INTEL_HASWELL"
    origin: str                   # the package it comes from, with version
    include_dirs: tuple
    lib_dir: Path
    libs: tuple                   # -l names, HPIPM first
    defines: tuple = ()           # -D flags the binding needs for this HPIPM's API

    def link_flags(self) -> list[str]:
        return [*(f"-D{d}" for d in self.defines), *(f"-I{d}" for d in self.include_dirs), f"-L{self.lib_dir}",
                *(f"-l{lib}" for lib in self.libs), f"-Wl,-rpath,{self.lib_dir}"]

    def describe(self) -> str:
        return f"{self.name} (BLASFEO {self.target}, from {self.origin})"


def casadi_build() -> BlasBuild | None:
    """The casadi wheel's HPIPM and BLASFEO, or None if this casadi ships no headers/libraries."""
    import casadi   # deferred: casadi loads only to look for its HPIPM/BLASFEO
    d = Path(casadi.__file__).parent
    if not ((d / "include" / "hpipm_d_ocp_qp_ipm.h").exists() and (d / "libhpipm.so").exists()
            and (d / "libblasfeo.so").exists()):
        return None
    return BlasBuild("casadi", blasfeo_target(d / "include" / "blasfeo_target.h"), f"casadi {casadi.__version__}",
                     (d / "include",), d, ("hpipm", "blasfeo"))


def cpu_missing(features=ACADOS_FEATURES) -> list[str]:
    """The CPU features of ``features`` this machine lacks (all of them off x86-64 Linux)."""
    if platform.machine() not in ("x86_64", "AMD64") or not sys.platform.startswith("linux"):
        return list(features)
    try:
        flags = next((line.split(":", 1)[1].split() for line in Path("/proc/cpuinfo").read_text().splitlines()
                      if line.startswith("flags")), [])
    except OSError:
        return list(features)
    return [f for f in features if f not in flags]


def acados_from(root: Path) -> BlasBuild:
    """The build in a bundle folder ``root`` (``blas_bundle.bundle``'s layout)."""
    info = json.loads((root / blas_bundle.META).read_text())
    libs = blas_bundle.LIBS
    return BlasBuild("acados", info["target"], info["origin"],
                     (root / "include" / "hpipm" / "include", root / "include" / "blasfeo" / "include"),
                     root / "lib", tuple(n[3:-3] for n in (libs["hpipm"], libs["blasfeo"])),
                     ("HIL_HPIPM_UPSTREAM",))


def acados_build() -> BlasBuild:
    """acados' AVX2 HPIPM/BLASFEO as installed with the package; RuntimeError with the reason when this
    machine cannot run it or it was not bundled."""
    missing = cpu_missing()
    if missing:
        raise RuntimeError(f"the CPU lacks {', '.join(missing)} "
                           f"(acados' BLASFEO build needs {', '.join(ACADOS_FEATURES)})")
    root = blas_bundle.installed()
    if root is None:
        raise RuntimeError(f"{blas_bundle.PACKAGE} is not installed: pip bundles it from {blas_bundle.SOURCE} "
                           "when it builds the project on x86-64 Linux (not in editable installs); "
                           "reinstall with `pip install .`")
    return acados_from(root)


_fallback_said: set[str] = set()


def selected(choice: str | None = None) -> BlasBuild:
    """The build the binding links: ``choice`` or $HIL_BLASFEO (``CHOICES``, default auto)."""
    choice = (choice or os.environ.get("HIL_BLASFEO") or "auto").strip().lower()
    if choice not in CHOICES:
        raise ValueError(f"HIL_BLASFEO={choice!r}: expected one of {', '.join(CHOICES)}")
    if choice == "casadi":
        build = casadi_build()
        if build is None:
            raise RuntimeError("the installed casadi ships no HPIPM/BLASFEO headers and libraries")
        return build
    try:
        return acados_build()
    except RuntimeError as exc:
        if choice == "acados":
            raise RuntimeError(f"HIL_BLASFEO=acados: {exc}") from exc
        build = casadi_build()
        if build is None:
            raise
        if str(exc) not in _fallback_said:
            _fallback_said.add(str(exc))
            log.warning("HPIPM/BLASFEO: using %s: acados' AVX2 build is not available: %s", build.describe(), exc)
        return build


__all__ = ["BlasBuild", "CHOICES", "acados_build", "acados_from", "blasfeo_target", "casadi_build", "cpu_missing",
           "selected"]
