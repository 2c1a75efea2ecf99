"""The RTI's QP through casadi's conic interface: the model function writes one sparse QP, any conic
plugin solves it (the pure-casadi path, and the only one with a fallback QP solver).
"""
from __future__ import annotations

import math

import casadi as ca
import numpy as np

from ..codegen import bind_function_buffer
from .qp_common import MatrixShift, ScaledStep, TickResult
from .rti_build import QP_DEFAULTS, HorizonBuffers, RTIBuild


def merge(a: dict, b: dict) -> dict:
    """``a`` updated by ``b``, nested dicts merged key by key."""
    out = dict(a)
    for k, v in b.items():
        out[k] = merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _wrapped(solver: ca.Function, plugin: str) -> ca.Function:
    """``solver`` in an MX function that also returns the primal violation of the QP's own constraints
    ("viol"): its stats lack the conic's status, and the wrapper's buffer gives fresh solutions."""
    ins = [ca.MX.sym(n, solver.sparsity_in(i)) for i, n in enumerate(solver.name_in())]
    sol = solver.call(dict(zip(solver.name_in(), ins)))
    xs = sol["x"]
    h_, g_, a_, lba_, uba_, lbx_, ubx_ = ins[:7]
    ax = ca.mtimes(a_, xs)
    viol = ca.mmax(ca.vertcat(lba_ - ax, ax - uba_, lbx_ - xs, xs - ubx_, 0))
    # every output kept: hpipm writes all of them unconditionally
    return ca.Function(f"qpw_{plugin}", ins, [sol[n] for n in solver.name_out()] + [viol],
                       solver.name_in(), solver.name_out() + ["viol"])


class ConicPlugin:
    """One casadi conic QP solver (``plugin``) bound to the sparse QP's buffers ``sources``
    ({conic input name: array}; the rest zero)."""

    def __init__(self, plugin: str, build: RTIBuild, sparsity: dict, sources: dict):
        opts = merge({"error_on_fail": False}, QP_DEFAULTS.get(plugin, {}))
        if plugin == "hpipm":
            N = build.N
            opts.update({"N": N, "nx": [build.nx] * (N + 1), "nu": [build.nu] * N + [0],
                         "ng": [build.nh] * N + [0]})
        opts = merge(opts, build.opts.qp_options if plugin == build.opts.qp_solver else {})
        self.solver = ca.conic(f"qp_{plugin}", plugin, sparsity, opts)
        self.wrap = wrap = _wrapped(self.solver, plugin)
        self.buf, self.eval = wrap.buffer()
        self.keep = []
        for i, n in enumerate(wrap.name_in()):
            arr = sources.get(n, np.zeros(wrap.nnz_in(i)))
            self.keep.append(arr)
            self.buf.set_arg(i, memoryview(arr))
        self.res = {n: np.zeros(wrap.nnz_out(i)) for i, n in enumerate(wrap.name_out())}
        for i, n in enumerate(wrap.name_out()):
            self.buf.set_res(i, memoryview(self.res[n]))


class ConicQpPath:
    """casadi's conic interface: the QP function writes the sparse QP's nonzeros, the configured plugin
    solves it (the fallback plugin in the same tick if it fails), the step is applied to X and U."""
    fused = False
    hpipm = None

    def __init__(self, build: RTIBuild, buffers: HorizonBuffers):
        fun = build.function
        self.opts = build.opts
        outs = [np.zeros(fun.nnz_out(i)) for i in range(fun.n_out())]      # the sparse QP's nonzeros
        self.buf, self.eval = bind_function_buffer(fun, buffers.inputs, outs)
        self.w = np.zeros(build.nw)             # the conic's initial guess: zero, set before each solve
        lam_x, lam_a = np.zeros(build.nw), np.zeros(fun.size1_out("lba"))
        self._sources = {**dict(zip(("h", "g", "a", "lba", "uba", "lbx", "ubx"), outs)), "x0": self.w,
                         "lam_x0": lam_x, "lam_a0": lam_a}
        self.g, self.Anz, self.lba = outs[1], outs[2], outs[3]
        self._sparsity = {"h": fun.sparsity_out("H"), "a": fun.sparsity_out("A")}
        self._build = build
        self._plugins = {}
        self.step = ScaledStep(build, buffers)
        self.shifter = MatrixShift(buffers, build.N)
        self.injected_failures = 0
        self.plugin(self.opts.qp_solver)

    def plugin(self, name: str) -> ConicPlugin:
        """The conic solver ``name`` on this QP, built on first use."""
        if name not in self._plugins:
            self._plugins[name] = ConicPlugin(name, self._build, self._sparsity, self._sources)
        return self._plugins[name]

    def _solve(self, name: str):
        """(ok, dw (scaled step), max constraint violation) of one QP solve by plugin ``name``."""
        p = self.plugin(name)
        self.w[:] = 0.0
        p.eval()
        viol = float(p.res["viol"][0])
        return viol < self.opts.qp_feas_tol and np.isfinite(p.res["x"]).all(), p.res["x"], viol

    def _nan_in_qp(self) -> bool:
        """A non-finite linearisation (gaps, sensitivities, gradient; one sum per array); the gaps sit in
        lba next to possibly infinite path-constraint bounds, so lba is checked for NaN only."""
        if np.isnan(self.lba).any():
            return True
        return not math.isfinite(self.g.sum() + self.Anz.sum())

    def run(self) -> TickResult:
        """Evaluate, check, solve (fallback on failure), apply the step where it is good."""
        self.eval()
        if self._nan_in_qp():   # the model diverged on some stage: no QP solver can use this
            return TickResult(False, float("nan"), "none", None)
        if self.injected_failures > 0:    # test hook: after the model check, so the QP path runs
            self.injected_failures -= 1
            self.g[0] = np.nan
        used = self.opts.qp_solver
        ok, dw, viol = self._solve(used)
        if not ok and self.opts.qp_fallback:
            used = self.opts.qp_fallback
            ok, dw, viol = self._solve(used)
        if ok:
            self.step.apply(dw)
        return TickResult(ok, viol, used, None)

    def shift(self, key: float) -> None:
        self.shifter.shift(key)

    def describe(self) -> dict:
        return {}


__all__ = ["ConicPlugin", "ConicQpPath", "merge"]
