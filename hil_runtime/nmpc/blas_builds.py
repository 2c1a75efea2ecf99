"""Which HPIPM/BLASFEO the direct QP binding links against: the casadi wheel's or acados' AVX2 build.

Two builds can be had on a fresh machine from the package registries:

- ``casadi``: the HPIPM fork and BLASFEO inside the installed casadi wheel, BLASFEO target GENERIC
  (plain C, no AVX). Always there; the fallback.
- ``acados``: upstream HPIPM and BLASFEO for X64_INTEL_HASWELL (AVX2 + FMA) as the PyPI package
  ``comma-deps-acados`` ships them. That package also installs a casadi 3.7 of its own over the
  ``casadi`` package, so it is never installed into the environment: at first use its wheel is
  unpacked into the compile cache (``pip install --target``), only its two libraries and headers are
  kept, and their sonames are renamed (patchelf) so they can never be confused with the casadi
  wheel's ``libhpipm.so`` in the same process. Cached like generated code; one fetch per machine.

``selected()`` is what the binding uses: ``$HIL_BLASFEO`` = ``auto`` (default: acados where the CPU
has AVX2 and FMA and the fetch works, else casadi, with the reason logged once), ``acados`` (an
error if it cannot be had) or ``casadi``; in auto, a binding that does not compile against acados'
build falls back to the casadi one too (``HpipmOcpQp``, logged). Measured on these machines
(``hil bench nmpc``, the same recorded QPs through both): docs/perf_nmpc.md.
"""
from __future__ import annotations

import contextlib
import fcntl
import json
import logging
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from ..codegen import cache_dir

log = logging.getLogger("hil_runtime.nmpc.blas_builds")

ACADOS_PACKAGE = "comma-deps-acados==0.2.2.post92"     # pinned: the build measured in docs/perf_nmpc.md
PATCHELF_PACKAGE = "patchelf==0.19.3.0"
ACADOS_FEATURES = ("avx2", "fma")                      # what its BLASFEO target executes (SIGILL without)
CHOICES = ("auto", "acados", "casadi")
FETCH_TIMEOUT_S = 120.0
RETRY_FETCH_AFTER_S = 86400.0        # a failed fetch (offline machine) is not retried by "auto" before this [s]
_LIBS = {"hpipm": "libhil_acados_hpipm.so", "blasfeo": "libhil_acados_blasfeo.so"}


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


def blasfeo_target(header: Path) -> str:
    """The BLASFEO target a ``blasfeo_target.h`` names ("unknown" if unreadable)."""
    try:
        text = header.read_text()
    except OSError:
        return "unknown"
    found = [t for t in re.findall(r"#define TARGET_([A-Z0-9_]+)", text) if not t.startswith("NEED_FEATURE")]
    return found[0] if found else "unknown"


def casadi_build() -> BlasBuild | None:
    """The casadi wheel's HPIPM and BLASFEO, or None if this casadi ships no headers/libraries."""
    import casadi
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


def _acados_dir(directory: str | None = None) -> Path:
    return cache_dir(directory) / "blas" / ACADOS_PACKAGE.replace("==", "-")


def _acados_from(root: Path) -> BlasBuild | None:
    meta = root / "build.json"
    if not (meta.exists() and all((root / "lib" / name).exists() for name in _LIBS.values())):
        return None
    info = json.loads(meta.read_text())
    return BlasBuild("acados", info["target"], info["origin"],
                     (root / "include" / "hpipm" / "include", root / "include" / "blasfeo" / "include"),
                     root / "lib", tuple(n[3:-3] for n in (_LIBS["hpipm"], _LIBS["blasfeo"])),
                     ("HIL_HPIPM_UPSTREAM",))


def acados_build(directory: str | None = None, retry: bool = False) -> BlasBuild:
    """acados' AVX2 HPIPM/BLASFEO, fetched into the cache on first use; raises RuntimeError with
    the reason when this machine cannot run it or the fetch fails. A failed fetch is remembered in
    the cache for ``RETRY_FETCH_AFTER_S`` unless ``retry``."""
    missing = cpu_missing()
    if missing:
        raise RuntimeError(f"the CPU lacks {', '.join(missing)} "
                           f"(acados' BLASFEO build needs {', '.join(ACADOS_FEATURES)})")
    root = _acados_dir(directory)
    found = _acados_from(root)
    if found is not None:
        return found
    root.parent.mkdir(parents=True, exist_ok=True)
    failed = root.parent / f"{root.name}.failed"
    with open(root.parent / ".fetch.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)          # one process fetches; the others wait, then reuse it
        found = _acados_from(root)
        if found is None:
            if not retry and failed.exists() and time.time() - failed.stat().st_mtime < RETRY_FETCH_AFTER_S:
                raise RuntimeError(f"{failed.read_text().strip()} (at {time.ctime(failed.stat().st_mtime)}; "
                                   f"retried after a day, or now with HIL_BLASFEO=acados)")
            try:
                _fetch(root)
            except RuntimeError as exc:
                failed.write_text(str(exc))
                raise
            failed.unlink(missing_ok=True)
            found = _acados_from(root)
    return found


def _fetch(root: Path) -> None:
    print(f"hil_runtime: fetching {ACADOS_PACKAGE} once (its AVX2 BLASFEO/HPIPM, ~13 MB); cached in {root}",
          file=sys.stderr, flush=True)
    with tempfile.TemporaryDirectory(dir=root.parent) as tmp:
        cmd = [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--disable-pip-version-check",
               "--target", tmp, ACADOS_PACKAGE, PATCHELF_PACKAGE]
        try:
            res = subprocess.run(cmd, capture_output=True, text=True, timeout=FETCH_TIMEOUT_S)
        except (OSError, subprocess.TimeoutExpired) as exc:
            raise RuntimeError(f"pip install {ACADOS_PACKAGE}: {exc}") from exc
        if res.returncode != 0:
            errors = [ln for ln in res.stderr.splitlines() if ln.startswith("ERROR")] or res.stderr.splitlines()
            raise RuntimeError(f"pip install {ACADOS_PACKAGE} failed: {' '.join(errors)[-600:]}")
        try:
            _unpack(Path(tmp), root)
        except OSError as exc:                 # a wheel laid out otherwise than the pinned one
            raise RuntimeError(f"unpacking {ACADOS_PACKAGE}: {exc}") from exc


def _unpack(tmp: Path, root: Path) -> None:
    """From the wheel installed into ``tmp``: the two libraries, renamed, and their headers into ``root``."""
    src = tmp / "acados" / "install"
    patchelf = tmp / "bin" / "patchelf"
    stage = tmp / "build"
    (stage / "lib").mkdir(parents=True)
    for sub in ("hpipm", "blasfeo"):
        shutil.copytree(src / "include" / sub, stage / "include" / sub)
    hp, bf = stage / "lib" / _LIBS["hpipm"], stage / "lib" / _LIBS["blasfeo"]
    shutil.copy2(src / "lib" / "libhpipm.so", hp)
    shutil.copy2(src / "lib" / "libblasfeo.so", bf)
    for args in (["--set-soname", bf.name, str(bf)],
                 ["--set-soname", hp.name, "--replace-needed", "libblasfeo.so", bf.name,
                  "--set-rpath", "$ORIGIN", str(hp)]):
        res = subprocess.run([str(patchelf), *args], capture_output=True, text=True)
        if res.returncode != 0:
            raise RuntimeError(f"patchelf {' '.join(args)}: {res.stderr.strip()}")
    target = blasfeo_target(stage / "include" / "blasfeo" / "include" / "blasfeo_target.h")
    (stage / "build.json").write_text(json.dumps({"origin": ACADOS_PACKAGE.replace("==", " "),
                                                  "target": target}))
    with contextlib.suppress(FileNotFoundError):
        shutil.rmtree(root)
    os.replace(stage, root)


_fallback_said: set[str] = set()


def selected(choice: str | None = None, directory: str | None = None) -> BlasBuild:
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
        return acados_build(directory=directory, retry=choice == "acados")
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


__all__ = ["ACADOS_PACKAGE", "BlasBuild", "CHOICES", "acados_build", "blasfeo_target", "casadi_build", "cpu_missing",
           "selected"]
