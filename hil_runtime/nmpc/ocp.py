"""Plain objects describing an NMPC problem: the model, the OCP and the solver options.

Nothing here solves anything; ``rti.RTISolver`` takes these three objects. Casadi SX
expressions are used for every function of (x, u, p).
"""
from __future__ import annotations

from dataclasses import dataclass, field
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
    wheel slip at low speed.
    qp_solver: casadi conic plugin; "hpipm" gets the OCP structure options. qp_fallback:
    solver tried in the same tick when the first fails (None: none).
    """
    integrator: Literal["rk4", "irk_euler", "ros2"] = "ros2"
    substeps: int = 2
    qp_solver: str = "hpipm"
    qp_options: dict = field(default_factory=dict)
    qp_fallback: Optional[str] = None
    qp_feas_tol: float = 1e-5            # max scaled constraint violation of an accepted QP step
    hessian_reg: float = 1e-6             # added to the scaled Gauss-Newton Hessian diagonal
    codegen: bool = True                  # C code + gcc + casadi.external; else pure casadi
    cache_dir: Optional[str] = None       # default $HIL_CACHE_DIR or ~/.cache/hil_runtime/codegen
    compiler: str = "gcc"
    cflags: tuple = ("-O3", "-fPIC", "-shared")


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


__all__ = ["Model", "OCP", "SolverOptions", "discretize"]
