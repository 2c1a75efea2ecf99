"""HPIPM called directly (``hpipm_ocp_qp.c`` via ctypes) on the stage blocks of the RTI.

Built like the model functions: compiled once with gcc against an HPIPM/BLASFEO build
(``blas_builds.selected()``: acados' AVX2 build where the CPU has it, else the casadi wheel's),
cached by a hash of source + flags + library path. ``available()`` says whether that can work here
(compiler and the casadi wheel's headers and libraries present); otherwise ``rti.RTISolver`` stays
with casadi's conic interface. ``blasfeo_build()`` names the BLASFEO target in use (benchmarks
report it).
"""
from __future__ import annotations

import ctypes
import hashlib
import logging
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

import numpy as np

from ..codegen import CFLAGS, build_once, cache_dir, compiler_available
from . import blas_builds, slacks
from .qp_functions import STAGE_OUTPUTS

log = logging.getLogger("hil_runtime.nmpc.hpipm_direct")
SOURCE = Path(__file__).with_name("hpipm_ocp_qp.c")
MODES = {"speed_abs": 0, "speed": 1, "balance": 2, "robust": 3}
CONDENSING = {"none": 0, "partial": 1, "full": 2}
INFO_FIELDS = ("status", "iterations", "violation", "res_stat", "res_comp")
# HPIPM ipm-argument names (d_ocp_qp_ipm_arg_set) accepted here, True = integer
OPTIONS = {"iter_max": True, "mu0": False, "alpha_min": False, "tol_stat": False, "tol_eq": False,
           "tol_ineq": False, "tol_comp": False, "reg_prim": False, "warm_start": True, "pred_corr": True,
           "cond_pred_corr": True, "ric_alg": True, "split_step": True, "comp_res_exit": True,
           "t_lam_min": True}
OCP_ONLY = {"ric_alg"}          # not an argument of HPIPM's dense IPM (full condensing)
# casadi's conic("hpipm") takes the struct field names; the same options under HPIPM's names
CASADI_NAMES = {"res_g_max": "tol_stat", "res_b_max": "tol_eq", "res_d_max": "tol_ineq", "res_m_max": "tol_comp"}


def available(compiler: str = "gcc") -> bool:
    """Whether the binding can be built here: a compiler, its source and the casadi wheel's HPIPM
    (the build that is always there; ``blas_builds.selected()`` may pick a faster one)."""
    return compiler_available(compiler) and SOURCE.exists() and blas_builds.casadi_build() is not None


def blasfeo_build() -> str:
    """The BLASFEO target the binding links (of the selected build), e.g. "GENERIC" (plain C, no AVX)
    or "X64_INTEL_HASWELL" (AVX2 + FMA)."""
    return blas_builds.selected().target


def build_library(compiler: str = "gcc", cflags=CFLAGS, directory: str | None = None,
                  build: blas_builds.BlasBuild | None = None) -> Path:
    """Compile hpipm_ocp_qp.c once per HPIPM/BLASFEO build (cached); returns the .so path (raises
    on failure). ``build``: default ``blas_builds.selected()``."""
    build = build or blas_builds.selected()
    src = SOURCE.read_text()
    flags = [*cflags, *build.link_flags(), "-lm"]
    digest = hashlib.sha256((src + compiler + " ".join(flags)).encode()).hexdigest()[:24]
    out_dir = cache_dir(directory)
    out_dir.mkdir(parents=True, exist_ok=True)
    lib = out_dir / f"hpipm_ocp_qp_{build.name}_{digest}.so"

    def compile_binding(tmp: Path) -> None:
        print(f"hil_runtime: compiling the HPIPM binding once against {build.describe()}; cached in {out_dir}",
              file=sys.stderr, flush=True)
        res = subprocess.run([compiler, str(SOURCE), "-o", str(tmp), *flags], capture_output=True, text=True)
        if res.returncode != 0:
            raise RuntimeError(f"compiling {SOURCE} failed: {res.stderr[-2000:]}")

    return build_once(lib, "the HPIPM binding", compile_binding)


_P = ctypes.POINTER(ctypes.c_double)
_PP = ctypes.POINTER(_P)
_PI = ctypes.POINTER(ctypes.c_int)


def _casadi_function(library: Path, name: str):
    """(the loaded library, the address of the casadi function ``name`` in it, that of its work-size function or
    None)."""
    lib = ctypes.CDLL(str(library))
    fun = ctypes.cast(getattr(lib, name), ctypes.c_void_p)
    work = getattr(lib, f"{name}_work", None)
    return lib, fun, (ctypes.cast(work, ctypes.c_void_p) if work is not None else None)


def _load(path: Path):
    lib = ctypes.CDLL(str(path))
    lib.hil_qp_create.restype = ctypes.c_void_p
    lib.hil_qp_create.argtypes = [ctypes.c_int] * 5 + [ctypes.POINTER(ctypes.c_int), ctypes.c_int, ctypes.c_int,
                                                        ctypes.POINTER(ctypes.c_char_p), _P,
                                                        ctypes.POINTER(ctypes.c_int)] + [ctypes.c_int] * 4 + \
        [ctypes.POINTER(ctypes.c_int)] * 2
    lib.hil_qp_bind.restype = None
    lib.hil_qp_bind.argtypes = [ctypes.c_void_p] + [_P] * 15
    lib.hil_qp_bind_model.restype = ctypes.c_int
    lib.hil_qp_bind_model.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int, _PP,
                                      ctypes.c_int, _PP, _P, _P, _P, _P, ctypes.c_double]
    lib.hil_qp_bind_pre.restype = ctypes.c_int
    lib.hil_qp_bind_pre.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int, _PP,
                                    _P, _P, _P, _P, _P]
    lib.hil_qp_bind_inputs.restype = ctypes.c_int
    lib.hil_qp_bind_inputs.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int, _PP,
                                       ctypes.c_int, _PP, ctypes.c_int, _PP, _PI, _PP, _PI, _PI, _PI]
    lib.hil_qp_solve.restype = ctypes.c_int
    lib.hil_qp_solve.argtypes = [ctypes.c_void_p]
    lib.hil_qp_shift.restype = None
    lib.hil_qp_shift.argtypes = [ctypes.c_void_p, ctypes.c_double]
    lib.hil_qp_tick.restype = ctypes.c_int
    lib.hil_qp_tick.argtypes = [ctypes.c_void_p, ctypes.c_int]
    lib.hil_qp_free.restype = None
    lib.hil_qp_free.argtypes = [ctypes.c_void_p]
    return lib


def default_cond_stages(N: int) -> int:
    """Stages of the partially condensed QP for horizon N: blocks of two shooting intervals, the
    fastest form on the benchmark OCPs (docs/perf_nmpc.md)."""
    return max(1, N // 2)


# largest dense QP (horizon x QP inputs) for which full condensing beats partial, per BLASFEO target
# (any other target: "vectorised"; measured: docs/perf_nmpc.md, "Notes moved from the code")
FULL_CONDENSING_MAX_VARS = {"GENERIC": 20, "vectorised": 50}


def auto_condensing(N: int, nu_qp: int, blasfeo_target: str) -> str:
    """Condensing for horizon N with nu_qp QP inputs per stage when the config says "auto": full
    when the dense QP has at most FULL_CONDENSING_MAX_VARS variables for this BLASFEO target,
    else partial (from N = 4), else none."""
    limit = FULL_CONDENSING_MAX_VARS.get(blasfeo_target, FULL_CONDENSING_MAX_VARS["vectorised"])
    if N * nu_qp <= limit:
        return "full"
    return "partial" if N >= 4 else "none"


def _pointers(arrays) -> ctypes.Array:
    return (_P * max(1, len(arrays)))(*[a.ctypes.data_as(_P) for a in arrays])


def _check(arrays, what: str) -> None:
    for a in arrays:
        if a.dtype != np.float64 or not (a.flags.f_contiguous or a.size == 0):
            raise ValueError(f"HpipmOcpQp.{what}: arrays must be contiguous float64 (column-major)")


@dataclass(frozen=True)
class QpLayout:
    """Dimensions of the OCP QP: N stages, nx states, nu inputs, ng general constraints per stage, and the
    indices of the states bounded at stages 1..N."""
    N: int
    nx: int
    nu: int
    ng: int
    idxbx: tuple = ()


@dataclass(frozen=True)
class QpForm:
    """How the QP goes to HPIPM: ``condensing``, ``cond_stages``, ``eliminate_x0``, ``soft`` (see HpipmOcpQp)."""
    condensing: str = "none"
    cond_stages: int = 0
    eliminate_x0: bool = True
    soft: slacks.SoftSlacks | None = None


@dataclass(frozen=True)
class TickBuffers:
    """The arrays ``bind_model`` binds: the model function's inputs and outputs (the arrays given to
    ``bind``, in STAGE_OUTPUTS order), the trajectories X, U and their scales."""
    inputs: list
    outputs: list
    X: np.ndarray
    U: np.ndarray
    x_scale: np.ndarray
    u_scale: np.ndarray


class HpipmOcpQp:
    """One HPIPM OCP QP of fixed dimensions bound to fixed numpy buffers.

    ``layout``: the dimensions (``QpLayout``); ``form``: the ``QpForm`` (condensing, x0, soft slacks).
    ``bind`` registers the stage arrays (float64, contiguous, column-major as casadi writes
    them) and the output ``dw``; ``solve()`` then runs one IPM on their current contents and
    returns HPIPM's status (0 success, 1 max iterations, 2 min step, 3 NaN); ``info`` then holds
    ``INFO_FIELDS``: status, iterations, max constraint violation of dw, res_stat, res_comp.
    ``bind_model`` adds the compiled model function and the trajectories: ``tick()`` is then
    one RTI in one call (evaluate, check, solve, apply the step; see ``TICK_*``).
    ``condensing``: "none" (HPIPM's Riccati IPM on the N stages), "partial" (condensed to
    ``cond_stages`` stages, default ``default_cond_stages(N)``), "full" (one dense QP of the
    inputs, HPIPM's dense IPM). ``eliminate_x0``: the fixed initial state leaves the QP.
    ``soft``: a ``slacks.SoftSlacks`` (the trailing slack inputs leave the QP, their rows become
    HPIPM soft constraints; None: every input is a QP input).
    ``build``: the HPIPM/BLASFEO to link (default ``blas_builds.selected()``)."""

    def __init__(self, layout: QpLayout, mode: str = "speed_abs", options: dict | None = None,
                 compiler: str = "gcc", directory: str | None = None, form: QpForm = QpForm(),
                 build: blas_builds.BlasBuild | None = None):
        N, nx, nu, ng, idxbx = layout.N, layout.nx, layout.nu, layout.ng, layout.idxbx
        condensing, cond_stages, eliminate_x0, soft = form.condensing, form.cond_stages, form.eliminate_x0, form.soft
        if mode not in MODES:
            raise ValueError(f"hpipm mode {mode!r}: expected one of {', '.join(MODES)}")
        if condensing not in CONDENSING:
            raise ValueError(f"qp condensing {condensing!r}: expected one of {', '.join(CONDENSING)}")
        options = {CASADI_NAMES.get(k, k): v for k, v in (options or {}).items()}
        unknown = sorted(set(options) - set(OPTIONS))
        if unknown:
            raise ValueError(f"hpipm options {unknown} not supported by the direct interface "
                             f"(known: {', '.join(sorted(OPTIONS))})")
        if condensing == "full":
            options = {k: v for k, v in options.items() if k not in OCP_ONLY}
        self.N, self.nx, self.nu = N, nx, nu
        self.condensing = condensing
        self.cond_stages = (int(cond_stages) or default_cond_stages(N)) if condensing == "partial" else \
            (1 if condensing == "full" else N)
        if not 1 <= self.cond_stages <= N:
            raise ValueError(f"qp cond_stages {cond_stages}: expected 1 to N = {N}")
        self.eliminate_x0 = bool(eliminate_x0)
        if soft is not None:
            slacks.check_soft_slacks(soft, nu, ng)
        self.soft = soft
        self.build = build or blas_builds.selected()
        try:
            lib = build_library(compiler, directory=directory, build=self.build)
        except RuntimeError as exc:
            fallback = blas_builds.casadi_build()
            if build is not None or fallback is None or self.build == fallback:
                raise
            log.warning("HPIPM binding against %s failed, using %s: %s", self.build.describe(),
                        fallback.describe(), exc)
            self.build = fallback
            lib = build_library(compiler, directory=directory, build=fallback)
        self._lib = _load(lib)
        idx = (ctypes.c_int * max(1, len(idxbx)))(*[int(i) for i in idxbx])
        names = list(options)
        c_names = (ctypes.c_char_p * max(1, len(names)))(*[n.encode() for n in names])
        values = np.array([float(options[n]) for n in names] or [0.0])
        is_int = (ctypes.c_int * max(1, len(names)))(*[int(OPTIONS[n]) for n in names])
        rows = (ctypes.c_int * max(1, ng))(*(soft.slack_of_row if soft else [-1] * ng))
        merged = (ctypes.c_int * max(1, ng))(*((soft.merged_into if soft else ()) or [-1] * ng))
        self._h = self._lib.hil_qp_create(N, nx, nu, ng, len(idxbx), idx, MODES[mode], len(names), c_names,
                                          values.ctypes.data_as(_P), is_int, CONDENSING[condensing],
                                          self.cond_stages, int(self.eliminate_x0), soft.n if soft else 0, rows,
                                          merged)
        if not self._h:
            raise MemoryError("hil_qp_create: allocation failed")
        self.info = np.zeros(len(INFO_FIELDS))
        self._keep = ()
        self._keep_model = ()
        self._keep_pre = ()
        self._keep_inputs = ()
        self._solve = self._lib.hil_qp_solve
        self._tick = None

    def bind(self, blocks: Mapping[str, np.ndarray], dw: np.ndarray) -> None:
        """The stage blocks ({STAGE_OUTPUTS name: array}) and the output step ``dw``."""
        arrs = (*[blocks[k] for k in STAGE_OUTPUTS], dw, self.info)
        _check(arrs, "bind")
        self._keep = arrs   # the C side holds raw pointers: keep the arrays alive
        self._lib.hil_qp_bind(self._h, *[a.ctypes.data_as(_P) for a in arrs])

    def bind_model(self, library: Path, name: str, buffers: TickBuffers, feas_tol: float) -> None:
        """The compiled casadi function ``name`` in ``library`` (its outputs must be the arrays
        given to ``bind``, in STAGE_OUTPUTS order), its input arrays, the trajectories and scales."""
        b = buffers
        inputs, outputs, X, U, x_scale, u_scale = b.inputs, b.outputs, b.X, b.U, b.x_scale, b.u_scale
        lib, fun, work_p = _casadi_function(library, name)
        int_size = getattr(lib, f"{name}_casadi_int_size", None)
        if int_size is not None and int_size() != ctypes.sizeof(ctypes.c_longlong):
            raise RuntimeError(f"{library}: casadi_int is {int_size()} bytes, the binding expects 8")
        arrs = (*inputs, *outputs, X, U, x_scale, u_scale)
        _check(arrs, "bind_model")
        ins, outs = _pointers(inputs), _pointers(outputs)
        self._keep_model = (lib, arrs, ins, outs)
        rc = self._lib.hil_qp_bind_model(self._h, fun, work_p, len(inputs), ctypes.cast(ins, _PP), len(outputs),
                                         ctypes.cast(outs, _PP), *[a.ctypes.data_as(_P) for a in (X, U, x_scale,
                                                                                                    u_scale)],
                                         float(feas_tol))
        if rc != 0:
            raise MemoryError("hil_qp_bind_model: allocation failed")
        self._tick = self._lib.hil_qp_tick
        self._shift = self._lib.hil_qp_shift

    def bind_pre(self, library: Path, name: str, inputs: list, x_pred: np.ndarray, x0: np.ndarray,
                 x_meas: np.ndarray, x_lo: np.ndarray, x_hi: np.ndarray) -> None:
        """A compiled casadi function ``name`` in ``library`` run first in every ``tick()``: a state predictor
        of ``inputs`` into ``x_pred`` (nx); the tick then sets ``x0`` (the model function's initial-state input)
        to ``x_pred`` clipped to [x_lo, x_hi], or to ``x_meas`` where the prediction is not finite."""
        lib, fun, work_p = _casadi_function(library, name)
        vecs = (x_pred, x0, x_meas, x_lo, x_hi)
        _check((*inputs, *vecs), "bind_pre")
        if any(v.size != self.nx for v in vecs):
            raise ValueError(f"HpipmOcpQp.bind_pre: x_pred, x0, x_meas, x_lo, x_hi must have nx = {self.nx} rows")
        ins = _pointers(inputs)
        self._keep_pre = (lib, tuple(inputs), vecs, ins)
        rc = self._lib.hil_qp_bind_pre(self._h, fun, work_p, len(inputs), ctypes.cast(ins, _PP),
                                       *[v.ctypes.data_as(_P) for v in vecs])
        if rc != 0:
            raise MemoryError("hil_qp_bind_pre: allocation failed")

    def bind_inputs(self, library: Path | None, name: str, inputs: list, outputs: list, copies: list) -> None:
        """The stage inputs run first in every ``tick()`` (``nmpc.stage_inputs``): the compiled casadi function
        ``name`` of ``library`` (None: none) from ``inputs`` into ``outputs``, then ``copies`` (``Copy``)."""
        lib, fun, work_p = _casadi_function(library, name) if library is not None else (None, None, None)
        _check((*inputs, *outputs), "bind_inputs")
        ins, outs = _pointers(inputs), _pointers(outputs)
        args = [c.c_args() for c in copies]
        n = max(1, len(args))
        src = (_P * n)(*[ctypes.cast(a[0], _P) for a in args])
        dst = (_P * n)(*[ctypes.cast(a[2], _P) for a in args])
        sstride, dstride, count, op = [(ctypes.c_int * n)(*[a[i] for a in args]) for i in (1, 3, 4, 5)]
        self._keep_inputs = (lib, tuple(inputs), tuple(outputs), ins, outs, tuple(copies))
        rc = self._lib.hil_qp_bind_inputs(self._h, fun, work_p, len(inputs), ctypes.cast(ins, _PP), len(outputs),
                                          ctypes.cast(outs, _PP), len(args), ctypes.cast(src, _PP), sstride,
                                          ctypes.cast(dst, _PP), dstride, count, op)
        if rc != 0:
            raise MemoryError("hil_qp_bind_inputs: allocation failed")

    def solve(self) -> int:
        return self._solve(self._h)

    def shift(self, key: float) -> None:
        """Move the bound trajectories X, U forward by ``key`` shooting intervals (after ``bind_model``)."""
        self._shift(self._h, key)

    def tick(self, inject: bool = False) -> int:
        """One RTI (after ``bind_model``): TICK_OK, TICK_QP_FAILED, TICK_MODEL_NAN or TICK_MODEL_ERROR."""
        return self._tick(self._h, int(inject))

    def __del__(self):
        h, self._h = getattr(self, "_h", None), None
        if h:
            self._lib.hil_qp_free(h)


TICK_OK, TICK_QP_FAILED, TICK_MODEL_NAN, TICK_MODEL_ERROR = 0, 1, 2, 3

__all__ = ["HpipmOcpQp", "QpForm", "QpLayout", "TickBuffers",
           "available", "blasfeo_build", "build_library", "auto_condensing", "default_cond_stages",
           "FULL_CONDENSING_MAX_VARS",
           "CONDENSING",
           "INFO_FIELDS", "MODES", "TICK_OK", "TICK_QP_FAILED", "TICK_MODEL_NAN", "TICK_MODEL_ERROR"]
