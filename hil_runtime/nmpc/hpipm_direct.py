"""HPIPM called directly (``hpipm_ocp_qp.c`` via ctypes) on the stage blocks of the RTI.

Built like the model functions: compiled once with gcc against the HPIPM/BLASFEO libraries and
headers inside the installed casadi wheel, cached by a hash of source + flags + library path.
``available()`` says whether that can work here (compiler, headers and libraries present);
otherwise ``rti.RTISolver`` stays with casadi's conic interface.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from ..codegen import CFLAGS, cache_dir, compiler_available

SOURCE = Path(__file__).with_name("hpipm_ocp_qp.c")
MODES = {"speed_abs": 0, "speed": 1, "balance": 2, "robust": 3}
INFO_FIELDS = ("status", "iterations", "violation", "res_stat", "res_comp")
# HPIPM ipm-argument names (d_ocp_qp_ipm_arg_set) accepted here, True = integer
OPTIONS = {"iter_max": True, "mu0": False, "alpha_min": False, "tol_stat": False, "tol_eq": False,
           "tol_ineq": False, "tol_comp": False, "reg_prim": False, "warm_start": True, "pred_corr": True,
           "cond_pred_corr": True, "ric_alg": True, "split_step": True, "comp_res_exit": True,
           "t_lam_min": True}
# casadi's conic("hpipm") takes the struct field names; the same options under HPIPM's names
CASADI_NAMES = {"res_g_max": "tol_stat", "res_b_max": "tol_eq", "res_d_max": "tol_ineq", "res_m_max": "tol_comp"}


def _casadi_dir() -> Path:
    import casadi
    return Path(casadi.__file__).parent


def available(compiler: str = "gcc") -> bool:
    d = _casadi_dir()
    return (compiler_available(compiler) and SOURCE.exists() and (d / "include" / "hpipm_d_ocp_qp_ipm.h").exists()
            and (d / "libhpipm.so").exists() and (d / "libblasfeo.so").exists())


def build_library(compiler: str = "gcc", cflags=CFLAGS, directory: str | None = None) -> Path:
    """Compile hpipm_ocp_qp.c once (cached); returns the .so path (raises on failure)."""
    d = _casadi_dir()
    src = SOURCE.read_text()
    flags = [*cflags, f"-I{d / 'include'}", f"-L{d}", "-lhpipm", "-lblasfeo", f"-Wl,-rpath,{d}", "-lm"]
    digest = hashlib.sha256((src + compiler + " ".join(flags)).encode()).hexdigest()[:24]
    out_dir = cache_dir(directory)
    out_dir.mkdir(parents=True, exist_ok=True)
    lib = out_dir / f"hpipm_ocp_qp_{digest}.so"
    if not lib.exists():
        tmp = out_dir / f".hpipm_ocp_qp_{digest}.{os.getpid()}.so"
        print(f"hil_runtime: compiling the HPIPM binding once; cached in {out_dir}", file=sys.stderr, flush=True)
        res = subprocess.run([compiler, str(SOURCE), "-o", str(tmp), *flags], capture_output=True, text=True)
        if res.returncode != 0:
            raise RuntimeError(f"compiling {SOURCE} failed: {res.stderr[-2000:]}")
        os.replace(tmp, lib)
    return lib


_P = ctypes.POINTER(ctypes.c_double)


def _load(path: Path):
    lib = ctypes.CDLL(str(path))
    lib.hil_qp_create.restype = ctypes.c_void_p
    lib.hil_qp_create.argtypes = [ctypes.c_int] * 5 + [ctypes.POINTER(ctypes.c_int), ctypes.c_int, ctypes.c_int,
                                                        ctypes.POINTER(ctypes.c_char_p), _P,
                                                        ctypes.POINTER(ctypes.c_int)]
    lib.hil_qp_bind.restype = None
    lib.hil_qp_bind.argtypes = [ctypes.c_void_p] + [_P] * 15
    lib.hil_qp_solve.restype = ctypes.c_int
    lib.hil_qp_solve.argtypes = [ctypes.c_void_p]
    lib.hil_qp_free.restype = None
    lib.hil_qp_free.argtypes = [ctypes.c_void_p]
    return lib


class HpipmOcpQp:
    """One HPIPM OCP QP of fixed dimensions bound to fixed numpy buffers.

    ``bind`` registers the stage arrays (float64, contiguous, column-major as casadi writes
    them) and the output ``dw``; ``solve()`` then runs one IPM on their current contents and
    returns HPIPM's status (0 success, 1 max iterations, 2 min step, 3 NaN); ``info`` then holds
    ``INFO_FIELDS``: status, iterations, max constraint violation of dw, res_stat, res_comp."""

    def __init__(self, N: int, nx: int, nu: int, ng: int, idxbx=(), mode: str = "speed_abs",
                 options: dict | None = None, compiler: str = "gcc", directory: str | None = None):
        if mode not in MODES:
            raise ValueError(f"hpipm mode {mode!r}: expected one of {', '.join(MODES)}")
        options = {CASADI_NAMES.get(k, k): v for k, v in (options or {}).items()}
        unknown = sorted(set(options) - set(OPTIONS))
        if unknown:
            raise ValueError(f"hpipm options {unknown} not supported by the direct interface "
                             f"(known: {', '.join(sorted(OPTIONS))})")
        self._lib = _load(build_library(compiler, directory=directory))
        idx = (ctypes.c_int * max(1, len(idxbx)))(*[int(i) for i in idxbx])
        names = list(options)
        c_names = (ctypes.c_char_p * max(1, len(names)))(*[n.encode() for n in names])
        values = np.array([float(options[n]) for n in names] or [0.0])
        is_int = (ctypes.c_int * max(1, len(names)))(*[int(OPTIONS[n]) for n in names])
        self._h = self._lib.hil_qp_create(N, nx, nu, ng, len(idxbx), idx, MODES[mode], len(names), c_names,
                                          values.ctypes.data_as(_P), is_int)
        if not self._h:
            raise MemoryError("hil_qp_create: allocation failed")
        self.info = np.zeros(len(INFO_FIELDS))
        self._keep = ()
        self._solve = self._lib.hil_qp_solve

    def bind(self, Hs, HN, gs, gN, Gs, gaps, Cs, lcs, ucs, lbs, ubs, lbN, ubN, dw) -> None:
        arrs = (Hs, HN, gs, gN, Gs, gaps, Cs, lcs, ucs, lbs, ubs, lbN, ubN, dw, self.info)
        for a in arrs:
            if a.dtype != np.float64 or not (a.flags.f_contiguous or a.size == 0):
                raise ValueError("HpipmOcpQp.bind: arrays must be contiguous float64")
        self._keep = arrs   # the C side holds raw pointers: keep the arrays alive
        self._lib.hil_qp_bind(self._h, *[a.ctypes.data_as(_P) for a in arrs])

    def solve(self) -> int:
        return self._solve(self._h)

    def __del__(self):
        h, self._h = getattr(self, "_h", None), None
        if h:
            self._lib.hil_qp_free(h)


__all__ = ["HpipmOcpQp", "available", "build_library", "INFO_FIELDS", "MODES"]
