"""Plain objects describing an NMPC problem: the model, the OCP and the solver options.

Nothing here solves anything; ``rti.RTISolver`` takes these three objects. Casadi SX
expressions are used for every function of (x, u, p).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal, Optional, Sequence

import casadi as ca
import numpy as np


@dataclass
class Model:
    """Continuous-time model xdot = f(x, u, p).

    ``x``, ``u``, ``p`` are SX column vectors of symbols, ``f`` an SX expression of them.
    ``p`` is the per-stage parameter vector (the preview and anything measured that the
    prediction holds fixed). Names and units are for logs, plots and error messages.
    """
    x: ca.SX
    u: ca.SX
    p: ca.SX
    f: ca.SX
    x_names: Sequence[str] = ()
    u_names: Sequence[str] = ()
    p_names: Sequence[str] = ()
    x_units: Sequence[str] = ()
    u_units: Sequence[str] = ()
    p_units: Sequence[str] = ()
    name: str = "model"

    @property
    def nx(self) -> int:
        return self.x.numel()

    @property
    def nu(self) -> int:
        return self.u.numel()

    @property
    def np_(self) -> int:
        return self.p.numel()


@dataclass
class OCP:
    """Multiple-shooting OCP over stages n = 0..N-1 with T_s between shooting nodes.

    Cost: sum_n 1/2 |r(x_n, u_n, p_n)|^2_W (+ 1/2 |r_e(x_N, p_N)|^2_{W_e}), W diagonal.
    Constraints per stage n < N: lbu_n <= u_n <= ubu_n (hard), lbx_n <= x_n <= ubx_n for
    n >= 1 (hard; x_0 is fixed to the measured state), lh <= h(x_n, u_n, p_n) <= uh.
    Soft constraints as in the paper: make the slack an input with bound lbu >= 0 and a
    residual entry in r (cost w eps^2), and write the constraint as h = g(x) + eps >= 0.
    Bounds given here are defaults; ``RTISolver.set_bounds`` changes them per tick and stage.

    ``x_scale``/``u_scale``/``h_scale``: typical magnitudes; the QP is solved in the scaled
    deviations dx / x_scale, which the QP solvers need to be reliable.
    """
    model: Model
    N: int
    Ts: float
    residual: ca.SX                       # r(x, u, p), ny entries
    weights: np.ndarray                   # ny diagonal weights
    lbu: np.ndarray
    ubu: np.ndarray
    lbx: Optional[np.ndarray] = None      # default -inf
    ubx: Optional[np.ndarray] = None      # default +inf
    h: Optional[ca.SX] = None             # path constraint h(x, u, p), nh entries
    lh: Optional[np.ndarray] = None
    uh: Optional[np.ndarray] = None
    residual_e: Optional[ca.SX] = None    # terminal residual r_e(x, p)
    weights_e: Optional[np.ndarray] = None
    x_scale: Optional[np.ndarray] = None
    u_scale: Optional[np.ndarray] = None
    h_scale: Optional[np.ndarray] = None
    h_names: Sequence[str] = ()           # one per row of h (named bounds: RTISolver.ih)

    @property
    def nh(self) -> int:
        return 0 if self.h is None else self.h.numel()

    def defaults(self):
        """Filled copies of all optional arrays (inf bounds, unit scales)."""
        nx, nu, nh = self.model.nx, self.model.nu, self.nh
        arr = lambda v, n, d: np.full(n, d, float) if v is None else np.asarray(v, float).reshape(n)
        return dict(lbx=arr(self.lbx, nx, -np.inf), ubx=arr(self.ubx, nx, np.inf),
                    lbu=arr(self.lbu, nu, 0.0), ubu=arr(self.ubu, nu, 0.0),
                    lh=arr(self.lh, nh, -np.inf), uh=arr(self.uh, nh, np.inf),
                    x_scale=arr(self.x_scale, nx, 1.0), u_scale=arr(self.u_scale, nu, 1.0),
                    h_scale=arr(self.h_scale, nh, 1.0))


@dataclass
class SolverOptions:
    """How the OCP is discretised and solved.

    integrator: "rk4" (explicit RK4, ``substeps`` per shooting interval, looped with
    mapaccum) or "irk_euler" (linearly implicit / Rosenbrock-Euler: x+ = x + h (I - h J)^-1
    f, L-stable, 1st order) or "ros2" (2-stage Rosenbrock of Verwer et al., L-stable, 2nd
    order, one Jacobian and one 5x5 inverse per substep): the two for stiff models such as
    wheel slip at low speed; or "radau3" / "radau5" (Radau IIA collocation with 2 / 3 stages,
    order 3 / 5, L-stable: ``substeps`` steps per interval, each solving the stage equations
    with ``newton_iters`` exact Newton iterations unrolled in the function, sensitivities by
    the implicit function theorem, see ``discretize_with_jacobian``). substep_variants: further
    integrators compiled beside it and picked per tick (``variant_options``): a count n (the same
    integrator, n substeps) or a pair (integrator, n).
    qp_solver: casadi conic plugin; "hpipm" gets the OCP structure options. qp_fallback:
    solver tried in the same tick when the first fails (None: none). qp_interface: "direct"
    calls HPIPM on the stage blocks with memory created once (needs codegen and gcc; see
    ``hpipm_direct``), "conic" goes through casadi's conic, "auto" takes direct when it can.
    qp_condensing (direct only): "none", "partial" (to qp_cond_stages stages, 0 = by N) or
    "full" (one dense QP); "auto" picks by the dense QP's size and the BLASFEO build
    (``hpipm_direct.auto_condensing``). qp_soft_slacks
    (direct only): trailing inputs that are pure slacks leave the QP and their constraint rows
    become HPIPM soft constraints, the same solution with fewer inputs (``slacks``).
    """
    integrator: Literal["rk4", "irk_euler", "ros2", "radau3", "radau5"] = "ros2"
    substeps: int = 2
    substep_variants: tuple = ()          # more variants per tick (RTISolver.set_variant): n or (integrator, n)
    newton_iters: int = 3                 # radau*: Newton iterations, unrolled (fixed count)
    qp_solver: str = "hpipm"
    qp_options: dict = field(default_factory=dict)
    qp_fallback: Optional[str] = None
    qp_interface: Literal["auto", "direct", "conic"] = "auto"   # hpipm: direct binding or casadi conic
    qp_condensing: Literal["auto", "none", "partial", "full"] = "auto"   # direct binding: HPIPM condensing
    qp_cond_stages: int = 0               # partial condensing: stages of the condensed QP (0: by N)
    qp_eliminate_x0: bool = True          # direct binding: the fixed initial state leaves the QP
    qp_soft_slacks: bool = True           # direct binding: pure slack inputs become HPIPM soft constraints (slacks.py)
    qp_feas_tol: float = 1e-5            # max scaled constraint violation of an accepted QP step
    fallback_after: int = 2               # failed solves in a row from which step() returns SOLVER_FALLBACK
    hessian_reg: float = 1e-6             # added to the scaled Gauss-Newton Hessian diagonal
    codegen: bool = True                  # C code + gcc + casadi.external; else pure casadi
    cache_dir: Optional[str] = None       # default $HIL_CACHE_DIR or ~/.cache/hil_runtime/codegen
    compiler: str = "gcc"
    cflags: tuple = ("-O3", "-fPIC", "-shared")


INTEGRATORS = ("rk4", "irk_euler", "ros2", "radau3", "radau5")


def variant_options(opts: SolverOptions) -> list[SolverOptions]:
    """The options of each integrator variant, index 0 = (``integrator``, ``substeps``), index i =
    ``substep_variants[i-1]``: a count n (the same integrator, n substeps) or a pair (integrator, n)."""
    out = [replace(opts, substep_variants=())]
    for v in opts.substep_variants:
        integrator, n = (opts.integrator, v) if isinstance(v, (int, np.integer)) else tuple(v)
        if integrator not in INTEGRATORS or int(n) < 1:
            raise ValueError(f"substep_variants: {v!r} is not a count >= 1 or a pair (integrator, count), "
                             f"integrator one of {', '.join(INTEGRATORS)}")
        out.append(replace(opts, integrator=integrator, substeps=int(n), substep_variants=()))
    return out


def variant_name(opts: SolverOptions) -> str:
    """``rk4x25``: the integrator and its substeps per shooting interval (names of compiled functions)."""
    return f"{opts.integrator}x{opts.substeps}"


def _radau_tableau(name: str):
    if name == "radau3":
        return np.array([[5 / 12, -1 / 12], [3 / 4, 1 / 4]]), np.array([3 / 4, 1 / 4])
    r6 = np.sqrt(6.0)
    A = np.array([[(88 - 7 * r6) / 360, (296 - 169 * r6) / 1800, (-2 + 3 * r6) / 225],
                  [(296 + 169 * r6) / 1800, (88 + 7 * r6) / 360, (-2 - 3 * r6) / 225],
                  [(16 - r6) / 36, (16 + r6) / 36, 1 / 9]])
    return A, A[-1].copy()


def _radau_step(model: Model, h: float, opts: SolverOptions) -> ca.Function:
    """One Radau IIA step: (x, u, p) -> (x+, d x+/d[x; u]).

    Stage derivatives K solve F(K) = K_i - f(x + h sum_j a_ij K_j) = 0 by ``newton_iters``
    exact Newton iterations from K = 0 (the first iterate is the
    linearly implicit step, right for stiff modes); the last iteration's matrix M = dF/dK also gives
    the sensitivities dK/dz = M^-1 [df/dx, df/du]_i (implicit function theorem), so the
    Jacobian costs one extra right-hand side block instead of AD through the iterations.
    """
    A, b = _radau_tableau(opts.integrator)
    ns, nx, nu = len(b), model.nx, model.nu
    x, u, p = model.x, model.u, model.p
    fz = ca.Function("fjac", [x, u, p], [model.f, ca.jacobian(model.f, ca.vertcat(x, u))])
    Is = ca.DM.eye(nx)
    K = [ca.SX.zeros(nx)] * ns   # K = 0: first iterate = the linearly implicit (W-method) step
    S = None
    for it in range(max(1, opts.newton_iters)):
        Fs, Js = [], []
        for i in range(ns):
            xi = x + h * sum(A[i, j] * K[j] for j in range(ns))
            fi, Ji = fz(xi, u, p)
            Fs.append(K[i] - fi)
            Js.append(Ji)
        M = ca.blockcat([[(Is if i == j else ca.DM.zeros(nx, nx)) - h * A[i, j] * Js[i][:, :nx]
                          for j in range(ns)] for i in range(ns)])
        last = it == max(1, opts.newton_iters) - 1
        rhs = ca.vertcat(*Fs)
        if last:
            rhs = ca.horzcat(rhs, ca.vertcat(*Js))
        sol = ca.solve(M, rhs)
        dK = sol[:, 0]
        K = [K[i] - dK[i * nx:(i + 1) * nx] for i in range(ns)]
        if last:
            S = sol[:, 1:]
    x_next = x + h * sum(b[i] * K[i] for i in range(ns))
    Jz = ca.horzcat(ca.DM.eye(nx), ca.DM.zeros(nx, nu)) + h * sum(b[i] * S[i * nx:(i + 1) * nx, :]
                                                                   for i in range(ns))
    return ca.Function("radau_step", [x, u, p], [x_next, Jz])


def discretize_with_jacobian(model: Model, Ts: float, opts: SolverOptions) -> ca.Function:
    """(x, u, p) -> (x_next, d x_next / d[x; u]) of one shooting interval, exact.

    radau*: chained step sensitivities (implicit function theorem); ros2: the step's sensitivities
    propagated through the substeps (``_ros2_sensitivities``, a third of the operations of AD through
    the unrolled steps and their matrix inverse); rk4, irk_euler: casadi AD of ``discretize`` in
    forward or reverse mode, whichever takes fewer operations (reverse for these models: nx rows
    against nx + nu columns)."""
    x, u, p = model.x, model.u, model.p
    nx = model.nx
    if opts.integrator in ("radau3", "radau5"):
        step = _radau_step(model, Ts / opts.substeps, opts)
        xk, Jk = x, ca.horzcat(ca.DM.eye(nx), ca.DM.zeros(nx, model.nu))
        for _ in range(opts.substeps):
            xk, Js = step(xk, u, p)
            Jk = Js[:, :nx] @ Jk + ca.horzcat(ca.DM.zeros(nx, nx), Js[:, nx:])
        return ca.Function("phi_jac", [x, u, p], [xk, Jk], ["x", "u", "p"], ["x_next", "J"])
    if opts.integrator == "ros2":
        phi, J = _ros2_sensitivities(model, Ts / opts.substeps, opts.substeps)
        return ca.Function("phi_jac", [x, u, p], [phi, J], ["x", "u", "p"], ["x_next", "J"])
    phi = discretize(model, Ts, opts)(x, u, p)
    z = ca.vertcat(x, u)
    J = min((ca.jacobian(phi, z, {"allow_reverse": False}), ca.jacobian(phi, z, {"allow_forward": False})),
            key=lambda e: ca.Function("n", [x, u, p], [e]).n_instructions())
    return ca.Function("phi_jac", [x, u, p], [phi, J], ["x", "u", "p"], ["x_next", "J"])


def _ros2_sensitivities(model: Model, h: float, substeps: int):
    """x after ``substeps`` ros2 steps of h [s] and its exact Jacobian d x / d[x0; u].

    One step: M = I - g h J(x), k1 = M^-1 f(x), k2 = M^-1 (f(x + h k1) - 2 k1), x+ = x + 3/2 h k1 +
    1/2 h k2. Differentiating M k = r gives dk = M^-1 (dr - dM k) with dM k = -g h d(J v)/dz |v=k: the
    directional second derivative d(J v)/dz of a Jacobian-vector product instead of AD through M^-1."""
    x, u, p = model.x, model.u, model.p
    nx, nu = model.nx, model.nu
    g = 1.0 + 1.0 / np.sqrt(2.0)
    z = ca.vertcat(x, u)
    v = ca.SX.sym("v", nx)
    f_jac = ca.Function("f_jac", [x, u, p], [model.f, ca.jacobian(model.f, x), ca.jacobian(model.f, u)])
    hess_v = ca.Function("hess_v", [x, u, p, v], [ca.jacobian(ca.jtimes(model.f, x, v), z)])
    du = ca.horzcat(ca.DM.zeros(nu, nx), ca.DM.eye(nu))        # d u / d[x0; u]
    xk, S = x, ca.horzcat(ca.DM.eye(nx), ca.DM.zeros(nx, nu))    # S = d xk / d[x0; u]
    for _ in range(substeps):
        f1, A1, B1 = f_jac(xk, u, p)
        Minv = ca.inv(ca.SX.eye(nx) - g * h * A1)
        dz = ca.vertcat(S, du)
        k1 = Minv @ f1
        dk1 = Minv @ (A1 @ S + B1 @ du + g * h * hess_v(xk, u, p, k1) @ dz)
        f2, A2, B2 = f_jac(xk + h * k1, u, p)
        k2 = Minv @ (f2 - 2.0 * k1)
        dk2 = Minv @ (A2 @ (S + h * dk1) + B2 @ du - 2.0 * dk1 + g * h * hess_v(xk, u, p, k2) @ dz)
        xk, S = xk + 1.5 * h * k1 + 0.5 * h * k2, S + 1.5 * h * dk1 + 0.5 * h * dk2
    return xk, S


def discretize(model: Model, Ts: float, opts: SolverOptions) -> ca.Function:
    """phi(x, u, p) -> x after Ts, the fixed-step integrator of one shooting interval."""
    x, u, p = model.x, model.u, model.p
    h = Ts / opts.substeps
    if opts.integrator == "rk4":
        f = ca.Function("f", [x, u, p], [model.f])
        k1 = f(x, u, p)
        k2 = f(x + h / 2 * k1, u, p)
        k3 = f(x + h / 2 * k2, u, p)
        k4 = f(x + h * k3, u, p)
        one = ca.Function("rk4_step", [x, ca.vertcat(u, p)], [x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])
    elif opts.integrator == "irk_euler":
        jac = ca.jacobian(model.f, x)
        step = ca.solve(ca.SX.eye(model.nx) - h * jac, h * model.f)
        one = ca.Function("irk_step", [x, ca.vertcat(u, p)], [x + step])
    elif opts.integrator in ("radau3", "radau5"):
        step = _radau_step(model, h, opts)
        one = ca.Function("radau_x", [x, ca.vertcat(u, p)], [step(x, u, p)[0]])
    elif opts.integrator == "ros2":
        g = 1.0 + 1.0 / np.sqrt(2.0)
        f = ca.Function("f", [x, u, p], [model.f])
        Minv = ca.inv(ca.SX.eye(model.nx) - g * h * ca.jacobian(model.f, x))
        k1 = Minv @ model.f
        k2 = Minv @ (f(x + h * k1, u, p) - 2.0 * k1)
        one = ca.Function("ros2_step", [x, ca.vertcat(u, p)], [x + 1.5 * h * k1 + 0.5 * h * k2])
    else:
        raise ValueError(f"unknown integrator {opts.integrator!r}")
    acc = one.mapaccum("acc", opts.substeps)
    up = ca.vertcat(u, p)
    xs = acc(x, ca.repmat(up, 1, opts.substeps))
    return ca.Function("phi", [x, u, p], [xs[:, -1]], ["x", "u", "p"], ["x_next"])


__all__ = ["Model", "OCP", "SolverOptions", "INTEGRATORS", "discretize", "discretize_with_jacobian", "variant_name",
           "variant_options"]
