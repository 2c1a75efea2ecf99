"""The casadi functions that linearise an ``ocp.OCP`` into the RTI's QP, built once per solver.

``build_stage_function``: the QP as dense stage blocks (``STAGE_OUTPUTS``, the layout
``hpipm_ocp_qp.c`` documents), what the direct HPIPM binding solves. ``build_qp_function``: the same
blocks assembled into one sparse QP over w = [dx_0 du_0 dx_1 du_1 ... dx_N] (scaled by x_scale /
u_scale) with rows [gap_0 lincon_0 ... gap_{N-1} lincon_{N-1}], what casadi's conic plugins take.
gap_n: A_n dx_n + B_n du_n - dx_{n+1} = -(phi(x_n, u_n, p_n) - x_{n+1}); lincon_n: the linearised
h(x_n, u_n, p_n); x_0 enters as the bound dx_0 = x0 - X_0.
"""
from __future__ import annotations

import casadi as ca
import numpy as np

from .ocp import OCP, SolverOptions, discretize_with_jacobian, variant_name, variant_options

STAGE_OUTPUTS = ("Hs", "HN", "gs", "gN", "Gs", "gaps", "Cs", "lcs", "ucs", "lbs", "ubs", "lbN", "ubN")
QP_INPUTS = ("X", "U", "P", "x0", "LBU", "UBU", "LBX", "UBX", "LH", "UH", "variant")


def _stage_functions(ocp: OCP, opts: SolverOptions, sx, su, sh) -> list[ca.Function]:
    """One SX function per integrator variant: (x, u, p, x_next, lbz, ubz, lh, uh) -> the scaled stage
    blocks (Hessian, gradient, [A B], gap, [C D], h bounds, box bounds of z = [dx; du])."""
    m = ocp.model
    nx, nu, nh = m.nx, m.nu, ocp.nh
    Sz = ca.DM(np.diag(np.concatenate([sx, su])))
    x, u, p = m.x, m.u, m.p
    z = ca.vertcat(x, u)
    xn = ca.SX.sym("xn", nx)
    lbz, ubz = ca.SX.sym("lbz", nx + nu), ca.SX.sym("ubz", nx + nu)
    lh, uh = ca.SX.sym("lh", nh), ca.SX.sym("uh", nh)
    # stage: dynamics gap, Gauss-Newton cost, linearised h, bounds (all scaled)
    Jr = ca.jacobian(ocp.residual, z) @ Sz
    W = ca.diag(ca.DM(np.asarray(ocp.weights, float)))
    Hk = ca.densify(Jr.T @ W @ Jr + opts.hessian_reg * ca.SX.eye(nx + nu))
    gk = Jr.T @ W @ ocp.residual
    if nh:
        Ck = ca.diag(ca.DM(1.0 / sh)) @ ca.jacobian(ocp.h, z) @ Sz
        hk = ocp.h / sh
        lck, uck = lh / sh - hk, uh / sh - hk
    else:
        Ck, lck, uck = ca.SX(0, nx + nu), ca.SX(0, 1), ca.SX(0, 1)
    zsc = np.concatenate([sx, su])
    lbk, ubk = (lbz - z) / zsc, (ubz - z) / zsc
    stages = []
    for vopts in variant_options(opts):
        phi, Jphi = discretize_with_jacobian(m, ocp.Ts, vopts)(x, u, p)
        G = ca.diag(ca.DM(1.0 / sx)) @ Jphi @ Sz
        gap = (phi - xn) / sx
        stages.append(ca.Function(f"stage_{variant_name(vopts)}", [x, u, p, xn, lbz, ubz, lh, uh],
                                  [Hk, gk, ca.densify(G), gap, ca.densify(Ck), lck, uck, lbk, ubk],
                                  {"cse": True}))   # shared subexpressions once (same values, fewer operations)
    return stages


def _terminal_function(ocp: OCP, opts: SolverOptions, sx) -> ca.Function:
    """(x_N, p_N, lbx_N, ubx_N) -> the scaled terminal Hessian, gradient and state bounds."""
    m = ocp.model
    x, nx = m.x, m.nx
    if ocp.residual_e is not None:
        Jre = ca.jacobian(ocp.residual_e, x) @ ca.diag(ca.DM(sx))
        We = ca.diag(ca.DM(np.asarray(ocp.weights_e, float)))
        HN = ca.densify(Jre.T @ We @ Jre + opts.hessian_reg * ca.SX.eye(nx))
        gN = Jre.T @ We @ ocp.residual_e
    else:
        HN, gN = opts.hessian_reg * ca.SX.eye(nx), ca.SX.zeros(nx)
    lbN, ubN = ca.SX.sym("lbN", nx), ca.SX.sym("ubN", nx)
    return ca.Function("term", [x, m.p, lbN, ubN], [ca.densify(HN), gN, (lbN - x) / sx, (ubN - x) / sx])


def build_stage_function(ocp: OCP, opts: SolverOptions) -> ca.Function:
    """The fused function (``QP_INPUTS`` -> ``STAGE_OUTPUTS``): every stage's scaled QP blocks in one
    call, ``variant`` (an index into ``ocp.variant_options(opts)``) picking the integrator."""
    m = ocp.model
    nx, nu, npar, nh, N = m.nx, m.nu, m.np_, ocp.nh, ocp.N
    d = ocp.defaults()
    sx = d["x_scale"]
    stages = _stage_functions(ocp, opts, sx, d["u_scale"], d["h_scale"])
    # integrator variant per tick: a switch (only the selected branch runs), index 0 = the finest
    stage = ca.Function.conditional("stage_sw", stages, stages[0]) if len(stages) > 1 else None
    term = _terminal_function(ocp, opts, sx)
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
    """The stage blocks as one sparse QP for casadi's conic interface: ``QP_INPUTS`` -> (H, g, A, lba,
    uba, lbw, ubw) over w = [dx_0 du_0 ... dx_N], rows [gap_0 lincon_0 ... gap_{N-1} lincon_{N-1}]."""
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


__all__ = ["QP_INPUTS", "STAGE_OUTPUTS", "build_qp_function", "build_stage_function"]
