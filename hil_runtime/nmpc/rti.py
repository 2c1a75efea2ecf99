"""Real-time iteration (one Gauss-Newton SQP step per tick) for an ``ocp.OCP``.

Per tick: shift the previous solution (``shift``), then ``step(x0)`` makes ONE call of the
fused casadi function ``qp_data`` (linearisations of all stages, residuals, constraint values
and bounds, already in the QP layout) and ONE call of the casadi conic QP solver, both through
preallocated numpy buffers (``Function.buffer``), and applies the full step.

QP layout (what casadi's hpipm plugin needs): variables w = [dx_0 du_0 dx_1 du_1 ... dx_N]
(scaled by x_scale / u_scale), rows [gap_0 lincon_0 gap_1 lincon_1 ... gap_{N-1} lincon_{N-1}],
gap_n: A_n dx_n + B_n du_n - dx_{n+1} = -(phi(x_n, u_n, p_n) - x_{n+1}), lincon_n the
linearised h(x_n, u_n, p_n). x_0 enters as the bound dx_0 = x0 - X_0.

Failure handling: a QP that reports failure or returns non-finite numbers leaves the shifted
warm start in place; such ticks return SOLVER_FAILED until ``SolverOptions.fallback_after``
failures in a row, then SOLVER_FALLBACK; the next good solve returns SOLVER_OK (``fail_count``,
``record_failure``, ``reset_failures``). ``inject_failure(n)`` makes the next
n solves see NaN in the QP gradient (the real detection path runs, for tests).
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import replace

import casadi as ca
import numpy as np

from . import SOLVER_FAILED, SOLVER_FALLBACK, SOLVER_OK, blas_builds, hpipm_direct, slacks
from ..codegen import compile_library, compiler_available
from .ocp import OCP, SolverOptions, discretize, discretize_with_jacobian

log = logging.getLogger("hil_runtime.nmpc")

_QP_DEFAULTS = {
    "hpipm": {"hpipm": {"mode": "speed_abs", "iter_max": 50}},
    "qrqp": {"print_iter": False, "print_header": False, "print_info": False},
    "osqp": {"osqp": {"verbose": False, "eps_abs": 1e-6, "eps_rel": 1e-6, "polish": True}},
    "daqp": {},
}


def _merge(a: dict, b: dict) -> dict:
    out = dict(a)
    for k, v in b.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


STAGE_OUTPUTS = ("Hs", "HN", "gs", "gN", "Gs", "gaps", "Cs", "lcs", "ucs", "lbs", "ubs", "lbN", "ubN")
QP_INPUTS = ("X", "U", "P", "x0", "LBU", "UBU", "LBX", "UBX", "LH", "UH", "variant")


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


def substep_counts(opts: SolverOptions) -> list[int]:
    """Integrator substeps per shooting interval of each variant: [substeps, *substep_variants]."""
    out = [int(opts.substeps)]
    for n in opts.substep_variants:
        if int(n) < 1:
            raise ValueError(f"substep_variants: {n} is not >= 1")
        out.append(int(n))
    return out


def build_stage_function(ocp: OCP, opts: SolverOptions) -> ca.Function:
    """The fused function: (X, U, P, x0, LBU, UBU, LBX, UBX, LH, UH, variant) -> the scaled QP as dense
    stage blocks (``STAGE_OUTPUTS``; the layout hpipm_ocp_qp.c documents): per stage n < N the
    Gauss-Newton Hessian and gradient over z = [dx; du], the dynamics [A B] and gap, the
    linearised h as [C D] with its bounds, the box bounds of z; the terminal Hessian, gradient
    and state bounds. ``variant`` (a number, 0 = ``opts.substeps``, i = ``opts.substep_variants[i-1]``)
    picks the integrator step of this evaluation."""
    m = ocp.model
    nx, nu, npar, nh, N = m.nx, m.nu, m.np_, ocp.nh, ocp.N
    d = ocp.defaults()
    sx, su, sh = d["x_scale"], d["u_scale"], d["h_scale"]
    Sz = ca.DM(np.diag(np.concatenate([sx, su])))
    x, u, p = m.x, m.u, m.p
    z = ca.vertcat(x, u)
    xn = ca.SX.sym("xn", nx)
    lbz, ubz = ca.SX.sym("lbz", nx + nu), ca.SX.sym("ubz", nx + nu)
    lh, uh = ca.SX.sym("lh", nh), ca.SX.sym("uh", nh)
    # stage: dynamics gap, Gauss-Newton cost, linearised h, bounds (all scaled)
    r = ocp.residual
    Jr = ca.jacobian(r, z) @ Sz
    W = ca.diag(ca.DM(np.asarray(ocp.weights, float)))
    Hk = ca.densify(Jr.T @ W @ Jr + opts.hessian_reg * ca.SX.eye(nx + nu))
    gk = Jr.T @ W @ r
    if nh:
        Ck = ca.diag(ca.DM(1.0 / sh)) @ ca.jacobian(ocp.h, z) @ Sz
        hk = ocp.h / sh
        lck, uck = lh / sh - hk, uh / sh - hk
    else:
        Ck, lck, uck = ca.SX(0, nx + nu), ca.SX(0, 1), ca.SX(0, 1)
    zsc = np.concatenate([sx, su])
    lbk, ubk = (lbz - z) / zsc, (ubz - z) / zsc
    stages = []
    for n_sub in substep_counts(opts):
        phi, Jphi = discretize_with_jacobian(m, ocp.Ts, replace(opts, substeps=n_sub))(x, u, p)
        G = ca.diag(ca.DM(1.0 / sx)) @ Jphi @ Sz
        gap = (phi - xn) / sx
        stages.append(ca.Function(f"stage_{n_sub}", [x, u, p, xn, lbz, ubz, lh, uh],
                                  [Hk, gk, ca.densify(G), gap, ca.densify(Ck), lck, uck, lbk, ubk]))
    # integrator variant per tick: a switch (only the selected branch runs), index 0 = the finest
    stage = ca.Function.conditional("stage_sw", stages, stages[0]) if len(stages) > 1 else None
    # terminal
    if ocp.residual_e is not None:
        Jre = ca.jacobian(ocp.residual_e, x) @ ca.diag(ca.DM(sx))
        We = ca.diag(ca.DM(np.asarray(ocp.weights_e, float)))
        HN = ca.densify(Jre.T @ We @ Jre + opts.hessian_reg * ca.SX.eye(nx))
        gN = Jre.T @ We @ ocp.residual_e
    else:
        HN, gN = opts.hessian_reg * ca.SX.eye(nx), ca.SX.zeros(nx)
    lbN, ubN = ca.SX.sym("lbN", nx), ca.SX.sym("ubN", nx)
    term = ca.Function("term", [x, p, lbN, ubN], [ca.densify(HN), gN, (lbN - x) / sx, (ubN - x) / sx])

    # MX assembly over the horizon: the stage function runs N times in a loop (map)
    X, U, P = ca.MX.sym("X", nx, N + 1), ca.MX.sym("U", nu, N), ca.MX.sym("P", npar, N + 1)
    x0 = ca.MX.sym("x0", nx)
    LBU, UBU = ca.MX.sym("LBU", nu, N), ca.MX.sym("UBU", nu, N)
    LBX, UBX = ca.MX.sym("LBX", nx, N + 1), ca.MX.sym("UBX", nx, N + 1)
    LH, UH = ca.MX.sym("LH", nh, N), ca.MX.sym("UH", nh, N)
    iv = ca.MX.sym("variant")
    LBZ = ca.vertcat(ca.horzcat(x0, LBX[:, 1:N]), LBU)
    UBZ = ca.vertcat(ca.horzcat(x0, UBX[:, 1:N]), UBU)
    args = (X[:, :N], U, P[:, :N], X[:, 1:], LBZ, UBZ, LH, UH)
    if stage is None:
        Hs, gs, Gs, gaps, Cs, lcs, ucs, lbs, ubs = stages[0].map(N)(*args)
    else:
        Hs, gs, Gs, gaps, Cs, lcs, ucs, lbs, ubs = stage.map(N)(ca.repmat(iv, 1, N), *args)
    HN_, gN_, lbN_, ubN_ = term(X[:, N], P[:, N], LBX[:, N], UBX[:, N])
    outs = [Hs, HN_, gs, gN_, Gs, gaps, Cs, lcs, ucs, lbs, ubs, lbN_, ubN_]
    return ca.Function("qp_stages", [X, U, P, x0, LBU, UBU, LBX, UBX, LH, UH, iv], [ca.densify(o) for o in outs],
                       list(QP_INPUTS), list(STAGE_OUTPUTS))


def build_qp_function(ocp: OCP, opts: SolverOptions) -> ca.Function:
    """The stage blocks assembled into one sparse QP for casadi's conic interface:
    (X, U, P, x0, LBU, UBU, LBX, UBX, LH, UH) -> (H, g, A, lba, uba, lbw, ubw), variables
    w = [dx_0 du_0 ... dx_N], rows [gap_0 lincon_0 ... gap_{N-1} lincon_{N-1}]."""
    m = ocp.model
    nx, nu, nh, N = m.nx, m.nu, ocp.nh, ocp.N
    stages = build_stage_function(ocp, opts)
    ins = [ca.MX.sym(n, stages.sparsity_in(i)) for i, n in enumerate(QP_INPUTS)]
    Hs, HN_, gs, gN_, Gs, gaps, Cs, lcs, ucs, lbs, ubs, lbN_, ubN_ = stages(*ins)
    nz = nx + nu
    H = ca.diagcat(*ca.horzsplit(Hs, nz), HN_)
    g = ca.vertcat(ca.vec(gs), gN_)
    lbw = ca.vertcat(ca.vec(lbs), lbN_)
    ubw = ca.vertcat(ca.vec(ubs), ubN_)
    nw = N * nz + nx
    minusI = ca.MX(-ca.DM.eye(nx))
    rows, lba, uba = [], [], []
    for k in range(N):
        Gk = Gs[:, k * nz:(k + 1) * nz]
        left = k * nz
        rows.append(ca.horzcat(ca.MX(nx, left), Gk, minusI, ca.MX(nx, nw - left - nz - nx)))
        lba.append(-gaps[:, k])
        uba.append(-gaps[:, k])
        if nh:
            Ck_ = Cs[:, k * nz:(k + 1) * nz]
            rows.append(ca.horzcat(ca.MX(nh, left), Ck_, ca.MX(nh, nw - left - nz)))
            lba.append(lcs[:, k])
            uba.append(ucs[:, k])
    A = ca.vertcat(*rows)
    return ca.Function("qp_data", ins,
                       [H, ca.densify(g), A, ca.densify(ca.vertcat(*lba)), ca.densify(ca.vertcat(*uba)),
                        ca.densify(lbw), ca.densify(ubw)],
                       list(QP_INPUTS), ["H", "g", "A", "lba", "uba", "lbw", "ubw"])


class RTISolver:
    """Real-time iteration solver for one OCP. Trajectories: X (nx, N+1), U (nu, N), P (np, N+1).

    Two QP paths, the same maths: ``direct`` (qp_solver hpipm, codegen on and a compiler
    present): the compiled stage function writes the stage blocks, HPIPM solves them through
    ``hpipm_direct`` with its memory created once; ``conic``: the stage blocks assembled into
    one sparse QP for casadi's conic plugin (any plugin, the pure-casadi fallback).
    ``SolverOptions.qp_interface`` picks ("auto": direct when possible)."""

    def __init__(self, ocp: OCP, opts: SolverOptions | None = None):
        self.ocp, self.opts = ocp, opts or SolverOptions()
        m = ocp.model
        self.nx, self.nu, self.np, self.nh, self.N = m.nx, m.nu, m.np_, ocp.nh, ocp.N
        nx, nu, N = self.nx, self.nu, self.N
        d = ocp.defaults()
        self.x_scale, self.u_scale = d["x_scale"], d["u_scale"]
        self.qp_interface = self._pick_interface(d)
        self.n_variants = len(substep_counts(self.opts))
        fun = (build_stage_function if self.qp_interface == "direct" else build_qp_function)(ocp, self.opts)
        self.backend = "casadi"
        self._library = None        # the compiled model function's .so (the direct tick calls it from C)
        if self.opts.codegen and compiler_available(self.opts.compiler):
            try:
                self._library = compile_library(fun, compiler=self.opts.compiler, cflags=tuple(self.opts.cflags),
                                                directory=self.opts.cache_dir)
                fun = ca.external(fun.name(), str(self._library))
                self.backend = "codegen"
            except Exception as exc:  # noqa: BLE001 - any compiler problem -> fall back
                log.warning("codegen failed (%s); using pure casadi", exc)
        if self.backend == "casadi" and self.n_variants == 1:
            # SX virtual machine: much faster than MX evaluation; not with integrator variants,
            # whose switch would become if_else over every branch (the stages are SX already)
            fun = fun.expand()
        why = "" if self.backend == "codegen" else (" (codegen disabled)" if not self.opts.codegen else
                                                      " (no compiler or compile failed)")
        self.condensing = "none"
        self.soft_slacks = None     # slacks.SoftSlacks the direct QP takes as soft constraints
        if self.qp_interface == "direct":
            self.soft_slacks = slacks.find_soft_slacks(ocp) if self.opts.qp_soft_slacks else None
            want = self.opts.qp_condensing
            nu_qp = nu - (self.soft_slacks.n if self.soft_slacks else 0)
            self.condensing = want if want != "auto" else hpipm_direct.auto_condensing(
                N, nu_qp, blas_builds.selected().target)
        log.info("NMPC %s N=%d: model functions via %s%s, QP %s (%s%s)", m.name, N, self.backend, why,
                 self.opts.qp_solver, self.qp_interface,
                 f", {self.condensing} condensing" if self.qp_interface == "direct" else "")
        self.qp_data = fun
        # numpy buffers: inputs
        self.X = np.zeros((nx, N + 1), order="F")
        self.U = np.zeros((nu, N), order="F")
        self.P = np.zeros((self.np, N + 1), order="F")
        self.x0 = np.zeros(nx)
        self.LBU = np.asfortranarray(np.tile(d["lbu"][:, None], (1, N)))
        self.UBU = np.asfortranarray(np.tile(d["ubu"][:, None], (1, N)))
        self.LBX = np.asfortranarray(np.tile(d["lbx"][:, None], (1, N + 1)))
        self.UBX = np.asfortranarray(np.tile(d["ubx"][:, None], (1, N + 1)))
        self.LH = np.asfortranarray(np.tile(d["lh"][:, None], (1, N)))
        self.UH = np.asfortranarray(np.tile(d["uh"][:, None], (1, N)))
        self._variant = np.zeros(1)
        self._ins = [self.X, self.U, self.P, self.x0, self.LBU, self.UBU, self.LBX, self.UBX, self.LH, self.UH,
                     self._variant]
        # outputs = QP data (dense stage blocks, or the sparse QP's nonzeros)
        self._outs = [np.zeros(fun.size_out(i), order="F") if self.qp_interface == "direct"
                      else np.zeros(fun.nnz_out(i)) for i in range(fun.n_out())]
        self._buf, self._eval = fun.buffer()
        for i, a in enumerate(self._ins):
            self._buf.set_arg(i, memoryview(a.reshape(-1, order="F") if a.size else a))
        for i, a in enumerate(self._outs):
            self._buf.set_res(i, memoryview(a.reshape(-1, order="F") if a.size else a))
        nz = nx + nu
        self.nw = N * nz + nx
        self.w = np.zeros(self.nw)
        self._qps = {}
        if self.qp_interface == "direct":
            self._stage = dict(zip(STAGE_OUTPUTS, self._outs))
            self._dw = np.zeros(self.nw)
            self._direct = self._make_direct()
        else:
            self.Hnz, self.g, self.Anz, self.lba, self.uba, self.lbw, self.ubw = self._outs
            self._lam_x, self._lam_a = np.zeros(self.nw), np.zeros(fun.size1_out("lba"))
            self._qp_sp = {"h": fun.sparsity_out("H"), "a": fun.sparsity_out("A")}
            self._make_qp(self.opts.qp_solver)
        self._sx, self._su = self.x_scale[:, None], self.u_scale[:, None]
        self._fused = False         # one C call per tick: model, checks, QP, step (direct + compiled)
        if self.qp_interface == "direct" and self._library is not None:
            self._x_scale_f = np.ascontiguousarray(self.x_scale, float)
            self._u_scale_f = np.ascontiguousarray(self.u_scale, float)
            self._direct.bind_model(self._library, fun.name(), self._ins, self._outs, self.X, self.U,
                                    self._x_scale_f, self._u_scale_f, self.opts.qp_feas_tol)
            self._fused = True
        self._inject = 0
        self._phi = None                # discretised model for rollouts (built on first use)
        self._fail_count = 0
        self._shift_cache = {}
        self.last_info = {}
        # named rows of X / U / P and of the h bounds, from the model's and the OCP's names
        self.ix, self.iu, self.ip = (_index(names, n, what) for names, n, what in
                                     ((m.x_names, nx, "x_names"), (m.u_names, nu, "u_names"),
                                      (m.p_names, self.np, "p_names")))
        self.ih = _index(ocp.h_names, self.nh, "h_names")

    # ---- named access ---------------------------------------------------------------------
    def param(self, name: str) -> np.ndarray:
        """Row of P (per-stage parameter ``name`` of the model's p_names; a writable view)."""
        return self.P[_lookup(self.ip, name, "parameter")]

    def state(self, name: str) -> np.ndarray:
        """Row of X (predicted state ``name``; a writable view)."""
        return self.X[_lookup(self.ix, name, "state")]

    def input(self, name: str) -> np.ndarray:
        """Row of U (input ``name``; a writable view)."""
        return self.U[_lookup(self.iu, name, "input")]

    def input_bounds(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(LBU row, UBU row) of input ``name`` (writable views)."""
        i = _lookup(self.iu, name, "input")
        return self.LBU[i], self.UBU[i]

    def h_bounds(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(LH row, UH row) of path constraint ``name`` (the OCP's h_names; writable views)."""
        i = _lookup(self.ih, name, "constraint")
        return self.LH[i], self.UH[i]

    def describe(self) -> dict:
        """How this solver computes (for run summaries): model functions, QP path, condensing, HPIPM build."""
        d = {"model_functions": self.backend, "qp_solver": self.opts.qp_solver, "qp_interface": self.qp_interface,
             "horizon_steps": self.N}
        if self.qp_interface == "direct":
            d.update(condensing=self.condensing, cond_stages=self._direct.cond_stages,
                     soft_slacks=self.soft_slacks.n if self.soft_slacks else 0,
                     hpipm=self._direct.build.describe(), blasfeo_target=self._direct.build.target)
        return d

    # ---- failure policy -------------------------------------------------------------------
    @property
    def fail_count(self) -> int:
        """Failed solves in a row."""
        return self._fail_count

    def record_failure(self) -> int:
        """Count one failed solve (also one the caller detected); SOLVER_FAILED or SOLVER_FALLBACK."""
        self._fail_count += 1
        return SOLVER_FAILED if self._fail_count < max(1, self.opts.fallback_after) else SOLVER_FALLBACK

    def reset_failures(self) -> None:
        self._fail_count = 0

    def _pick_interface(self, d) -> str:
        want = self.opts.qp_interface
        if want not in ("auto", "direct", "conic"):
            raise ValueError(f"qp_interface {want!r}: expected auto, direct or conic")
        if want == "conic":
            return "conic"
        reasons = []
        if self.opts.qp_solver != "hpipm":
            reasons.append(f"qp_solver is {self.opts.qp_solver}")
        if not self.opts.codegen:
            reasons.append("codegen is off")
        if self.opts.qp_fallback:
            reasons.append("a fallback QP solver is configured")
        if not hpipm_direct.available(self.opts.compiler):
            reasons.append("no compiler or no HPIPM headers/libraries in the casadi package")
        finite = [np.isfinite(d[k]).all() for k in ("lbu", "ubu", "lh", "uh")]
        if not all(finite):
            reasons.append("an input or path-constraint bound is infinite")
        if reasons:
            if want == "direct":
                raise ValueError("qp_interface direct not possible: " + "; ".join(reasons))
            return "conic"
        return "direct"

    def _make_direct(self):
        """HPIPM bound to the stage buffers, with the configured condensing."""
        qp = self._new_direct_qp(self.condensing, self.opts.qp_cond_stages, self.opts.qp_eliminate_x0,
                                 soft=self.soft_slacks)
        st = self._stage
        qp.bind(*[st[k] for k in STAGE_OUTPUTS], self._dw)
        return qp

    def _new_direct_qp(self, condensing: str, cond_stages: int, eliminate_x0: bool, options: dict | None = None,
                       build=None, soft=None):
        """An unbound HpipmOcpQp of this OCP; states bounded at stages 1..N where the OCP's default
        lbx/ubx is finite on either side; ``options`` replace the solver's HPIPM options; ``soft``:
        the slacks.SoftSlacks taken as soft constraints (None: none)."""
        d = self.ocp.defaults()
        idxbx = [i for i in range(self.nx) if np.isfinite(d["lbx"][i]) or np.isfinite(d["ubx"][i])]
        hp = {**_QP_DEFAULTS["hpipm"]["hpipm"], **self.opts.qp_options.get("hpipm", {})} if options is None \
            else dict(options)
        mode = hp.pop("mode", "speed_abs")
        return hpipm_direct.HpipmOcpQp(self.N, self.nx, self.nu, self.nh, idxbx, mode=mode, options=hp,
                                       compiler=self.opts.compiler, directory=self.opts.cache_dir,
                                       condensing=condensing, cond_stages=cond_stages, eliminate_x0=eliminate_x0,
                                       build=build, soft=soft)

    def direct_qp(self, condensing: str = "none", cond_stages: int = 0, eliminate_x0: bool = True,
                  options: dict | None = None, build=None, soft: bool = False):
        """A new HPIPM QP of this OCP's dimensions, bound to copies of the current stage blocks (the
        QP of the last step, direct interface only): (HpipmOcpQp, {name: bound block}, dw). For
        comparing condensing modes, solver options and HPIPM/BLASFEO builds on the same QP (write
        other recorded blocks into the dict's arrays to solve those); ``options`` replace the
        solver's HPIPM options; ``build``: a ``blas_builds.BlasBuild`` (default: the selected one);
        ``soft``: the OCP's pure slack inputs as soft constraints (where it has any)."""
        if self.qp_interface != "direct":
            raise ValueError("direct_qp: the solver uses casadi's conic interface, it has no stage blocks")
        qp = self._new_direct_qp(condensing, cond_stages, eliminate_x0, options, build,
                                 slacks.find_soft_slacks(self.ocp) if soft else None)
        blocks = self.stage_blocks(copy=True)
        dw = np.zeros(self.nw)
        qp.bind(*[blocks[k] for k in STAGE_OUTPUTS], dw)
        return qp, blocks, dw

    def stage_blocks(self, copy: bool = False) -> dict:
        """The QP of the last step as stage blocks {STAGE_OUTPUTS name: array} (direct interface;
        views into the engine's buffers unless ``copy``)."""
        if self.qp_interface != "direct":
            raise ValueError("stage_blocks: the solver uses casadi's conic interface, it has no stage blocks")
        return {k: (np.array(v, order="F", copy=True) if copy else v) for k, v in self._stage.items()}

    # ---- QP solvers --------------------------------------------------------------------
    def _make_qp(self, plugin: str):
        if plugin in self._qps:
            return self._qps[plugin]
        opts = _merge({"error_on_fail": False}, _QP_DEFAULTS.get(plugin, {}))
        if plugin == "hpipm":
            N = self.N
            opts.update({"N": N, "nx": [self.nx] * (N + 1), "nu": [self.nu] * N + [0],
                         "ng": [self.nh] * N + [0]})
        opts = _merge(opts, self.opts.qp_options if plugin == self.opts.qp_solver else {})
        solver = ca.conic(f"qp_{plugin}", plugin, self._qp_sp, opts)
        # Wrapped in an MX Function that also returns the primal violation of the QP's own
        # constraints: (a) calling casadi's hpipm conic through Function.buffer directly
        # returns stale solutions in casadi 3.8.2, the wrapper does not; (b) the wrapper's
        # stats do not carry the conic's status, so failure = non-finite or infeasible x;
        # (c) hpipm writes every output unconditionally, so all of them must be outputs.
        ins = [ca.MX.sym(n, solver.sparsity_in(i)) for i, n in enumerate(solver.name_in())]
        sol = solver.call(dict(zip(solver.name_in(), ins)))
        xs = sol["x"]
        h_, g_, a_, lba_, uba_, lbx_, ubx_ = ins[:7]
        ax = ca.mtimes(a_, xs)
        viol = ca.mmax(ca.vertcat(lba_ - ax, ax - uba_, lbx_ - xs, xs - ubx_, 0))
        wrap = ca.Function(f"qpw_{plugin}", ins, [sol[n] for n in solver.name_out()] + [viol],
                           solver.name_in(), solver.name_out() + ["viol"])
        buf, ev = wrap.buffer()
        src = {"h": self.Hnz, "g": self.g, "a": self.Anz, "lba": self.lba, "uba": self.uba,
               "lbx": self.lbw, "ubx": self.ubw, "x0": self.w, "lam_x0": self._lam_x, "lam_a0": self._lam_a}
        keep = []
        for i, n in enumerate(wrap.name_in()):
            arr = src.get(n, np.zeros(wrap.nnz_in(i)))
            keep.append(arr)
            buf.set_arg(i, memoryview(arr))
        res = {n: np.zeros(wrap.nnz_out(i)) for i, n in enumerate(wrap.name_out())}
        for i, n in enumerate(wrap.name_out()):
            buf.set_res(i, memoryview(res[n]))
        entry = (wrap, buf, ev, res, keep, solver)
        self._qps[plugin] = entry
        return entry

    def _solve_qp(self, plugin):
        """One QP; returns (ok, dw (scaled step), max constraint violation)."""
        if self.qp_interface == "direct" and plugin == "hpipm":
            qp = self._direct
            qp.solve()
            viol = float(qp.info[2])
            return viol < self.opts.qp_feas_tol and np.isfinite(self._dw).all(), self._dw, viol
        _, buf, ev, res, *_ = self._make_qp(plugin)
        self.w[:] = 0.0
        ev()
        viol = float(res["viol"][0])
        ok = viol < self.opts.qp_feas_tol and np.isfinite(res["x"]).all()
        return ok, res["x"], viol

    # ---- public API ------------------------------------------------------------------
    def set_bounds(self, lbu=None, ubu=None, lbx=None, ubx=None, lh=None, uh=None):
        """Set bounds; each a vector (all stages) or an array with one column per stage."""
        for arr, val in ((self.LBU, lbu), (self.UBU, ubu), (self.LBX, lbx), (self.UBX, ubx),
                         (self.LH, lh), (self.UH, uh)):
            if val is not None:
                v = np.asarray(val, float)
                arr[...] = v[:, None] if v.ndim == 1 else v

    def init_trajectory(self, x0, u=None, rollout: bool = False):
        """Cold start: U = u (vector or (nu, N)); X = x0 on every node, or with ``rollout`` the
        model simulated from x0 (``rollout``: no gaps, a better first linearisation)."""
        if rollout:
            self.rollout(x0, u)
        else:
            self.X[...] = np.asarray(x0, float)[:, None]
            if u is not None:
                u = np.asarray(u, float)
                self.U[...] = u[:, None] if u.ndim == 1 else u
        self.reset_failures()

    def rollout(self, x0, u=None):
        """X simulated from x0 with the model under U (set to u first: vector or (nu, N)) and the
        current P; a non-finite step holds the previous node's state."""
        if u is not None:
            u = np.asarray(u, float)
            self.U[...] = u[:, None] if u.ndim == 1 else u
        if self._phi is None:
            self._phi = discretize(self.ocp.model, self.ocp.Ts, self.opts).expand()
        X = self.X
        X[:, 0] = x0
        for k in range(self.N):
            xn = np.asarray(self._phi(X[:, k], self.U[:, k], self.P[:, k])).ravel()
            X[:, k + 1] = xn if np.isfinite(xn).all() else X[:, k]

    def shift(self, dt: float):
        """Move the warm start forward by dt (any dt >= 0): X linearly interpolated in time
        between nodes, U piecewise constant, the end held. dt = T_s is the classic shift.
        Both are linear maps of the trajectories: in C on the direct tick's buffers, else cached
        per dt as matrices."""
        key = round(dt / self.ocp.Ts, 9)
        if self._fused:
            if key:
                self._direct.shift(key)
            return
        maps = self._shift_cache.get(key)
        if maps is None:
            N = self.N
            pos = np.clip(np.arange(N + 1) + key, 0, N)
            i0 = np.minimum(np.floor(pos + 1e-9).astype(int), N)
            i1 = np.minimum(i0 + 1, N)
            w = pos - i0
            Mx = np.zeros((N + 1, N + 1))
            Mx[i0, np.arange(N + 1)] += 1.0 - w
            Mx[i1, np.arange(N + 1)] += w
            Mu = np.zeros((N, N))
            Mu[np.minimum(np.floor(pos[:-1] + 1e-9).astype(int), N - 1), np.arange(N)] = 1.0
            maps = self._shift_cache[key] = (Mx, Mu, key == 0)
        Mx, Mu, noop = maps
        if noop:
            return
        self.X[...] = self.X @ Mx
        self.U[...] = self.U @ Mu

    @property
    def variant(self) -> np.ndarray:
        """The integrator variant buffer (1 element) the compiled functions read."""
        return self._variant

    def set_variant(self, index: int) -> None:
        """Integrator variant of the next steps: 0 = ``substeps``, i = ``substep_variants[i-1]``."""
        if not 0 <= index < self.n_variants:
            raise ValueError(f"integrator variant {index}: expected 0..{self.n_variants - 1}")
        self._variant[0] = index

    def _nan_in_qp(self) -> bool:
        """A non-finite linearisation: dynamics gaps, sensitivities or gradient (not the bounds,
        which may be infinite). One sum per array: NaN or inf anywhere makes it non-finite."""
        if self.qp_interface == "direct":
            st = self._stage
            total = st["gaps"].sum() + st["gs"].sum() + st["Gs"].sum()
        else:   # the gaps sit in lba next to possibly infinite path-constraint bounds
            if np.isnan(self.lba).any():
                return True
            total = self.g.sum() + self.Anz.sum()
        return not math.isfinite(total)

    def _apply_step(self, dw) -> None:
        """X += x_scale dX, U += u_scale dU for w = [dx_0 du_0 ... dx_{N-1} du_{N-1} dx_N]
        (through views: no copies)."""
        N, nx = self.N, self.nx
        W = dw[:N * (nx + self.nu)].reshape((nx + self.nu, N), order="F")
        self.X[:, :N] += self._sx * W[:nx]
        self.X[:, N] += self.x_scale * dw[N * (nx + self.nu):]
        self.U += self._su * W[nx:]

    def inject_failure(self, n: int = 1):
        """Test hook: the next ``n`` solves get NaN in the QP gradient (after the check for NaN
        from the model, so the QP solver and its failure detection run)."""
        self._inject = n

    def _step_fused(self, t0: float) -> int:
        """The direct tick: one C call evaluates, checks, solves and applies the step."""
        inject = self._inject > 0
        if inject:
            self._inject -= 1
        rc = self._direct.tick(inject)
        info = self._direct.info
        if rc == hpipm_direct.TICK_OK:
            self.reset_failures()
            status = SOLVER_OK
        else:
            status = self.record_failure()
        model_ok = rc in (hpipm_direct.TICK_OK, hpipm_direct.TICK_QP_FAILED)
        self.last_info = {"qp_violation": float(info[2]), "qp_solver": self.opts.qp_solver if model_ok else "none",
                          "qp_ok": float(rc == hpipm_direct.TICK_OK), "solve_time_s": time.perf_counter() - t0,
                          "qp_iterations": float(info[1])}
        return status

    def step(self, x0) -> int:
        """One RTI: linearise at (X, U), solve one QP, update. Returns a SOLVER_* code."""
        t0 = time.perf_counter()
        self.x0[:] = x0
        if self._fused:
            return self._step_fused(t0)
        self._eval()
        if self._nan_in_qp():   # the model diverged on some stage: no QP solver can use this
            ok, res, viol, used = False, None, float("nan"), "none"
        else:
            if self._inject > 0:    # test hook: after the model check, so the QP path runs
                self._inject -= 1
                if self.qp_interface == "direct":
                    self._stage["gs"][self.nx, 0] = np.nan      # stage 0's input gradient (x0 may be eliminated)
                else:
                    self.g[0] = np.nan
            ok, res, viol = self._solve_qp(self.opts.qp_solver)
            used = self.opts.qp_solver
        if not ok and used != "none" and self.opts.qp_fallback:
            ok, res, viol = self._solve_qp(self.opts.qp_fallback)
            used = self.opts.qp_fallback
        if ok:
            self._apply_step(res)
            self.reset_failures()
            status = SOLVER_OK
        else:
            status = self.record_failure()
        self.last_info = {"qp_violation": viol, "qp_solver": used, "qp_ok": float(ok),
                          "solve_time_s": time.perf_counter() - t0}
        if used == "hpipm" and self.qp_interface == "direct":
            self.last_info["qp_iterations"] = float(self._direct.info[1])
        return status


__all__ = ["RTISolver", "build_qp_function", "build_stage_function", "STAGE_OUTPUTS"]
