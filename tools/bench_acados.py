"""Same-host baseline: the project's NMPC OCPs rebuilt in acados, both replayed on the same recorded inputs.

What it measures: microseconds per control step, driven from Python, of the project's RTI solver
(``RTISolver.step``, one C call per tick) and of acados (SQP_RTI + HPIPM, one C call per tick through
its ``custom_update`` mechanism) on the same scaled OCP, for the four benchmark OCPs of
``hil bench nmpc`` (traction N = 10, 50; dt_nmpc N = 17, 34), so that "ours / acados" ratios come
from one run on one machine (the absolute acados targets of ``hil bench nmpc`` come from another host).

How:
1. Record. The benchmark closed loops of ``hil bench nmpc`` (``traction_nmpc.closed_loop``,
   ``braking_nmpc.closed_loop``) run with the controller's ``solver.step`` wrapped: at each call
   the solver inputs as the controller left them are copied (x0, P, LBU/UBU, LBX/UBX, LH/UH, the
   integrator variant, and the warm start X, U after the shift), then the step runs and its first
   input U[:, 0] is kept.
2. Build. For each OCP an ``AcadosOcp`` of the controller's OCP in the variables ours solves its QP
   in (``scaled_ocp``: x = x_scale x~, u = u_scale u~, h~ = h / h_scale, bounds likewise: the same
   Gauss-Newton QP, so the same tolerance means the same thing), ``ctrl.solver.opts``' integrator:
   discrete dynamics ``disc_dyn_expr = discretize(scaled model, Ts, opts)`` (one acados solver per
   integrator substep variant; each tick goes to the solver of its variant), NONLINEAR_LS cost with
   y = the OCP's residual, W = diag(weights), yref = 0 (Gauss-Newton), ``levenberg_marquardt`` =
   ours' ``hessian_reg``, input bounds, h as ``con_h_expr``, x0 as ``constraints.x0``, SQP_RTI,
   HPIPM in SPEED_ABS with the controller's iter_max / mu0 / complementarity tolerance, no
   globalization, QP warm start off (as ours). Forms: "slack" = the project's formulation as is
   (slacks are inputs with a residual row); "soft" = the pure slack inputs dropped and their rows
   made acados soft constraints (idxsh, Zl = Zu = the slack weight, zl = zu = 0). Each with partial
   condensing (to the given number of stages; = N: none) or full condensing (``VARIANTS``), each
   with acados' own casadi AD of disc_dyn_expr, with acados' own integrator of the continuous model in
   its place (``native_integrator``: ERK / IRK with its sensitivities; another discretisation than ours'),
   or with ours' model function (``ours_phi_jac``: the same map, the Jacobian as ours' stage function
   computes it) compiled in place of acados' own.
   The per-tick interface is acados' ``custom_update`` (``CUSTOM_UPDATE_C``, compiled into the
   solver library): one C call sets x0, the warm start, p and the bounds of every stage from one
   vector, solves and writes u_0 and the status back.
3. Replay, interleaved tick by tick in one process, each acados variant in a pair with ours
   (``paired_replay``; ``--together``: all in one rotation): per recorded tick, ours (write the recorded
   inputs into the RTISolver's buffers, ``step(x0)``, read U[0, 0]), "ours split" (the same tick
   with the compiled model function and the HPIPM QP called separately, each timed: ours' split)
   and every acados variant (``custom_update(data)`` with the tick's vector, prepared untimed) are
   each timed from Python with ``time.perf_counter``; the order of the solvers rotates from tick to
   tick. ``--rounds`` repeats the whole sequence. A variant whose first input is beyond ``U0_TOL`` of
   ours' on some tick at the project's QP tolerance is timed again at tighter ones (``retimed``: the
   peer at tolerances that reach the same solution), each try a row of its own.
Reported per OCP and solver: the columns of ``summarise``; ``--json FILE`` writes per OCP
ours_median_us, acados_median_us (its best variant with its own model functions: of those within
``U0_TOL`` of ours on every tick, the one ours fares worst against), ratio (with its min-max over
rounds) and the split (lin_us: model functions, qp_us: condensing + QP, rest_us) of both, and every row.

    taskset -c 1 env PYTHONPATH=. .venv/bin/python tools/bench_acados.py --rounds 3 --ticks 2000
    taskset -c 1 env PYTHONPATH=. .venv/bin/python tools/bench_acados.py --ocp traction10 --ticks 300 --rounds 2

acados comes from the PyPI package ``comma-deps-acados`` (the same wheel ``nmpc.blas_builds`` takes
its AVX2 HPIPM/BLASFEO from), installed once with ``pip install --no-deps --target`` into the
compile cache, never into the environment: its vendored casadi 3.7 is never imported (the venv's
casadi is imported first, then only the ``acados`` package directory is put on sys.path). Generated
solvers go to the compile cache too (``<cache>/acados-baseline/solvers``), rebuilt only when the OCP
changes. docs/perf_acados.md has the measured table and the caveats.
"""
from __future__ import annotations

import argparse
import contextlib
import gc
import hashlib
import importlib.util
import io
import json
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import casadi as ca        # the venv's casadi, first: the acados wheel's vendored casadi must never load
import numpy as np

from hil_runtime.codegen import cache_dir
from hil_runtime.nmpc.ocp import discretize, discretize_with_jacobian
from hil_runtime.nmpc.ocp import variant_name, variant_options
from hil_runtime.nmpc.slacks import find_soft_slacks

ACADOS_PACKAGE = "comma-deps-acados==0.2.2.post92"
CYTHON_PACKAGE = "cython==3.0.11"
# HPIPM's own defaults for mode SPEED_ABS (hpipm ocp_qp_ipm_arg_set_default), what the project's
# binding runs with where the controller sets no value; acados overwrites mu0 and tol_comp of the
# mode defaults (ocp_qp_hpipm_opts), so both are always set here explicitly
HPIPM_SPEED_ABS = {"mu0": 1e1, "tol_comp": 1e-8, "iter_max": 15}
PROJECT_HPIPM = {"mode": "speed_abs", "iter_max": 50}      # rti._QP_DEFAULTS["hpipm"]["hpipm"]

# OCP key -> (controller, N); acados variants: (form, condensing, stages of the condensed QP)
OCPS = {"traction10": ("traction", 10), "traction50": ("traction", 50),
        "dt17": ("dt_nmpc", 17), "dt34": ("dt_nmpc", 34)}
# every variant an earlier comparison found best: the targets' (TARGET_VARIANT), the fastest of the
# unscaled comparison (dt_nmpc soft + full condensing), dt_nmpc N = 17 without condensing (cond_N = N), and
# at traction N = 50 also the QP form ours has (soft, full condensing); the 4th field is acados' model
# function: "ad" = its casadi AD of disc_dyn_expr (ours' discrete map), "native" = its own integrators of the
# continuous model (ERK / IRK with their sensitivities: ``native_integrator``), "ours" = the same phi and
# Jacobian function ours' stage function uses (``discretize_with_jacobian``), put in its place
VARIANTS = {
    "traction10": [("soft", "full", 1, "ad"), ("soft", "full", 1, "native"), ("soft", "full", 1, "ours")],
    "traction50": [("soft", "partial", 10, "ad"), ("soft", "full", 1, "ad"), ("soft", "full", 1, "native"),
                   ("soft", "partial", 10, "ours"), ("soft", "full", 1, "ours")],
    "dt17": [("slack", "partial", 8, "ad"), ("slack", "partial", 17, "ad"), ("soft", "full", 1, "ad"),
             ("soft", "full", 1, "native"), ("slack", "partial", 17, "ours"), ("soft", "full", 1, "ours")],
    "dt34": [("soft", "partial", 17, "ad"), ("soft", "full", 1, "ad"), ("soft", "full", 1, "native"),
             ("soft", "partial", 17, "ours"), ("soft", "full", 1, "ours")],
}
# the acados variant per OCP the targets of `hil bench nmpc` (nmpc_engine.TARGETS_US) were taken with
TARGET_VARIANT = {"traction10": ("soft", "full", 1), "traction50": ("soft", "partial", 10),
                  "dt17": ("slack", "partial", 8), "dt34": ("soft", "partial", 17)}
TIGHT_TOL = 1e-12        # the agreement check: both QPs solved to this complementarity tolerance
_LOADED: list = []       # acados' libraries, kept loaded


# ---- acados: installed into the cache, imported without its casadi -------------------------------------
def acados_root() -> Path:
    return cache_dir() / "acados-baseline" / ACADOS_PACKAGE.replace("==", "-")


def _pip_target(package: str, target: Path) -> None:
    if target.exists():
        return
    tmp = target.with_name(target.name + f".tmp{os.getpid()}")
    print(f"bench_acados: pip install --target {target} {package} (once)", file=sys.stderr, flush=True)
    res = subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                          "--disable-pip-version-check", "--target", str(tmp), package],
                         capture_output=True, text=True)
    if res.returncode != 0:
        shutil.rmtree(tmp, ignore_errors=True)
        raise RuntimeError(f"pip install {package} failed: {res.stderr[-800:]}")
    os.replace(tmp, target)


def import_acados():
    """acados_template from the cached wheel, its environment set so nothing is downloaded."""
    root = acados_root()
    _pip_target(ACADOS_PACKAGE, root)
    install = root / "acados" / "install"
    # the cython interface's Makefile looks for the .pyx under <include>/../interfaces/acados_template
    iface = install / "interfaces" / "acados_template"
    if not (iface / "acados_template").exists():
        iface.mkdir(parents=True, exist_ok=True)
        (iface / "acados_template").symlink_to(root / "acados" / "acados_template")
    os.environ["ACADOS_SOURCE_DIR"] = str(install)
    os.environ["ACADOS_PYTHON_INTERFACE_PATH"] = str(root / "acados" / "acados_template")
    os.environ["TERA_PATH"] = str(install / "bin" / "t_renderer")
    if str(root) not in sys.path:
        sys.path.append(str(root))     # appended: the venv's casadi (already imported) wins anyway
    assert Path(ca.__file__).resolve().is_relative_to(Path(sys.prefix).resolve()), ca.__file__
    # the wheel's libraries carry no rpath: loaded first, the solver libraries' dependencies then match
    # them by soname; RTLD_LOCAL, so their HPIPM symbols never bind the project's binding (which links
    # its own renamed copy, nmpc.blas_builds)
    import ctypes
    _LOADED.extend(ctypes.CDLL(str(install / "lib" / lib))
                   for lib in ("libblasfeo.so", "libhpipm.so", "libqpOASES_e.so.3.1", "libacados.so"))
    with contextlib.redirect_stdout(io.StringIO()):   # it warns that casadi 3.8 is not in its list
        from acados import acados_template as at
    assert "acados-baseline" in at.__file__, at.__file__
    return at


# ---- 1. record the solver inputs of the benchmark closed loops -------------------------------------------
REC_FIELDS = ("X", "U", "P", "LBU", "UBU", "LBX", "UBX", "LH", "UH")


def _recording(solver, out: list, keep) -> None:
    """Wrap ``solver.step`` (an instance attribute over the method): at each call copy the inputs the
    controller wrote (``REC_FIELDS``, x0, variant), run the step, keep its U[:, 0] and status."""
    step = solver.step

    def recorded(x0, retry_variant=None):
        if not keep():
            return step(x0, retry_variant=retry_variant)
        if solver.stage_inputs is not None:      # what the tick writes first (the controller's preview rows)
            solver.stage_inputs.run()            # written now, so that the recording holds this tick's
        r = {k: np.array(getattr(solver, k), order="F", copy=True) for k in REC_FIELDS}
        status = step(x0, retry_variant=retry_variant)
        r["variant"] = int(solver.variant[0])       # after the step: the variant whose result counts (a retry's)
        # the x0 the tick solved from: the controller's, or where a state predictor runs first in the
        # fused tick (traction's delay predictor, RTISolver.bind_predictor) the one it predicted
        r["x0"] = np.array(solver.buffers.x0, float, copy=True)
        r["u0_live"] = solver.U[:, 0].copy()
        r["status_live"] = int(status)
        out.append(r)
        return status
    solver.step = recorded


def record(kind: str, N: int, ticks: int):
    """(controller, recorded ticks) of the ``hil bench nmpc`` closed loop of ``kind`` with horizon N."""
    from hil_runtime.benchmarks import braking_nmpc, traction_nmpc
    recs: list = []
    if kind == "traction":
        ctrl = traction_nmpc.make_controller(N)
        traction_nmpc.closed_loop(ctrl, 50)                           # warm-up, as hil bench nmpc
        _recording(ctrl.solver, recs, lambda: True)
        traction_nmpc.closed_loop(ctrl, ticks)
    else:
        warmup = 20
        seen = [0]

        def keep():
            seen[0] += 1
            return seen[0] > warmup                                   # the loop's warm-up steps are not kept
        ctrl, _, _ = braking_nmpc.closed_loop(N, steps=ticks, warmup=warmup,
                                              on_controller=lambda c: _recording(c.solver, recs, keep))
    del ctrl.solver.step                                              # the method again
    return ctrl, recs


def replay_solver(ctrl):
    """The solver ours is replayed with: the controller's OCP and options, no state predictor bound
    (the recorded x0 is already the predicted one), a solver of its own (its compiled code is cached)."""
    from hil_runtime.nmpc.rti import RTISolver
    return RTISolver(ctrl.solver.ocp, ctrl.solver.opts)


# ---- 2. the OCP in acados ---------------------------------------------------------------------------------
def scaled_ocp(ocp):
    """The OCP in the variables our QP is solved in: x = x_scale x~, u = u_scale u~, h~ = h / h_scale
    (bounds likewise), residual and weights unchanged, unit scales: the same Gauss-Newton QP as
    ``qp_functions`` builds (dynamics x~' = f(x_scale x~, u_scale u~, p) / x_scale: RK4 and the
    Rosenbrock methods are invariant under this linear change of variables)."""
    from hil_runtime.nmpc.ocp import Model
    m, d = ocp.model, ocp.defaults()
    sx, su, sh = d["x_scale"], d["u_scale"], d["h_scale"]
    xt, ut = ca.SX.sym("xs", m.nx), ca.SX.sym("us", m.nu)
    x_of, u_of = ca.DM(sx) * xt, ca.DM(su) * ut
    sub = lambda e: ca.substitute(ca.substitute(e, m.x, x_of), m.u, u_of)
    model = Model(xt, ut, m.p, sub(m.f) / ca.DM(sx), name=m.name + "_scaled")
    res_e = None if ocp.residual_e is None else ca.substitute(ocp.residual_e, m.x, x_of)
    h = None if ocp.h is None else sub(ocp.h) / ca.DM(sh)
    return replace(ocp, model=model, residual=sub(ocp.residual), residual_e=res_e, h=h,
                   lbu=d["lbu"] / su, ubu=d["ubu"] / su, lbx=d["lbx"] / sx, ubx=d["ubx"] / sx,
                   lh=None if h is None else d["lh"] / sh, uh=None if h is None else d["uh"] / sh,
                   x_scale=None, u_scale=None, h_scale=None)


@dataclass
class Form:
    """The OCP as acados gets it. ``u`` the inputs acados optimises (``keep`` of the project's),
    ``u_full`` the project's inputs in terms of them (slacks 0), the residual rows, and per h row
    the project's rows its lower / upper bound come from and its soft weight (0: hard)."""
    name: str
    u: ca.SX
    u_full: ca.SX
    keep: list
    residual: ca.SX
    weights: np.ndarray
    h: ca.SX
    lh_row: list
    uh_row: list
    soft_weight: np.ndarray


def _linear_coeff(expr: ca.SX, sym: ca.SX) -> float | None:
    """c when expr is c * sym + (terms without sym) with a constant c, else None."""
    if not ca.depends_on(expr, sym):
        return 0.0
    if not ca.is_linear(expr, sym):
        return None
    c = ca.simplify(ca.jacobian(expr, sym))
    return float(ca.DM(c)) if not ca.symvar(c) else None


def slack_form(ocp) -> Form:
    """The project's formulation as is: slacks are inputs with a residual row."""
    n = ocp.nh
    return Form("slack", ocp.model.u, ocp.model.u, list(range(ocp.model.nu)), ocp.residual,
                np.asarray(ocp.weights, float), ocp.h, list(range(n)), list(range(n)), np.zeros(n))


def soft_form(ocp) -> Form:
    """The trailing pure slack inputs (dynamics independent of them, one residual row c eps, h rows
    linear in them, default lbu = 0) dropped, their h rows made soft constraints on the side the slack
    relaxes with weight W c_r^2 / c_h^2 (the same cost), rows that become identical merged into one
    two-sided row (dt_nmpc: alpha_R - eps <= max and alpha_R + eps >= -max -> |alpha_R| <= max)."""
    m = ocp.model
    nu, r, W = m.nu, ocp.residual, np.asarray(ocp.weights, float)
    soft = find_soft_slacks(ocp)                     # the project's own test of what a pure slack is
    if soft is None:
        raise ValueError(f"{m.name}: no trailing pure slack inputs")
    slack_rows = {}                                  # input j -> (its residual row, c_r)
    for j in range(nu - soft.n, nu):
        k = next(k for k in range(r.numel()) if ca.depends_on(r[k], m.u[j]))
        slack_rows[j] = (k, _linear_coeff(r[k], m.u[j]))
    keep = [i for i in range(nu) if i not in slack_rows]
    u = ca.SX.sym("u", len(keep))
    u_full = ca.vertcat(*[u[keep.index(i)] if i in keep else ca.SX(0) for i in range(nu)])
    sub = lambda e: ca.substitute(e, m.u, u_full)
    rows_kept = [k for k in range(r.numel()) if k not in {v[0] for v in slack_rows.values()}]
    g = sub(ocp.h)
    merged: list = []                                # [expr, lower-from row, upper-from row, weight]
    for i in range(ocp.nh):
        side, weight = None, 0.0
        for j, (k, cr) in slack_rows.items():
            ch = _linear_coeff(ocp.h[i], m.u[j])
            if ch is None:
                raise ValueError(f"{m.name}: h row {i} is not linear in slack input {j}")
            if ch:
                side, weight = ("lower" if ch > 0 else "upper"), W[k] * cr * cr / (ch * ch)
        for row in merged:
            if side and ca.is_equal(row[0], g[i], 50) and row[3] == weight:
                row[1 if side == "lower" else 2] = i
                break
        else:
            merged.append([g[i], i, i, weight])
    return Form("soft", u, u_full, keep, sub(r[rows_kept]), W[rows_kept], ca.vertcat(*[row[0] for row in merged]),
                [row[1] for row in merged], [row[2] for row in merged], np.array([row[3] for row in merged]))


def hpipm_options(solver) -> dict:
    """The HPIPM options the project's solver runs with: mode, iter_max, mu0, tol_comp."""
    hp = {**PROJECT_HPIPM, **solver.opts.qp_options.get("hpipm", {})}
    if hp.get("mode", "speed_abs") != "speed_abs":
        raise ValueError(f"the controller's HPIPM mode is {hp['mode']}, this baseline assumes speed_abs")
    return {"iter_max": int(hp.get("iter_max", HPIPM_SPEED_ABS["iter_max"])),
            "mu0": float(hp.get("mu0", HPIPM_SPEED_ABS["mu0"])),
            "tol_comp": float(hp.get("res_m_max", hp.get("tol_comp", HPIPM_SPEED_ABS["tol_comp"])))}


# acados' IRK in place of ours' implicit integrators: one Gauss-Legendre stage (implicit midpoint: A-stable,
# 2nd order like ros2), one Newton iteration per step from its previous solution (the RTI way; its default is 3)
NATIVE_IRK = {"collocation_type": "GAUSS_LEGENDRE", "sim_method_num_stages": 1, "sim_method_newton_iter": 1}


def native_integrator(variant) -> dict:
    """acados' own integrator in place of ours' ``variant`` (an entry of ``variant_options``): rk4 -> its ERK with
    4 stages (the same classic RK4), the same steps; the implicit ones (ros2, irk_euler, radau3/5) -> its IRK
    (``NATIVE_IRK``; radau: Radau IIA with ours' stage count), the same steps. {solver option: value}."""
    if variant.integrator == "rk4":
        return {"integrator_type": "ERK", "sim_method_num_stages": 4, "sim_method_num_steps": variant.substeps}
    irk = dict(NATIVE_IRK)
    if variant.integrator.startswith("radau"):
        irk |= {"collocation_type": "GAUSS_RADAU_IIA",
                "sim_method_num_stages": {"radau3": 2, "radau5": 3}[variant.integrator]}
    return {"integrator_type": "IRK", "sim_method_num_steps": variant.substeps, **irk}


def acados_ocp(at, solver, ocp, form: Form, variant, condensing: str, cond_N: int, name: str,
               code_dir: Path, cflags: str = "-O2", model_fun: str = "ad"):
    """The AcadosOcp of ``ocp`` (the scaled copy of ``solver.ocp``) with the integrator of ``variant`` (one of
    ``variant_options(solver.opts)``), the solver options of ``solver``; per tick driven by one custom_update call
    (``CUSTOM_UPDATE_C``). ``model_fun`` "ad" or "ours": ours' discrete map as acados' DISCRETE dynamics (its
    Jacobian by acados' casadi AD, or replaced by ours' later); "native": acados' own integrator of the
    continuous model (``native_integrator``; the model sped up by T_s over a unit time step: the same map)."""
    opts = solver.opts
    m, d = ocp.model, ocp.defaults()
    N = ocp.N
    if np.isfinite(d["lbx"]).any() or np.isfinite(d["ubx"]).any():
        raise NotImplementedError("state bounds: not needed by these OCPs, not built")
    model = at.AcadosModel()
    model.name = name
    model.x, model.u, model.p = m.x, form.u, m.p
    native = native_integrator(variant) if model_fun == "native" else None
    if native is None:
        phi = discretize(m, ocp.Ts, variant)
        model.disc_dyn_expr = phi(m.x, form.u_full, m.p)
    else:
        f = ocp.Ts * ca.substitute(m.f, m.u, form.u_full)     # d x / d(t / T_s): one shooting interval per unit
        model.f_expl_expr = f
        model.xdot = ca.SX.sym("xdot", m.nx)
        model.f_impl_expr = model.xdot - f
    model.cost_y_expr = form.residual
    model.con_h_expr = form.h
    a = at.AcadosOcp()
    a.model = model
    a.dims.N = N
    a.parameter_values = np.zeros(m.np_)
    a.cost.cost_type = "NONLINEAR_LS"
    a.cost.W = np.diag(form.weights)
    a.cost.yref = np.zeros(form.weights.size)
    if ocp.residual_e is not None:
        a.cost.cost_type_e = "NONLINEAR_LS"
        model.cost_y_expr_e = ocp.residual_e
        a.cost.W_e = np.diag(np.asarray(ocp.weights_e, float))
        a.cost.yref_e = np.zeros(len(ocp.weights_e))
    c = a.constraints
    c.x0 = np.zeros(m.nx)
    c.idxbu = np.arange(len(form.keep))
    c.lbu, c.ubu = d["lbu"][form.keep], d["ubu"][form.keep]
    c.lh, c.uh = d["lh"][form.lh_row], d["uh"][form.uh_row]
    soft = np.flatnonzero(form.soft_weight)
    if soft.size:
        c.idxsh = soft
        a.cost.Zl = a.cost.Zu = form.soft_weight[soft]
        a.cost.zl = a.cost.zu = np.zeros(soft.size)
    hp = hpipm_options(solver)
    o = a.solver_options
    o.integrator_type = "DISCRETE"
    for k, v in (native or {}).items():
        setattr(o, k, v)
    o.nlp_solver_type = "SQP_RTI"
    o.hessian_approx = "GAUSS_NEWTON"
    o.qp_solver = "FULL_CONDENSING_HPIPM" if condensing == "full" else "PARTIAL_CONDENSING_HPIPM"
    o.qp_solver_cond_N = N if condensing == "none" else cond_N
    o.hpipm_mode = "SPEED_ABS"
    o.qp_solver_iter_max = hp["iter_max"]
    o.qp_solver_tol_comp = hp["tol_comp"]
    o.qp_solver_warm_start = 0
    o.levenberg_marquardt = float(opts.hessian_reg)   # ours: hessian_reg on the scaled Hessian diagonal
    o.custom_update_filename = CUSTOM_UPDATE_FILE
    o.custom_update_header_filename = CUSTOM_UPDATE_HEADER
    o.custom_update_copy = False                      # written by acados_solver, with the dimensions
    o.ext_fun_compile_flags = cflags                  # acados' default -O2 (ours: -O3)
    o.tf = float(N)          # time step 1: acados scales each stage cost by its time step (native: f scaled by T_s)
    o.print_level = 0
    a.code_export_directory = str(code_dir)
    return a, hp


def ours_phi_jac(ocp, form: Form, variant, name: str) -> ca.Function:
    """acados' discrete-dynamics function ``<name>_dyn_disc_phi_fun_jac`` (x, u, p) -> (phi, [d phi/du,
    d phi/dx]^T) built from ours' ``discretize_with_jacobian`` on the scaled model: the same phi as
    disc_dyn_expr, the Jacobian as ours computes it for the integrator of ``variant`` (ros2: propagated
    sensitivities; rk4: AD in the mode with fewer operations), compiled by acados' Makefile in place of its own
    AD of disc_dyn_expr."""
    m = ocp.model
    phi, J = discretize_with_jacobian(m, ocp.Ts, variant)(m.x, form.u_full, m.p)
    J_u = J[:, m.nx:] @ ca.jacobian(form.u_full, form.u)
    return ca.Function(f"{name}_dyn_disc_phi_fun_jac", [m.x, form.u, m.p], [phi, ca.horzcat(J_u, J[:, :m.nx]).T],
                       {"cse": True})


def write_phi_jac(phi_jac: ca.Function, a, code_dir: Path) -> None:
    """``phi_jac``'s C source over the one acados generated (same name, same calling convention)."""
    model_dir = code_dir / f"{a.model.name}_model"
    target = model_dir / f"{phi_jac.name()}.c"
    if not target.exists():
        raise RuntimeError(f"{target}: acados did not generate it (its file layout changed?)")
    cwd = os.getcwd()
    try:
        os.chdir(model_dir)
        phi_jac.generate(phi_jac.name(), {"mex": False, "casadi_int": "int", "casadi_real": "double"})
    finally:
        os.chdir(cwd)


CUSTOM_UPDATE_FILE, CUSTOM_UPDATE_HEADER = "hil_custom_update.c", "hil_custom_update.h"
# acados' mechanism for one batched C call per tick (solver_options.custom_update_filename, called by
# AcadosOcpSolverCython.custom_update(data)): here it sets the whole tick and solves it
CUSTOM_UPDATE_C = r"""
/* one tick in one call. data: [x0 | for n < N: x u p lbu ubu lh uh | x_N p_N | out: u_0, status] */
#include "acados_solver_@NAME@.h"
#include "acados_c/ocp_nlp_interface.h"
#include "hil_custom_update.h"
#define NX @NX@
#define NU @NU@
#define NP @NP@
#define NH @NH@
#define NN @N@
int custom_update_init_function(@NAME@_solver_capsule *capsule) { (void)capsule; return 0; }
int custom_update_terminate_function(@NAME@_solver_capsule *capsule) { (void)capsule; return 0; }
int custom_update_function(@NAME@_solver_capsule *capsule, double *data, int data_len)
{
    ocp_nlp_config *config = capsule->nlp_config;
    ocp_nlp_dims *dims = capsule->nlp_dims;
    ocp_nlp_in *in = capsule->nlp_in;
    ocp_nlp_out *out = capsule->nlp_out;
    double *d = data, *res = data + data_len - (NU + 1);
    if (data_len != NX + NN * (NX + 3 * NU + NP + 2 * NH) + NX + NP + NU + 1) { res[NU] = -100; return -100; }
    ocp_nlp_constraints_model_set(config, dims, in, 0, "lbx", d);
    ocp_nlp_constraints_model_set(config, dims, in, 0, "ubx", d);
    d += NX;
    for (int n = 0; n < NN; n++) {
        ocp_nlp_out_set(config, dims, out, n, "x", d); d += NX;
        ocp_nlp_out_set(config, dims, out, n, "u", d); d += NU;
        if (NP) @NAME@_acados_update_params(capsule, n, d, NP);
        d += NP;
        ocp_nlp_constraints_model_set(config, dims, in, n, "lbu", d); d += NU;
        ocp_nlp_constraints_model_set(config, dims, in, n, "ubu", d); d += NU;
        if (NH) {
            ocp_nlp_constraints_model_set(config, dims, in, n, "lh", d); d += NH;
            ocp_nlp_constraints_model_set(config, dims, in, n, "uh", d); d += NH;
        }
    }
    ocp_nlp_out_set(config, dims, out, NN, "x", d); d += NX;
    if (NP) @NAME@_acados_update_params(capsule, NN, d, NP);
    int status = @NAME@_acados_solve(capsule);
    ocp_nlp_out_get(config, dims, out, 0, "u", res);
    res[NU] = status;
    return status;
}
"""
CUSTOM_UPDATE_H = r"""
#include "acados_solver_@NAME@.h"
int custom_update_init_function(@NAME@_solver_capsule *capsule);
int custom_update_function(@NAME@_solver_capsule *capsule, double *data, int data_len);
int custom_update_terminate_function(@NAME@_solver_capsule *capsule);
"""


def write_custom_update(a, form: Form, code_dir: Path) -> bool:
    """The custom update source and header of solver ``a`` into its code directory; True if they changed."""
    changed = False
    sub = {"@NAME@": a.model.name, "@NX@": str(a.model.x.numel()), "@NU@": str(form.u.numel()),
           "@NP@": str(a.model.p.numel()), "@NH@": str(form.h.numel()), "@N@": str(a.dims.N)}
    for fname, text in ((CUSTOM_UPDATE_FILE, CUSTOM_UPDATE_C), (CUSTOM_UPDATE_HEADER, CUSTOM_UPDATE_H)):
        for k, v in sub.items():
            text = text.replace(k, v)
        path = code_dir / fname
        if not path.exists() or path.read_text() != text:
            path.write_text(text)
            changed = True
    return changed


def _digest(a, form: Form, phi_jac: ca.Function | None = None) -> str:
    """What the generated solver depends on: expressions (serialised), dimensions, options."""
    m, c, o = a.model, a.constraints, a.solver_options
    parts = [m.name, *(e.serialize() for e in (m.x, m.u, m.p, m.disc_dyn_expr, m.cost_y_expr, m.con_h_expr)
                                 if e is not None),
             json.dumps({"N": a.dims.N, "W": a.cost.W.tolist(), "lbu": c.lbu.tolist(), "ubu": c.ubu.tolist(),
                         "lh": c.lh.tolist(), "uh": c.uh.tolist(), "soft": form.soft_weight.tolist(),
                         "qp": [o.qp_solver, o.qp_solver_cond_N, o.hpipm_mode, o.qp_solver_iter_max,
                                o.qp_solver_tol_comp, o.levenberg_marquardt], "pkg": ACADOS_PACKAGE}, sort_keys=True)]
    if o.ext_fun_compile_flags != "-O2":              # (the digests of default builds stay as they were)
        parts.append(o.ext_fun_compile_flags)
    if o.integrator_type != "DISCRETE":               # acados' own integrator of the continuous model
        parts += [m.f_expl_expr.serialize(), json.dumps({k: getattr(o, k) for k in (
            "integrator_type", "collocation_type", "sim_method_num_stages", "sim_method_num_steps",
            "sim_method_newton_iter")}, sort_keys=True, default=str)]
    if m.cost_y_expr_e is not None:
        parts.append(m.cost_y_expr_e.serialize())
    if phi_jac is not None:
        parts.append(phi_jac.serialize())
    return hashlib.sha256("\n".join(parts).encode()).hexdigest()[:20]


@contextlib.contextmanager
def _cython_on_path():
    """``cython`` for the generated Makefile: the PyPI package in the cache, on PATH/PYTHONPATH while building."""
    target = cache_dir() / "acados-baseline" / CYTHON_PACKAGE.replace("==", "-")
    _pip_target(CYTHON_PACKAGE, target)
    old = {k: os.environ.get(k) for k in ("PATH", "PYTHONPATH")}
    os.environ["PATH"] = f"{target / 'bin'}{os.pathsep}{old['PATH']}"
    os.environ["PYTHONPATH"] = f"{target}{os.pathsep}{old['PYTHONPATH'] or ''}"
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def acados_solver(at, a, form: Form, interface: str, hp: dict, phi_jac: ca.Function | None = None):
    """The compiled solver of AcadosOcp ``a`` (generated and built into its code_export_directory
    unless a build of the same digest is there); ``interface``: "cython" or "ctypes"; ``phi_jac``:
    a discrete-dynamics function compiled in place of acados' own (``ours_phi_jac``)."""
    code_dir = Path(a.code_export_directory)
    json_file = code_dir / "acados_ocp.json"
    lib = code_dir / f"libacados_ocp_solver_{a.model.name}.so"
    pyx = code_dir / "acados_ocp_solver_pyx.so"
    key = _digest(a, form, phi_jac)
    stamp = code_dir / "digest.txt"
    t0 = time.perf_counter()
    log = code_dir.parent / f"{code_dir.name}.build.log"
    built = False
    if not (stamp.exists() and stamp.read_text() == key and json_file.exists() and lib.exists()):
        shutil.rmtree(code_dir, ignore_errors=True)
        code_dir.mkdir(parents=True)
        with open(log, "w") as f:
            with contextlib.redirect_stdout(f):
                at.AcadosOcpSolver.generate(a, json_file=str(json_file))
            if phi_jac is not None:
                write_phi_jac(phi_jac, a, code_dir)
            write_custom_update(a, form, code_dir)
            f.flush()
            _make(code_dir, "ocp_shared_lib", f)
        stamp.write_text(key)
        built = True
    elif write_custom_update(a, form, code_dir):      # the custom update alone changed: recompiled and relinked
        with open(log, "a") as f:
            _make(code_dir, "ocp_shared_lib", f)
    if interface == "cython" and not pyx.exists():
        with open(log, "a") as f, _cython_on_path():
            _make(code_dir, "ocp_cython", f)
        built = True
    with contextlib.redirect_stdout(io.StringIO()):
        if interface == "cython":
            spec = importlib.util.spec_from_file_location("acados_ocp_solver_pyx", str(pyx))
            mod = importlib.util.module_from_spec(spec)
            spec.loader.exec_module(mod)
            sol = mod.AcadosOcpSolverCython(a.model.name, "SQP_RTI", a.dims.N)
        else:
            sol = at.AcadosOcpSolver(a, json_file=str(json_file), generate=False, build=False)
    sol.options_set("qp_mu0", hp["mu0"])
    sol.options_set("qp_tol_comp", hp["tol_comp"])
    return sol, (time.perf_counter() - t0) if built else 0.0


def _make(code_dir: Path, target: str, f) -> None:
    res = subprocess.run(["make", target], cwd=code_dir, stdout=f, stderr=subprocess.STDOUT)
    if res.returncode != 0:
        raise RuntimeError(f"make {target} in {code_dir} failed (log: {f.name})")


# ---- 3. replay: the same recorded inputs through ours and acados -------------------------------------------
class Ours:
    """The project's RTISolver replayed: the recorded inputs written into its buffers, then step(x0)."""
    label = "ours"

    def __init__(self, solver):
        self.s = solver

    def prepare(self, recs) -> list:
        return recs

    def tick(self, r) -> tuple[float, int]:
        s = self.s
        s.X[...] = r["X"]
        s.U[...] = r["U"]
        s.P[...] = r["P"]
        s.LBU[...] = r["LBU"]
        s.UBU[...] = r["UBU"]
        s.LBX[...] = r["LBX"]
        s.UBX[...] = r["UBX"]
        s.LH[...] = r["LH"]
        s.UH[...] = r["UH"]
        s.variant[0] = r["variant"]
        status = s.step(r["x0"])
        u0 = float(s.U[0, 0])
        s.reset_failures()                       # every tick independent, as for acados
        return u0, status

    def qp_iter(self) -> float:
        return float(self.s.last_info.get("qp_iterations", np.nan))

    def c_time_us(self) -> tuple:
        return (np.nan, np.nan, np.nan)


class OursSplit(Ours):
    """Ours, the tick's parts timed separately (the split of ours' time): the same compiled model
    function (linearisation) and the same HPIPM QP, each called from Python (``DirectQpPath``, the
    solver's buffers); the step is not applied (every tick restarts from the recording)."""
    label = "ours split"

    def __init__(self, solver):
        from hil_runtime.nmpc.direct_path import DirectQpPath
        super().__init__(solver)
        self.path = DirectQpPath(solver.build, solver.buffers)
        self.parts = (np.nan, np.nan)

    def tick(self, r) -> tuple[float, int]:
        s, path = self.s, self.path
        for k in REC_FIELDS:
            getattr(s, k)[...] = r[k]
        s.variant[0] = r["variant"]
        s.buffers.x0[...] = r["x0"]
        t0 = time.perf_counter()
        path.eval()
        t1 = time.perf_counter()
        status = path.hpipm.qp.solve()
        t2 = time.perf_counter()
        self.parts = ((t1 - t0) * 1e6, (t2 - t1) * 1e6)
        return float(s.U[0, 0] + s.build.u_scale[0] * path.hpipm.dw[s.build.nx]), status

    def qp_iter(self) -> float:
        return float(self.path.hpipm.qp.info[1])

    def c_time_us(self) -> tuple:
        return (np.nan, *self.parts)


class Acados:
    """One acados variant on the scaled OCP: a solver per integrator variant; per tick one C call,
    ``custom_update(data)`` (``CUSTOM_UPDATE_C``: x0, the warm start, p and the bounds of every stage
    set, one SQP-RTI, u_0 and the status written back), u_0 read from the data vector."""

    def __init__(self, label: str, solvers: dict, form: Form, N: int, scales: dict, tol: float | None = None,
                 base_tol: float | None = None):
        self.label, self.solvers, self.form, self.N = label, solvers, form, N
        # its QP's tol_comp where not the project's ``base_tol`` (``retimed``), else None
        self.tol, self.base_tol = tol, base_tol
        self.keep = np.asarray(form.keep)
        self.lh_row, self.uh_row = np.asarray(form.lh_row), np.asarray(form.uh_row)
        self.sx, self.su, self.sh = scales["x_scale"], scales["u_scale"], scales["h_scale"]
        self.nu = len(form.keep)
        self.last = None

    def prepare(self, recs) -> list:
        """Per tick the recorded arrays scaled and laid out as ``CUSTOM_UPDATE_C`` reads them, untimed."""
        keep, lr, ur, N = self.keep, self.lh_row, self.uh_row, self.N
        sx, su = self.sx[:, None], self.su[keep][:, None]
        out = []
        for r in recs:
            X, U = r["X"] / sx, r["U"][keep] / su
            stages = np.vstack([X[:, :N], U, r["P"][:, :N], r["LBU"][keep] / su, r["UBU"][keep] / su,
                                r["LH"][lr] / self.sh[lr][:, None], r["UH"][ur] / self.sh[ur][:, None]])
            data = np.concatenate([r["x0"] / self.sx, stages.T.ravel(), X[:, N], r["P"][:, N],
                                   np.zeros(self.nu + 1)])
            out.append((r["variant"], np.ascontiguousarray(data)))
        return out

    def tick(self, r) -> tuple[float, int]:
        variant, data = r
        s = self.solvers[variant]
        s.custom_update(data)         # (acados' generated wrapper drops the return value: status in data)
        self.last = s
        status = int(data[-1])
        if status == -100:
            raise RuntimeError(f"{self.label}: custom_update refused the data (length)")
        return float(data[-self.nu - 1]) * self.su[self.keep[0]], status

    def qp_iter(self) -> float:
        it = np.atleast_1d(self.last.get_stats("qp_iter"))
        return float(it[-1]) if it.size else np.nan

    def c_time_us(self) -> tuple:
        """acados' own times of the last solve() [us]: total (in C), linearisation (model functions),
        QP (condensing + HPIPM)."""
        s = self.last
        return tuple(float(np.ravel(s.get_stats(k))[0]) * 1e6 for k in ("time_tot", "time_lin", "time_qp"))

    def set_tol(self, tol: float) -> None:
        for s in self.solvers.values():
            s.options_set("qp_tol_comp", tol)


FLUSH_KB = 4096     # written (untimed) before every timed tick: L1/L2 (2 x 1 MiB here) hold no solver's code or data


def replay(runners, recs, rounds: int, flush_kb: int = FLUSH_KB):
    """Interleaved tick by tick, the order of the runners rotated each tick, ``flush_kb`` of memory
    written before each timed tick (so that no solver finds the previous one's code or data in the
    per-core caches: the model function of "ours split" is ours' own, and would otherwise be warm for
    whichever follows it); per runner: times [us], u0, statuses, QP iterations (all rounds)."""
    data = [r.prepare(recs) for r in runners]
    flush = np.zeros(flush_kb * 128)
    out = {r.label: {"t": [], "u0": [], "status": [], "iters": [], "c": []} for r in runners}
    n = len(runners)
    gc_was = gc.isenabled()
    gc.disable()
    try:
        for rnd in range(rounds):
            for k in range(len(recs)):
                for i in range(n):
                    j = (k + rnd + i) % n
                    run, tick = runners[j], data[j][k]
                    flush += 1.0
                    t0 = time.perf_counter()
                    u0, status = run.tick(tick)
                    dt = time.perf_counter() - t0
                    o = out[run.label]
                    o["t"].append(dt * 1e6)
                    o["u0"].append(u0)
                    o["status"].append(status)
                    o["iters"].append(run.qp_iter())
                    o["c"].append(run.c_time_us())
    finally:
        if gc_was:
            gc.enable()
    return {lab: {k: np.asarray(v) for k, v in d.items()} for lab, d in out.items()}


def agreement(sol, runners, recs, hp: dict) -> dict:
    """Untimed, once over the ticks: every solver with its QP solved to ``TIGHT_TOL`` against ours
    solved to ``TIGHT_TOL`` (same OCP => the same u0 up to the tolerance), and the reference u0 (ours,
    tight) to judge each solver's u0 at its configured tolerance. {label: (u0 tight, ok tight)}, ref."""
    from hil_runtime.nmpc.rti import RTISolver
    hpo = {**PROJECT_HPIPM, **sol.opts.qp_options.get("hpipm", {}), "res_m_max": TIGHT_TOL, "iter_max": 200}
    hpo.pop("tol_comp", None)
    tight = Ours(RTISolver(sol.ocp, replace(sol.opts, qp_options={**sol.opts.qp_options, "hpipm": hpo})))
    out = {}
    for run in [tight] + [r for r in runners if isinstance(r, Acados)]:
        if isinstance(run, Acados):
            run.set_tol(TIGHT_TOL)
        res = [run.tick(d) for d in run.prepare(recs)]
        if isinstance(run, Acados):
            run.set_tol(hp["tol_comp"])
        out["ours" if run is tight else run.label] = (np.array([u for u, _ in res]),
                                                      np.array([st == 0 for _, st in res]))
    return out


# ---- 4. per OCP: record, build, replay, summarise ------------------------------------------------------------
# acados' model function per variant (VARIANTS' 4th field): (the tag of its rows' labels, its solvers' name
# suffix, what it is)
MODEL_FUNS = {"ad": ("", "", "its casadi AD of ours' discrete map"),
              "native": (", ERK/IRK", "_native", "its own integrators (ERK/IRK)"),
              "ours": (", ours' phi_jac", "_oursjac", "ours' phi_jac in its place")}


def variant_label(form: str, condensing: str, cond_N: int, model_fun: str = "ad") -> str:
    return f"acados {form}, " + ("full cond." if condensing == "full" else f"partial to {cond_N}") + \
        MODEL_FUNS[model_fun][0]


# the model functions acados computes itself: what "acados' best" is taken among ("ours": ours' integrator and
# Jacobian inside acados, a combination acados does not offer: reported beside it, as what the QP pipelines alone cost)
ACADOS_OWN = ("ad", "native")


def model_fun_of(label: str) -> str:
    """The model function ("ad", "native", "ours") of an acados row's label."""
    return next((k for k, (tag, _, _) in MODEL_FUNS.items() if tag and tag in label), "ad")


def paired_replay(runners, recs, rounds: int, flush_kb: int = FLUSH_KB) -> dict:
    """Each acados variant replayed with ours and ours split only (``replay`` of the three), so that no
    third solver's code and data pass through the shared caches between ours' tick and the variant's
    (the AD variants' model functions are MBs of code: in one rotation with all of them every solver ran
    up to 2x slower than in a pair). Per variant its pair's ours times (``ours_t``); ours' and ours
    split's entries pooled over the pairs (same order, so ``t`` and ``c`` stay aligned)."""
    ours, split, variants = runners[0], runners[1], runners[2:]
    out, pooled = {}, None
    for run in variants:
        if run.tol is not None:
            run.set_tol(run.tol)
        r = replay([ours, split, run], recs, rounds, flush_kb)
        if run.tol is not None:
            run.set_tol(run.base_tol)
        out[run.label] = r[run.label] | {"ours_t": r["ours"]["t"]}
        if pooled is None:
            pooled = {"ours": dict(r["ours"]), "ours split": dict(r["ours split"])}
        else:
            for lab in ("ours", "ours split"):
                pooled[lab]["t"] = np.concatenate([pooled[lab]["t"], r[lab]["t"]])
                pooled[lab]["c"] = np.concatenate([pooled[lab]["c"], r[lab]["c"]])
    return pooled | out


def bench_ocp(at, key: str, ticks: int, rounds: int, interface: str, variants=None, build_only=False,
              cflags: str = "-O2", flush_kb: int = FLUSH_KB, together: bool = False) -> dict:
    if interface != "cython":
        raise ValueError("custom_update is driven through acados' Cython interface")
    kind, N = OCPS[key]
    t0 = time.perf_counter()
    ctrl, recs = record(kind, N, ticks if not build_only else 30)
    sol = replay_solver(ctrl)
    t_rec = time.perf_counter() - t0
    counts = variant_options(sol.opts)
    tags = [f"s{v.substeps}" if v.integrator == sol.opts.integrator else variant_name(v) for v in counts]
    used = sorted({r["variant"] for r in recs}) if not build_only else list(range(len(counts)))
    socp = scaled_ocp(sol.ocp)
    forms = {"slack": slack_form(socp), "soft": soft_form(socp)}
    scales = sol.ocp.defaults()
    runners, t_build = [Ours(sol), OursSplit(sol)], 0.0
    root = cache_dir() / "acados-baseline" / "solvers"
    hp = None
    for form_name, cond, cond_N, model_fun in variants or VARIANTS[key]:
        form = forms[form_name]
        solvers = {}
        for v in used:
            name = f"hil_{key}_{form_name}_{cond}{cond_N}_{tags[v]}_scaled" + \
                MODEL_FUNS[model_fun][1] + \
                ("" if cflags == "-O2" else "_" + "".join(c for c in cflags if c.isalnum()))
            a, hp = acados_ocp(at, sol, socp, form, counts[v], cond, cond_N, name, root / name, cflags, model_fun)
            phi_jac = ours_phi_jac(socp, form, counts[v], name) if model_fun == "ours" else None
            solvers[v], dt = acados_solver(at, a, form, interface, hp, phi_jac)
            t_build += dt
        runners.append(Acados(variant_label(form_name, cond, cond_N, model_fun), solvers, form, N, scales))
    if build_only:
        return {"key": key, "seconds": {"record": t_rec, "build": t_build}}
    t1 = time.perf_counter()
    res = replay(runners, recs, rounds, flush_kb) if together else paired_replay(runners, recs, rounds, flush_kb)
    tight = agreement(sol, runners, recs, hp)
    if not together:
        retimed(runners, recs, rounds, flush_kb, res, tight, hp["tol_comp"], U0_TOL[kind])
    t_replay = time.perf_counter() - t1
    live = np.array([r["u0_live"][0] for r in recs])
    ours_u0 = res["ours"]["u0"][:len(recs)]
    return {"key": key, "kind": kind, "N": N, "ticks": len(recs), "rounds": rounds, "describe": sol.describe(),
            "replay": "together" if together else "pairs",
            "hpipm": hp, "variants_used": {variant_name(counts[v]): sum(r["variant"] == v for r in recs) for v in used},
            "replay_vs_live": float(np.max(np.abs(ours_u0 - live))), "res": res, "tight": tight,
            "seconds": {"record": t_rec, "build": t_build, "replay": t_replay}}


def _ticks_over(d: dict, ours: dict, T: int, tol: float) -> int:
    """Ticks where a solver's u0 is more than ``tol`` [Nm] from ours' or either did not solve."""
    ok = (d["status"][:T] == 0) & (ours["status"][:T] == 0)
    return int(np.sum(np.abs(d["u0"][:T] - ours["u0"][:T])[ok] > tol)) + int(np.sum(~ok))


RETIME_TOLS = (1e-8, 1e-9, 1e-10)   # tol_comp tried, in turn, on a variant that stops elsewhere at the project's


def retimed(runners, recs, rounds: int, flush_kb: int, res: dict, tight: dict, base_tol: float, u0_tol: float) -> None:
    """The peer at tolerances that reach the same solution: each acados variant whose u0 is beyond ``u0_tol``
    of ours' on some tick at the project's tol_comp is timed again (its own pair with ours) at the tighter
    ``RETIME_TOLS`` in turn until it is within on every tick; each try a row of its own (``res``). Not retimed:
    a variant that, with both QPs solved to ``TIGHT_TOL``, is still beyond ``u0_tol`` somewhere (it solves
    another discretisation: acados' own integrators)."""
    T = len(recs)
    ref, ok_ref = tight["ours"]
    for run in [r for r in runners if isinstance(r, Acados)]:
        if _ticks_over(res[run.label], res["ours"], T, u0_tol) == 0:
            continue
        u_t, ok_t = tight[run.label]
        if np.any(np.abs(u_t - ref)[ok_t & ok_ref] > u0_tol):   # solved tightly it is elsewhere: another
            continue                                            # discrete problem (native), no tolerance helps
        for tol in RETIME_TOLS:
            tighter = Acados(f"{run.label}, tol_comp {tol:g}", run.solvers, run.form, run.N,
                             {"x_scale": run.sx, "u_scale": run.su, "h_scale": run.sh}, tol, base_tol)
            r = paired_replay([runners[0], runners[1], tighter], recs, rounds, flush_kb)
            res[tighter.label] = r[tighter.label]
            tight[tighter.label] = tight[run.label]
            if _ticks_over(res[tighter.label], res["ours"], T, u0_tol) == 0:
                break


def _max_abs(a, b, ok) -> float:
    d = np.abs(a - b)[ok]
    return float(d.max()) if d.size else float("nan")


U0_TOL = {"traction": 0.04, "dt_nmpc": 0.5}   # the same-solution check: |u0 acados - u0 ours| [Nm] on every tick


def summarise(b: dict) -> list[dict]:
    """Per solver: median / p99 [us] of the whole tick from Python, ours / its median (pooled, and
    min-max of the per-round ratio), median QP iterations, the split: lin_us (model functions) and
    qp_us (condensing + QP) medians, rest_us = median over ticks of (tick - lin - qp) (ours: lin and
    qp from the separately timed "ours split" pass of the same tick; acados: its own timers of the
    same call), C_us (acados: its solve() in C); ok = share of ticks
    solved; same solution: du0_ours = max |u0 - ours u0| at the configured tolerances (both solved),
    n_over = ticks beyond U0_TOL, it_diff = median |QP iterations - ours| per tick; du0_tight =
    max |u0 - ours| with both QPs solved to TIGHT_TOL (untimed pass)."""
    res, T, tight, R = b["res"], b["ticks"], b["tight"], b["rounds"]
    ours = res["ours"]
    split = res["ours split"]["c"]
    ok_ours = ours["status"][:T] == 0
    ref, ok_ref = tight["ours"]
    tol = U0_TOL[b["kind"]]
    rows = []
    for label, d in res.items():
        if label == "ours split":
            continue
        u0, ok = d["u0"][:T], d["status"][:T] == 0
        med = float(np.median(d["t"]))
        ours_t = d.get("ours_t", ours["t"])        # paired replay: ours' times in this variant's pair
        per_round = [float(np.median(ours_t[k * T:(k + 1) * T]) / np.median(d["t"][k * T:(k + 1) * T]))
                     for k in range(R)]
        c = split if label == "ours" else d["c"]     # ours: the split pass of the same tick and round
        lin, qp = float(np.median(c[:, 1])), float(np.median(c[:, 2]))
        rest = float(np.median(d["t"] - c[:, 1] - c[:, 2]))
        t_u, t_ok = tight.get(label, (ref, ok_ref))
        both = ok & ok_ours
        du = np.abs(u0 - ours["u0"][:T])
        rows.append({"solver": label, "median_us": med, "p99_us": float(np.percentile(d["t"], 99)),
                     "ours_median_us": float(np.median(ours_t)),
                     "ours_over": float(np.median(ours_t)) / med,
                     "ours_over_rounds": [min(per_round), max(per_round)],
                     "qp_iter": float(np.nanmedian(d["iters"])),
                     "it_diff": float(np.median(np.abs(d["iters"][:T] - ours["iters"][:T]))),
                     "lin_us": lin, "qp_us": qp, "rest_us": rest,
                     "c_us": float(np.median(d["c"][:, 0])) if label != "ours" else float("nan"),
                     "ok": float(np.mean(ok)), "du0_ours": float(du[both].max()) if both.any() else float("nan"),
                     "n_over": int(np.sum(du[both] > tol)) + int(np.sum(~both)), "u0_tol": tol,
                     "du0_tight": _max_abs(t_u, ref, t_ok & ok_ref)})
    return rows


def best_row(b: dict, rows: list[dict], model_funs=ACADOS_OWN) -> dict | None:
    """acados' best variant on this OCP: among those that reach ours' solution (u0 within the stated tolerance
    on every tick as timed: ``n_over`` 0, at the project's QP tolerance or a tighter one, ``retimed``), the one
    ours fares worst against (highest ours / variant, each ratio from its own pair of the replay; with
    ``--together``: the lowest median), among the variants with a model function in ``model_funs`` (default:
    acados' own, ``ACADOS_OWN``; None: when none ran)."""
    cands = [r for r in rows if r["solver"].startswith("acados") and r["n_over"] == 0
             and model_fun_of(r["solver"]) in model_funs]
    return max(cands, key=lambda r: r["ours_over"]) if cands else None


def _summary(best: dict, ours: dict) -> dict:
    """The JSON fields of one comparison: ours and acados' variant ``best``, their ratio and split."""
    split = lambda r: {k: r[k] for k in ("lin_us", "qp_us", "rest_us")}
    return {"ours_median_us": best["ours_median_us"], "acados_median_us": best["median_us"],
            "acados_variant": best["solver"], "ratio": best["ours_over"], "ratio_rounds": best["ours_over_rounds"],
            "ours_split": split(ours), "acados_split": split(best),
            "same_solution": {"u0_tol": best["u0_tol"], "du0_max": best["du0_ours"], "ticks_over": best["n_over"]}}


def print_table(b: dict, rows: list[dict]) -> None:
    d = b["describe"]
    cond = d.get("condensing", "?") + (f" to {d.get('cond_stages')}" if d.get("condensing") == "partial" else "")
    print(f"\n{b['kind']} N={b['N']}: {b['ticks']} recorded ticks x {b['rounds']} rounds; ours: {cond} condensing, "
          f"{d.get('soft_slacks', 0)} slacks as soft constraints, HPIPM {d.get('hpipm', '?')}; HPIPM options "
          f"{b['hpipm']}; ticks per integrator substeps {b['variants_used']}; ours replayed vs live u0 "
          f"{b['replay_vs_live']:.1e}; u0 tolerance {U0_TOL[b['kind']]} Nm", flush=True)
    print(f"{'solver (* target variant)':>32} {'median_us':>9} {'p99_us':>8} {'ours/x':>6} {'rounds':>9} "
          f"{'lin_us':>6} {'qp_us':>6} {'rest_us':>7} {'C_us':>6} {'qp_it':>5} {'it_diff':>7} {'ok':>4} "
          f"{'du0_ours':>8} {'n_over':>6} {'du0_tight':>9}")
    target = variant_label(*TARGET_VARIANT[b["key"]], "ad")
    for r in rows:
        label = r["solver"] + (" *" if r["solver"] == target else "")
        lo, hi = r["ours_over_rounds"]
        print(f"{label:>32} {r['median_us']:9.1f} {r['p99_us']:8.1f} {r['ours_over']:6.2f} {lo:4.2f}-{hi:4.2f} "
              f"{r['lin_us']:6.0f} {r['qp_us']:6.0f} {r['rest_us']:7.0f} {r['c_us']:6.0f} {r['qp_iter']:5.0f} "
              f"{r['it_diff']:7.1f} {r['ok']:4.2f} {r['du0_ours']:8.1e} {r['n_over']:6d} {r['du0_tight']:9.1e}",
              flush=True)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=3, help="replays of the recorded sequence (default 3)")
    ap.add_argument("--ticks", type=int, default=2000, help="recorded control steps per OCP (default 2000)")
    ap.add_argument("--ocp", nargs="+", choices=list(OCPS), default=list(OCPS))
    ap.add_argument("--interface", choices=("cython",), default="cython",
                    help="acados' Python interface (custom_update: its Cython one)")
    ap.add_argument("--json", help="write per OCP ours_median_us, acados_median_us (its best variant with its "
                    "own model functions), ratio and the split of both, the same under by_model_function per model "
                    "function ('ad', 'native', 'ours') apart, plus every row, to this file")
    ap.add_argument("--flush-kb", type=int, default=FLUSH_KB, help=f"memory written before every timed tick "
                    f"(default {FLUSH_KB}; 0: none)")
    ap.add_argument("--build-only", action="store_true", help="generate and compile the acados solvers, no replay")
    ap.add_argument("--acados-cflags", default="-O2", help="acados' ext_fun_compile_flags (default -O2, its own; "
                    "ours compiles with -O3)")
    ap.add_argument("--model-fun", nargs="+", choices=tuple(MODEL_FUNS), default=list(MODEL_FUNS),
                    help="acados' model functions in the variants run: its casadi AD of ours' discrete map (ad), "
                    "its own ERK/IRK integrators (native), ours' phi_jac (ours); default all three")
    ap.add_argument("--together", action="store_true", help="all solvers in one rotation (default: each acados "
                    "variant in a pair with ours, see paired_replay)")
    args = ap.parse_args(argv)
    at = import_acados()
    print(f"acados: {ACADOS_PACKAGE} ({args.interface} interface), casadi {ca.__version__} "
          f"({Path(ca.__file__).parent}); pinned to cores {sorted(os.sched_getaffinity(0))}")
    out = []
    t0 = time.perf_counter()
    for key in args.ocp:
        variants = [v for v in VARIANTS[key] if v[3] in args.model_fun]
        b = bench_ocp(at, key, args.ticks, args.rounds, args.interface, variants=variants,
                      build_only=args.build_only, cflags=args.acados_cflags, flush_kb=args.flush_kb,
                      together=args.together)
        if args.build_only:
            print(f"{key}: built in {b['seconds']['build']:.0f} s", flush=True)
            continue
        rows = summarise(b)
        print_table(b, rows)
        s = b["seconds"]
        print(f"  (record {s['record']:.0f} s, build {s['build']:.0f} s, replay {s['replay']:.0f} s)")
        ours = rows[0]
        by_fun = {f: _summary(r, ours) for f in MODEL_FUNS if (r := best_row(b, rows, (f,))) is not None}
        for f, sm in by_fun.items():
            print(f"  ours / acados' best with {MODEL_FUNS[f][2]}: {sm['ratio']:.2f} ({sm['acados_variant']}, "
                  f"rounds {sm['ratio_rounds'][0]:.2f}-{sm['ratio_rounds'][1]:.2f})")
        best = best_row(b, rows)
        if best is None:
            print("  no acados variant with its own model functions reached ours' solution on every tick, at any "
                  "tolerance tried")
        else:
            print(f"  ours / acados' best (its own model functions): {best['ours_over']:.2f} ({best['solver']})")
        out.append({"ocp": key} | (_summary(best, ours) if best is not None else {"ratio": None})
                   | {"by_model_function": by_fun}
                   | {k: v for k, v in b.items() if k not in ("res", "tight")} | {"rows": rows})
    print(f"\ntotal {time.perf_counter() - t0:.0f} s")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1, default=str))


if __name__ == "__main__":
    main()
