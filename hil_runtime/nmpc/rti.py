"""Real-time iteration (one Gauss-Newton SQP step per tick) for an ``ocp.OCP``.

``RTISolver`` joins three parts made once at construction: the build (``rti_build.RTIBuild``:
dimensions, scaling, default bounds, the compiled model function), the buffers that function reads
(``rti_build.HorizonBuffers``: X, U, P, x0, bounds, integrator variant) and one QP path picked by
``SolverOptions.qp_interface``: ``conic_path.ConicQpPath`` (casadi's conic plugins),
``direct_path.DirectQpPath`` (HPIPM on the stage blocks) or ``direct_path.DirectTickPath`` (the same
with the compiled model, the whole tick one C call). Per tick: ``shift(dt)``, then ``step(x0)``.

Failure handling: a QP that reports failure or returns non-finite numbers leaves the shifted
warm start in place; such ticks return SOLVER_FAILED until ``SolverOptions.fallback_after``
failures in a row, then SOLVER_FALLBACK; the next good solve returns SOLVER_OK (``fail_count``,
``record_failure``, ``reset_failures``). ``inject_failure(n)`` makes the next
n solves see NaN in the QP gradient (the real detection path runs, for tests).
"""
from __future__ import annotations

import time

import numpy as np

from . import SOLVER_FAILED, SOLVER_FALLBACK, SOLVER_OK
from .conic_path import ConicQpPath
from .direct_path import DirectQpPath, DirectTickPath
from .ocp import OCP, SolverOptions, discretize, variant_options
from .qp_common import QpPath
from .qp_functions import QP_INPUTS, STAGE_OUTPUTS, build_qp_function, build_stage_function
from .rti_build import HorizonBuffers, RTIBuild


def _index(names, n: int, what: str) -> dict:
    """{name: row}; empty when the model gives no names (named access then raises)."""
    names = tuple(names or ())
    if names and len(names) != n:
        raise ValueError(f"{what}: {len(names)} names for {n} rows")
    return {name: i for i, name in enumerate(names)}


def _lookup(index: dict, name: str, what: str) -> int:
    try:
        return index[name]
    except KeyError:
        raise KeyError(f"no {what} {name!r}; expected one of {', '.join(index) or '(no names given)'}") from None


def make_path(build: RTIBuild, buffers: HorizonBuffers) -> QpPath:
    """The QP path of ``build``: conic, direct with the model from Python, or the direct tick."""
    if build.interface != "direct":
        return ConicQpPath(build, buffers)
    return DirectTickPath(build, buffers) if build.library is not None else DirectQpPath(build, buffers)


def _from(part: str, name: str, doc: str) -> property:
    """A read-only attribute ``name`` of the solver's ``part`` ("build" or "buffers")."""
    return property(lambda self: getattr(getattr(self, part), name), doc=doc)


class RTISolver:
    """Real-time iteration solver for one OCP. Trajectories: X (nx, N+1), U (nu, N), P (np, N+1);
    ``qp_interface`` says which QP path solves ("direct": HPIPM binding, "conic": casadi's conic)."""

    def __init__(self, ocp: OCP, opts: SolverOptions | None = None):
        self.build = RTIBuild(ocp, opts or SolverOptions())
        self.buffers = HorizonBuffers(self.build)
        self._path = make_path(self.build, self.buffers)
        self.last_info = {}
        self._fail_count = 0
        self._phi = None                # discretised model for rollouts (built on first use)
        self.stage_inputs = None        # the StageInputs each tick runs first (bind_stage_inputs), None: none
        # named rows of X / U / P and of the h bounds, from the model's and the OCP's names
        m, b = ocp.model, self.build
        self.ix, self.iu, self.ip = (_index(names, n, what) for names, n, what in
                                     ((m.x_names, b.nx, "x_names"), (m.u_names, b.nu, "u_names"),
                                      (m.p_names, b.np, "p_names")))
        self.ih = _index(ocp.h_names, b.nh, "h_names")

    # ---- named access ---------------------------------------------------------------------
    def param(self, name: str) -> np.ndarray:
        """Row of P (per-stage parameter ``name`` of the model's p_names; a writable view)."""
        return self.buffers.P[_lookup(self.ip, name, "parameter")]

    def state(self, name: str) -> np.ndarray:
        """Row of X (predicted state ``name``; a writable view)."""
        return self.buffers.X[_lookup(self.ix, name, "state")]

    def input(self, name: str) -> np.ndarray:
        """Row of U (input ``name``; a writable view)."""
        return self.buffers.U[_lookup(self.iu, name, "input")]

    def input_bounds(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(LBU row, UBU row) of input ``name`` (writable views)."""
        i = _lookup(self.iu, name, "input")
        return self.buffers.LBU[i], self.buffers.UBU[i]

    def h_bounds(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(LH row, UH row) of path constraint ``name`` (the OCP's h_names; writable views)."""
        i = _lookup(self.ih, name, "constraint")
        return self.buffers.LH[i], self.buffers.UH[i]

    def describe(self) -> dict:
        """How this solver computes (for run summaries): model functions, QP path, condensing, HPIPM build."""
        b = self.build
        return {"model_functions": b.backend, "qp_solver": b.opts.qp_solver, "qp_interface": b.interface,
                "horizon_steps": b.N, **self._path.describe()}

    # ---- failure policy -------------------------------------------------------------------
    @property
    def fail_count(self) -> int:
        """Failed solves in a row."""
        return self._fail_count

    def record_failure(self) -> int:
        """Count one failed solve (also one the caller detected); SOLVER_FAILED or SOLVER_FALLBACK."""
        self._fail_count += 1
        return SOLVER_FAILED if self._fail_count < max(1, self.build.opts.fallback_after) else SOLVER_FALLBACK

    def reset_failures(self) -> None:
        self._fail_count = 0

    def inject_failure(self, n: int = 1):
        """Test hook: the next ``n`` solves get NaN in the QP gradient (after the check for NaN
        from the model, so the QP solver and its failure detection run)."""
        self._path.injected_failures = n

    # ---- the direct interface's stage blocks ------------------------------------------------
    def _stages(self, what: str):
        if self._path.hpipm is None:
            raise ValueError(f"{what}: the solver uses casadi's conic interface, it has no stage blocks")
        return self._path.hpipm

    def direct_qp(self, condensing: str = "none", cond_stages: int = 0, eliminate_x0: bool = True,
                  options: dict | None = None, build=None, soft: bool = False):
        """A new HPIPM QP of this OCP bound to copies of the last step's stage blocks (direct interface):
        (HpipmOcpQp, {name: bound block}, dw), to compare QP forms, options and builds on one QP;
        ``options`` replace the solver's HPIPM options, ``build`` is a ``blas_builds.BlasBuild``
        (default: the selected one), ``soft`` takes the OCP's pure slack inputs as soft constraints."""
        return self._stages("direct_qp").copied_qp(condensing, cond_stages, eliminate_x0, options, build, soft)

    def stage_blocks(self, copy: bool = False) -> dict:
        """The QP of the last step as stage blocks {STAGE_OUTPUTS name: array} (direct interface;
        views into the engine's buffers unless ``copy``)."""
        return self._stages("stage_blocks").stage_blocks(copy)

    @property
    def _direct(self):
        """The direct interface's HpipmOcpQp (None on the conic interface)."""
        return self._path.hpipm.qp if self._path.hpipm is not None else None

    @property
    def _fused(self) -> bool:
        """Whether a tick is one C call (direct interface with the compiled model)."""
        return self._path.fused

    def bind_predictor(self, library, name: str, inputs: list, x_pred, x_meas, x_lo, x_hi) -> bool:
        """Run the compiled state predictor ``name`` of ``library`` (casadi's calling convention) first in every
        fused tick: x0 = its output ``x_pred`` clipped to [x_lo, x_hi] (``x_meas`` where not finite), in place
        of the x0 given to ``step``. Returns False (nothing bound) where the tick is not one C call: the caller
        then predicts x0 itself."""
        if not self._fused:
            return False
        self._path.bind_pre(library, name, inputs, x_pred, self.buffers.x0, x_meas, x_lo, x_hi)
        return True

    def bind_stage_inputs(self, inputs) -> bool:
        """Run ``inputs`` (a ``stage_inputs.StageInputs``: the controller's per-tick arithmetic into P and the
        bounds) first in every fused tick, before the predictor and the model. Returns False (nothing bound)
        where the tick is not one C call or the function is not compiled: the caller then runs ``inputs.run()``
        itself before ``step``."""
        if not self._fused or (inputs.function is not None and inputs.library is None):
            return False
        name = inputs.function.name() if inputs.function is not None else ""
        self._path.bind_inputs(inputs.library, name, inputs.inputs, inputs.outputs, inputs.copies)
        self.stage_inputs = inputs
        return True

    # ---- per tick ---------------------------------------------------------------------------
    def set_bounds(self, lbu=None, ubu=None, lbx=None, ubx=None, lh=None, uh=None):
        """Set bounds; each a vector (all stages) or an array with one column per stage."""
        f = self.buffers
        for arr, val in ((f.LBU, lbu), (f.UBU, ubu), (f.LBX, lbx), (f.UBX, ubx), (f.LH, lh), (f.UH, uh)):
            if val is not None:
                v = np.asarray(val, float)
                arr[...] = v[:, None] if v.ndim == 1 else v

    def init_trajectory(self, x0, u=None, rollout: bool = False):
        """Cold start: U = u (vector or (nu, N)); X = x0 on every node, or with ``rollout`` the
        model simulated from x0 (``rollout``: no gaps, a better first linearisation)."""
        if rollout:
            self.rollout(x0, u)
        else:
            self.buffers.X[...] = np.asarray(x0, float)[:, None]
            if u is not None:
                u = np.asarray(u, float)
                self.buffers.U[...] = u[:, None] if u.ndim == 1 else u
        self.reset_failures()

    def rollout(self, x0, u=None):
        """X simulated from x0 with the model under U (set to u first: vector or (nu, N)) and the
        current P; a non-finite step holds the previous node's state."""
        X, U, P = self.buffers.X, self.buffers.U, self.buffers.P
        if u is not None:
            u = np.asarray(u, float)
            U[...] = u[:, None] if u.ndim == 1 else u
        if self._phi is None:
            self._phi = discretize(self.build.ocp.model, self.build.ocp.Ts, self.build.opts).expand()
        X[:, 0] = x0
        for k in range(self.build.N):
            xn = np.asarray(self._phi(X[:, k], U[:, k], P[:, k])).ravel()
            X[:, k + 1] = xn if np.isfinite(xn).all() else X[:, k]

    def shift(self, dt: float):
        """Move the warm start forward by dt [s] (any dt >= 0): X linearly interpolated in time
        between nodes, U piecewise constant, the end held; dt = T_s is the classic shift."""
        self._path.shift(round(dt / self.build.ocp.Ts, 9))

    @property
    def variant(self) -> np.ndarray:
        """The integrator variant buffer (1 element) the compiled functions read."""
        return self.buffers.variant

    def set_variant(self, index: int) -> None:
        """Integrator variant of the next steps: an index into ``ocp.variant_options(opts)`` (0 = ``integrator`` with
        ``substeps``, i = ``substep_variants[i-1]``)."""
        if not 0 <= index < self.build.n_variants:
            raise ValueError(f"integrator variant {index}: expected 0..{self.build.n_variants - 1}")
        self.buffers.variant[0] = index

    def step(self, x0, retry_variant=None) -> int:
        """One RTI: linearise at (X, U), solve one QP, update. Returns a SOLVER_* code. With a bound predictor
        (``bind_predictor``) the tick replaces ``x0`` by its prediction. ``retry_variant`` (an index, or a
        1-element array read after the tick, which the stage inputs may write): where the QP fails, the tick
        runs again with that integrator variant (X, U are kept on a failure), and only its result counts."""
        t0 = time.perf_counter()
        self.buffers.x0[:] = x0
        r = self._path.run()
        if not r.ok and retry_variant is not None:
            if not isinstance(retry_variant, int):
                retry_variant = int(retry_variant[0])
            if retry_variant != self.buffers.variant[0]:
                self.set_variant(retry_variant)
                self.buffers.x0[:] = x0
                r = self._path.run()
        if r.ok:
            self.reset_failures()
            status = SOLVER_OK
        else:
            status = self.record_failure()
        self.last_info = {"qp_violation": r.violation, "qp_solver": r.solver, "qp_ok": float(r.ok),
                          "solve_time_s": time.perf_counter() - t0}
        if r.iterations is not None:
            self.last_info["qp_iterations"] = r.iterations
        return status

    # ---- the build's and the buffers' attributes ---------------------------------------------
    ocp = _from("build", "ocp", "The OCP solved.")
    opts = _from("build", "opts", "The SolverOptions.")
    nx = _from("build", "nx", "States.")
    nu = _from("build", "nu", "Inputs.")
    np = _from("build", "np", "Parameters per stage.")
    nh = _from("build", "nh", "Path-constraint rows.")
    N = _from("build", "N", "Shooting intervals.")
    nw = _from("build", "nw", "Variables of the QP w = [dx_0 du_0 ... dx_N].")
    x_scale = _from("build", "x_scale", "Typical state magnitudes the QP is scaled by (units of x).")
    u_scale = _from("build", "u_scale", "Typical input magnitudes the QP is scaled by (units of u).")
    n_variants = _from("build", "n_variants", "Integrator variants selectable per tick.")
    backend = _from("build", "backend", 'Model functions via "codegen" (compiled C) or "casadi".')
    qp_interface = _from("build", "interface", 'The QP path: "direct" (HPIPM binding) or "conic" (casadi).')
    condensing = _from("build", "condensing", 'HPIPM condensing of the direct QP ("none" on conic).')
    soft_slacks = _from("build", "soft_slacks", "slacks.SoftSlacks the direct QP takes as soft constraints.")
    qp_data = _from("build", "function", "The model function (stage blocks or sparse QP, compiled or casadi).")
    X = _from("buffers", "X", "Predicted states (nx, N+1), written in place.")
    U = _from("buffers", "U", "Planned inputs (nu, N), written in place.")
    P = _from("buffers", "P", "Per-stage parameters (np, N+1), written in place.")
    x0 = _from("buffers", "x0", "The measured state of the last step.")
    LBU = _from("buffers", "LBU", "Input lower bounds (nu, N).")
    UBU = _from("buffers", "UBU", "Input upper bounds (nu, N).")
    LBX = _from("buffers", "LBX", "State lower bounds (nx, N+1), stages 1..N.")
    UBX = _from("buffers", "UBX", "State upper bounds (nx, N+1), stages 1..N.")
    LH = _from("buffers", "LH", "Path-constraint lower bounds (nh, N).")
    UH = _from("buffers", "UH", "Path-constraint upper bounds (nh, N).")


__all__ = ["QP_INPUTS", "RTISolver", "STAGE_OUTPUTS", "build_qp_function", "build_stage_function", "make_path",
           "variant_options"]
