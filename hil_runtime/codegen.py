"""Compile a casadi Function to C, cache the shared library by source hash, load it back.

The one compile cache of the project (NMPC solvers, HPIPM binding, the simulated plant):
``paths.cache_dir()`` = $HIL_CACHE_DIR, else ~/.cache/hil_runtime/codegen (never inside the git
tree). The file name is the SHA-256 of the generated C source plus the compiler flags, so a
changed model or flag recompiles and an unchanged one loads in milliseconds. No -ffast-math:
compiled code gives the IEEE results of casadi's virtual machine.
"""
from __future__ import annotations

import contextlib
import fcntl
import hashlib
import logging
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from pathlib import Path

import casadi as ca

from . import paths

log = logging.getLogger("hil_runtime.codegen")
CFLAGS = ("-O3", "-fPIC", "-shared")     # the one flag set (no fast-math: IEEE results)
# a source above this size is compiled with -O1 instead of -O3: gcc -O3's time grows steeply with the size
# of casadi's straight-line code (the awd traction OCP: 10 MB of C), -O1 takes minutes less for the same
# IEEE arithmetic (neither contracts to FMA on the default x86-64 target); docs/code-notes.md
LARGE_SOURCE_BYTES = 4 * 1024 * 1024
LARGE_SOURCE_OPT = "-O1"
# casadi's MX code of vector operations (the controllers' compiled previews): gcc -O3's loop transformations
# take a minute on it (the dt_nmpc preview at N = 34: 68 s, -O2 0.7 s) for the same speed
VECTOR_CODE_CFLAGS = ("-O2", "-fPIC", "-shared")


def cache_dir(override: str | None = None) -> Path:
    """Where compiled code goes: ``override`` if given, else ``paths.cache_dir()``."""
    return Path(override) if override else paths.cache_dir()


def compiler_available(compiler: str = "gcc") -> bool:
    return shutil.which(compiler) is not None


PROGRESS_EVERY_S = 10.0     # a "still compiling" line this often [s]


@contextlib.contextmanager
def compile_progress(name: str, every_s: float = PROGRESS_EVERY_S, stream=None):
    """While the body runs, print ``compiling <name>: <elapsed> s`` to stderr every ``every_s``
    seconds from a background thread, then one line with the total."""
    stream = stream or sys.stderr
    done = threading.Event()
    t0 = time.perf_counter()

    def tick():
        while not done.wait(every_s):
            print(f"hil_runtime: compiling {name}: {time.perf_counter() - t0:.0f} s ...", file=stream, flush=True)

    th = threading.Thread(target=tick, name=f"compile-progress-{name}", daemon=True)
    th.start()
    try:
        yield
    finally:
        done.set()
        th.join()
        el = time.perf_counter() - t0
        if el >= every_s:
            print(f"hil_runtime: compiled {name} in {el:.0f} s", file=stream, flush=True)


def compile_function(fun: ca.Function, *, compiler: str = "gcc", cflags=CFLAGS,
                     directory: str | None = None) -> ca.Function:
    """Return ``casadi.external`` of ``fun`` compiled to a cached .so (raises on failure)."""
    return ca.external(fun.name(), str(compile_library(fun, compiler=compiler, cflags=cflags, directory=directory)))


def compile_library(fun: ca.Function, *, compiler: str = "gcc", cflags=CFLAGS,
                    directory: str | None = None) -> Path:
    """``fun`` as C compiled to a cached shared library exporting ``fun.name()`` with casadi's
    calling convention (raises on failure); returns its path."""
    name = fun.name()
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
        cg.add(fun)
        cg.generate(tmp + os.sep)
        src = Path(tmp, f"{name}.c").read_text()
    if len(src) > LARGE_SOURCE_BYTES and "-O3" in cflags:
        cflags = tuple(LARGE_SOURCE_OPT if f == "-O3" else f for f in cflags)
    digest = hashlib.sha256((src + compiler + " ".join(cflags)).encode()).hexdigest()[:24]
    out_dir = cache_dir(directory)
    out_dir.mkdir(parents=True, exist_ok=True)
    lib = out_dir / f"{name}_{digest}.so"

    def build(tmp_lib: Path) -> None:
        c_file = out_dir / f"{name}_{digest}.c"
        c_file.write_text(src)
        cmd = [compiler, *cflags, str(c_file), "-o", str(tmp_lib), "-lm"]
        # a first run compiles once per OCP (seconds to ~2 min for large ones): say so, do not look hung
        print(f"hil_runtime: compiling {name} ({len(src) // 1024} KiB of C, {' '.join(cflags)}), once; "
              f"cached in {out_dir}", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        with compile_progress(name):
            res = subprocess.run(cmd, capture_output=True, text=True)
        if res.returncode != 0:
            raise RuntimeError(f"compiling {c_file} failed: {res.stderr[-2000:]}")
        log.info("compiled %s in %.1f s", lib, time.perf_counter() - t0)

    return build_once(lib, name, build)


@contextlib.contextmanager
def key_lock(path: Path, name: str, stream=None):
    """An exclusive lock on ``path`` for one cache key, across processes (``flock``: the kernel drops
    it when its holder dies, so a lock left by a killed process is taken over at once). A process that
    has to wait says for whom."""
    with open(path, "a+") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = ""
            for _ in range(40):       # the holder writes its pid just after taking the lock: give it 0.2 s
                fh.seek(0)
                holder = fh.read().strip()
                if holder:
                    break
                time.sleep(0.005)
            holder = holder or "another process"
            print(f"hil_runtime: waiting for {holder}, which is compiling {name}", file=stream or sys.stderr,
                  flush=True)
            fcntl.flock(fh, fcntl.LOCK_EX)
        fh.seek(0)
        fh.truncate()
        fh.write(f"pid {os.getpid()}")
        fh.flush()
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


def build_once(lib: Path, name: str, build: Callable[[Path], None]) -> Path:
    """``lib`` from the cache, or built once: ``build(tmp)`` writes a temporary file under the key's
    lock, which is then moved onto ``lib`` atomically (so no process ever loads half a file). A second
    process asking for the same key meanwhile waits for the first and loads its library."""
    if lib.exists():
        log.debug("codegen cache hit %s", lib)
        return lib
    with key_lock(lib.with_name(f".{lib.stem}.lock"), name):
        if not lib.exists():
            tmp = lib.with_name(f".{lib.stem}.{os.getpid()}{lib.suffix}")
            build(tmp)
            os.replace(tmp, lib)
    return lib


def compiled_or_interpreted(fun: ca.Function, compiler: str = "gcc") -> ca.Function:
    """``fun`` compiled, or ``fun`` itself (casadi's virtual machine, same results, slower) when
    there is no compiler or compiling fails; a failure is logged once with its reason."""
    return compiled_with_library(fun, compiler)[0]


def compiled_with_library(fun: ca.Function, compiler: str = "gcc", cflags=CFLAGS) -> tuple[ca.Function, Path | None]:
    """(``compiled_or_interpreted(fun)``, the shared library it was loaded from; None when interpreted): the
    library for C code that calls the function directly (casadi's calling convention, symbol ``fun.name()``)."""
    if not compiler_available(compiler):
        return fun, None
    try:
        lib = compile_library(fun, compiler=compiler, cflags=cflags)
    except (OSError, RuntimeError, subprocess.SubprocessError) as exc:
        log.warning("compiling %s failed, running it in casadi's virtual machine: %s", fun.name(), exc)
        return fun, None
    return ca.external(fun.name(), str(lib)), lib


def bind_function_buffer(fun: ca.Function, inputs, outputs):
    """(buffer, eval) of ``fun`` reading ``inputs`` and writing ``outputs`` (numpy arrays, in place)."""
    buf, ev = fun.buffer()
    for i, a in enumerate(inputs):
        buf.set_arg(i, memoryview(a.reshape(-1, order="F") if a.size else a))
    for i, a in enumerate(outputs):
        buf.set_res(i, memoryview(a.reshape(-1, order="F") if a.size else a))
    return buf, ev


__all__ = ["CFLAGS", "VECTOR_CODE_CFLAGS", "bind_function_buffer", "build_once", "cache_dir", "compiler_available",
           "compile_function", "compile_library", "compile_progress", "compiled_or_interpreted",
           "compiled_with_library", "key_lock"]
