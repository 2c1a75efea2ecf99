"""Generic NMPC engine: multiple shooting, Gauss-Newton real-time iteration, HPIPM or casadi conic QP.

Modules: ``ocp`` (Model, OCP, SolverOptions dataclasses; ``discretize``), ``rti`` (RTISolver),
``rti_build`` (its build: dimensions, scaling, the compiled model function, the buffers),
``qp_functions`` (the casadi functions of the QP), the QP paths ``conic_path`` (casadi's conic) and
``direct_path`` (HPIPM on the stage blocks through ``hpipm_direct``), ``qp_common`` (what they
share), ``slacks`` (slack inputs as soft constraints); compiled code comes from
``hil_runtime.codegen`` (the project's one compile cache).

Defining a new OCP (e.g. DT-NMPC braking)::

    import casadi as ca, numpy as np
    from .ocp import Model, OCP, SolverOptions
    from .rti import RTISolver

    x = ca.SX.sym("x", 8); u = ca.SX.sym("u", 3); p = ca.SX.sym("p", 4)   # p: per-stage preview
    model = Model(x=x, u=u, p=p, f=xdot_expr, name="dt_nmpc")           # xdot = f(x, u, p)
    # soft constraint  V - eps_V <= V_max(S): slack eps_V is an INPUT with lbu >= 0 and a cost
    h = ca.vertcat(x[1] - u[1] - p[0])                                   # h <= 0
    ocp = OCP(model=model, N=17, Ts=0.2,
              residual=ca.vertcat(u[1], u[2], (p[3] - u[0]) / tau_ref),  # 1/2 sum W_i r_i^2
              weights=np.array([W_epsV, W_epsA, W_tau]),
              lbu=[tau_min, 0, 0], ubu=[tau_max, 50, 1],                 # per-tick: set_bounds()
              h=h, lh=[-1e3], uh=[0.0],                                  # keep bounds finite-ish
              x_scale=[...], u_scale=[...], h_scale=[...])               # typical magnitudes
    solver = RTISolver(ocp, SolverOptions(integrator="rk4", substeps=k, qp_solver="hpipm"))
    # each tick:
    solver.P[:] = preview            # (np, N+1) array, in place
    solver.set_bounds(ubu=...)       # vector (all stages) or (nu, N) array
    solver.shift(period_s)           # warm start moved by the call period (interpolated)
    status = solver.step(x0)         # SOLVER_OK / SOLVER_FAILED / SOLVER_FALLBACK (hil_runtime.nmpc)
    u0 = solver.U[:, 0]; X_pred = solver.X

Notes: use finite bounds where possible (hpipm replaces inf by 1e8); stiff models need an RK4
step below the stability limit (|h lambda| < 2.78) or the "ros2"/"irk_euler" integrators;
``solver.inject_failure(n)`` is the test hook for the failure path
(``SolverOptions.fallback_after`` sets when it falls back); named rows from the model's / OCP's
names: ``solver.param("mu")``, ``solver.h_bounds(name)``, ``solver.ix[name]``;
``solver.backend`` says "codegen" or "casadi".
"""

# solver status codes (the DBC value table RUNTIME_STATUS.SolverStatus; control.base re-exports them);
# here, not in ocp/rti, so that reading them imports no casadi
SOLVER_OK = 0
SOLVER_NOT_RUN = 1
SOLVER_FAILED = 2        # QP failed or result non-finite; the previous (shifted) solution is kept
SOLVER_FALLBACK = 3      # SolverOptions.fallback_after failed solves in a row: the caller's fallback takes over
