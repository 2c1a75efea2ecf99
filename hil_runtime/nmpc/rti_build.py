"""What an ``rti.RTISolver`` is built from, once: dimensions, scaling, default bounds, the QP
interface and HPIPM form it takes, the compiled model function, and the buffers that function reads.
"""
from __future__ import annotations

import logging

import casadi as ca
import numpy as np

from . import blas_builds, hpipm_direct, slacks
from ..codegen import compile_library, compiler_available
from .ocp import OCP, SolverOptions, variant_options
from .qp_functions import build_qp_function, build_stage_function

log = logging.getLogger("hil_runtime.nmpc")

# options of casadi's conic plugins (and of the direct binding's HPIPM: QP_DEFAULTS["hpipm"]["hpipm"])
QP_DEFAULTS = {
    "hpipm": {"hpipm": {"mode": "speed_abs", "iter_max": 50}},
    "qrqp": {"print_iter": False, "print_header": False, "print_info": False},
    "osqp": {"osqp": {"verbose": False, "eps_abs": 1e-6, "eps_rel": 1e-6, "polish": True}},
    "daqp": {},
}


def pick_interface(opts: SolverOptions, defaults: dict) -> str:
    """"direct" or "conic" for ``opts.qp_interface`` ("auto": direct where the binding can solve the
    OCP); ValueError with the reasons when "direct" is asked for and cannot be had."""
    want = opts.qp_interface
    if want not in ("auto", "direct", "conic"):
        raise ValueError(f"qp_interface {want!r}: expected auto, direct or conic")
    if want == "conic":
        return "conic"
    reasons = []
    if opts.qp_solver != "hpipm":
        reasons.append(f"qp_solver is {opts.qp_solver}")
    if not opts.codegen:
        reasons.append("codegen is off")
    if opts.qp_fallback:
        reasons.append("a fallback QP solver is configured")
    if not hpipm_direct.available(opts.compiler):
        reasons.append("no compiler or no HPIPM headers/libraries in the casadi package")
    finite = [np.isfinite(defaults[k]).all() for k in ("lbu", "ubu", "lh", "uh")]
    if not all(finite):
        reasons.append("an input or path-constraint bound is infinite")
    if reasons:
        if want == "direct":
            raise ValueError("qp_interface direct not possible: " + "; ".join(reasons))
        return "conic"
    return "direct"


def model_function(ocp: OCP, opts: SolverOptions, interface: str, n_variants: int):
    """(function, backend "codegen" | "casadi", compiled library or None): the stage function
    (direct) or the sparse QP function (conic), compiled where codegen and a compiler allow."""
    fun = (build_stage_function if interface == "direct" else build_qp_function)(ocp, opts)
    backend, library = "casadi", None
    if opts.codegen and compiler_available(opts.compiler):
        try:
            library = compile_library(fun, compiler=opts.compiler, cflags=tuple(opts.cflags),
                                      directory=opts.cache_dir)
            fun = ca.external(fun.name(), str(library))
            backend = "codegen"
        except Exception as exc:  # noqa: BLE001 - any compiler problem -> fall back
            log.warning("codegen failed (%s); using pure casadi", exc)
    if backend == "casadi" and n_variants == 1:
        # SX virtual machine: much faster than MX evaluation; not with integrator variants,
        # whose switch would become if_else over every branch (the stages are SX already)
        fun = fun.expand()
    return fun, backend, library


class RTIBuild:
    """The solver's build: OCP dimensions, scaling and default bounds, the QP interface with its
    condensing and soft slacks, and the model function compiled once (what every QP path reads)."""

    def __init__(self, ocp: OCP, opts: SolverOptions):
        self.ocp, self.opts = ocp, opts
        m = ocp.model
        self.nx, self.nu, self.np, self.nh, self.N = m.nx, m.nu, m.np_, ocp.nh, ocp.N
        self.nw = self.N * (self.nx + self.nu) + self.nx      # QP variables w = [dx_0 du_0 ... dx_N]
        self.defaults = ocp.defaults()
        self.x_scale, self.u_scale = self.defaults["x_scale"], self.defaults["u_scale"]
        self.interface = pick_interface(opts, self.defaults)
        self.n_variants = len(variant_options(opts))
        self.function, self.backend, self.library = model_function(ocp, opts, self.interface, self.n_variants)
        self.soft_slacks = None     # slacks.SoftSlacks the direct QP takes as soft constraints
        self.condensing = "none"
        if self.interface == "direct":
            self.soft_slacks = slacks.find_soft_slacks(ocp) if opts.qp_soft_slacks else None
            nu_qp = self.nu - (self.soft_slacks.n if self.soft_slacks else 0)
            self.condensing = opts.qp_condensing if opts.qp_condensing != "auto" else \
                hpipm_direct.auto_condensing(self.N, nu_qp, blas_builds.selected().target)
        self._log()

    def _log(self) -> None:
        why = "" if self.backend == "codegen" else (" (codegen disabled)" if not self.opts.codegen else
                                                      " (no compiler or compile failed)")
        log.info("NMPC %s N=%d: model functions via %s%s, QP %s (%s%s)", self.ocp.model.name, self.N, self.backend,
                 why, self.opts.qp_solver, self.interface,
                 f", {self.condensing} condensing" if self.interface == "direct" else "")


class HorizonBuffers:
    """The model function's inputs as numpy buffers in ``QP_INPUTS`` order: trajectories X (nx, N+1),
    U (nu, N), P (np, N+1), the measured state x0, the bounds per stage and the integrator variant;
    every QP path reads and updates them in place."""

    def __init__(self, build: RTIBuild):
        nx, nu, N, d = build.nx, build.nu, build.N, build.defaults
        self.X = np.zeros((nx, N + 1), order="F")
        self.U = np.zeros((nu, N), order="F")
        self.P = np.zeros((build.np, N + 1), order="F")
        self.x0 = np.zeros(nx)
        self.LBU = np.asfortranarray(np.tile(d["lbu"][:, None], (1, N)))
        self.UBU = np.asfortranarray(np.tile(d["ubu"][:, None], (1, N)))
        self.LBX = np.asfortranarray(np.tile(d["lbx"][:, None], (1, N + 1)))
        self.UBX = np.asfortranarray(np.tile(d["ubx"][:, None], (1, N + 1)))
        self.LH = np.asfortranarray(np.tile(d["lh"][:, None], (1, N)))
        self.UH = np.asfortranarray(np.tile(d["uh"][:, None], (1, N)))
        self.variant = np.zeros(1)

    @property
    def inputs(self) -> list[np.ndarray]:
        """The buffers in the model function's input order (``QP_INPUTS``)."""
        return [self.X, self.U, self.P, self.x0, self.LBU, self.UBU, self.LBX, self.UBX, self.LH, self.UH,
                self.variant]


__all__ = ["QP_DEFAULTS", "HorizonBuffers", "RTIBuild", "model_function", "pick_interface"]
