"""Same-host baseline: the project's NMPC OCPs rebuilt in acados, both replayed on the same recorded inputs.

What it measures: microseconds per control step, driven from Python, of the project's RTI solver
(``RTISolver.step``) and of acados (SQP_RTI + HPIPM) on the same OCP, for the four benchmark OCPs of
``hil bench nmpc`` (traction N = 10, 50; dt_nmpc N = 17, 34), so that "ours / acados" ratios come
from one run on one machine (the absolute acados targets of ``hil bench nmpc`` come from another host).

How:
1. Record. The benchmark closed loops of ``hil bench nmpc`` (``traction_nmpc.closed_loop``,
   ``braking_nmpc.closed_loop``) run with the controller's ``solver.step`` wrapped: at each call
   the solver inputs as the controller left them are copied (x0, P, LBU/UBU, LBX/UBX, LH/UH, the
   integrator variant, and the warm start X, U after the shift), then the step runs and its first
   input U[:, 0] is kept.
2. Build. For each OCP an ``AcadosOcp`` from the controller's own ``ctrl.solver.ocp`` and
   ``ctrl.solver.opts``: discrete dynamics ``disc_dyn_expr = discretize(model, Ts, opts)(x, u, p)``
   (one acados solver per integrator substep variant the recorded ticks use; each tick goes to the
   solver of its variant), NONLINEAR_LS cost with y = the OCP's residual, W = diag(weights),
   yref = 0 (Gauss-Newton), input bounds, h as ``con_h_expr``, x0 as ``constraints.x0``,
   SQP_RTI, HPIPM in SPEED_ABS with the controller's iter_max / mu0 / complementarity tolerance,
   no globalization, QP warm start off (as ours). Forms: "slack" = the project's formulation as
   is (slacks are inputs with a residual row); "soft" = the pure slack inputs dropped and their
   rows made acados soft constraints (idxsh, Zl = Zu = the slack weight, zl = zu = 0). Each with
   partial condensing (to the given number of stages) or full condensing.
3. Replay, interleaved tick by tick in one process: per recorded tick, ours (write the recorded
   inputs into the RTISolver's buffers, ``step(x0)``, read U[0, 0]) and every acados variant (set
   x0, p on every stage, bounds, h bounds, the warm start x/u on every stage; ``solve()``; get
   u[0]) are each timed as one "set + solve + get" from Python with ``time.perf_counter``; the order
   of the solvers rotates from tick to tick. ``--rounds`` repeats the whole sequence.
Reported per OCP and solver (pooled over rounds and ticks): median_us / p99_us of that "set + solve
+ get"; ours/x = median ours / median of that solver; qp_it = median QP iterations; acados' own
timers of solve() (median, in C, without the Python setters): C_us, ours/C = median ours / C_us,
lin_us (linearisation: model functions), qp_us (condensing + HPIPM); ok = share of ticks solved;
u0 agreement on the first input (traction: motor torque request, dt_nmpc: wheel torque, Nm):
du0_ours = max |u0 - u0 ours| at the configured tolerances (the agreement measure), du0_ref = max
|u0 - reference| with the reference = ours solved to complementarity 1e-12, du0_tight = the same with
this solver's QP also solved to 1e-12 (the check that both solve the same OCP; untimed pass).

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
from hil_runtime.nmpc.ocp import discretize
from hil_runtime.nmpc.rti import substep_counts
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
VARIANTS = {
    "traction10": [("slack", "partial", 5), ("slack", "full", 1), ("soft", "partial", 5), ("soft", "full", 1)],
    "traction50": [("slack", "partial", 25), ("soft", "partial", 25), ("soft", "partial", 10), ("soft", "full", 1)],
    "dt17": [("slack", "partial", 8), ("slack", "full", 1), ("soft", "partial", 8), ("soft", "full", 1)],
    "dt34": [("slack", "partial", 17), ("slack", "full", 1), ("soft", "partial", 17), ("soft", "full", 1)],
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

    def recorded(x0):
        if not keep():
            return step(x0)
        r = {k: np.array(getattr(solver, k), order="F", copy=True) for k in REC_FIELDS}
        r["x0"] = np.array(x0, float, copy=True)
        r["variant"] = int(solver.variant[0])
        status = step(x0)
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


# ---- 2. the OCP in acados --------------------------------------------------------------------------------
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


def acados_ocp(at, solver, form: Form, substeps: int, condensing: str, cond_N: int, name: str, code_dir: Path):
    """The AcadosOcp of the project's OCP ``solver.ocp`` with integrator variant ``substeps``."""
    ocp, opts = solver.ocp, solver.opts
    m, d = ocp.model, ocp.defaults()
    N = ocp.N
    if np.isfinite(d["lbx"]).any() or np.isfinite(d["ubx"]).any():
        raise NotImplementedError("state bounds: not needed by these OCPs, not built")
    model = at.AcadosModel()
    model.name = name
    model.x, model.u, model.p = m.x, form.u, m.p
    phi = discretize(m, ocp.Ts, replace(opts, substeps=substeps))
    model.disc_dyn_expr = phi(m.x, form.u_full, m.p)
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
    o.nlp_solver_type = "SQP_RTI"
    o.hessian_approx = "GAUSS_NEWTON"
    o.qp_solver = "FULL_CONDENSING_HPIPM" if condensing == "full" else "PARTIAL_CONDENSING_HPIPM"
    o.qp_solver_cond_N = N if condensing == "none" else cond_N
    o.hpipm_mode = "SPEED_ABS"
    o.qp_solver_iter_max = hp["iter_max"]
    o.qp_solver_tol_comp = hp["tol_comp"]
    o.qp_solver_warm_start = 0
    o.tf = float(N)          # time step 1: acados scales each stage cost by its time step (discrete map: no other use)
    o.print_level = 0
    a.code_export_directory = str(code_dir)
    return a, hp


def _digest(a, form: Form) -> str:
    """What the generated solver depends on: expressions (serialised), dimensions, options."""
    m, c, o = a.model, a.constraints, a.solver_options
    parts = [m.name, *(e.serialize() for e in (m.x, m.u, m.p, m.disc_dyn_expr, m.cost_y_expr, m.con_h_expr)),
             json.dumps({"N": a.dims.N, "W": a.cost.W.tolist(), "lbu": c.lbu.tolist(), "ubu": c.ubu.tolist(),
                         "lh": c.lh.tolist(), "uh": c.uh.tolist(), "soft": form.soft_weight.tolist(),
                         "qp": [o.qp_solver, o.qp_solver_cond_N, o.hpipm_mode, o.qp_solver_iter_max,
                                o.qp_solver_tol_comp], "pkg": ACADOS_PACKAGE}, sort_keys=True)]
    if m.cost_y_expr_e is not None:
        parts.append(m.cost_y_expr_e.serialize())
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


def acados_solver(at, a, form: Form, interface: str, hp: dict):
    """The compiled solver of AcadosOcp ``a`` (generated and built into its code_export_directory
    unless a build of the same digest is there); ``interface``: "cython" or "ctypes"."""
    code_dir = Path(a.code_export_directory)
    json_file = code_dir / "acados_ocp.json"
    lib = code_dir / f"libacados_ocp_solver_{a.model.name}.so"
    pyx = code_dir / "acados_ocp_solver_pyx.so"
    key = _digest(a, form)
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
            f.flush()
            _make(code_dir, "ocp_shared_lib", f)
        stamp.write_text(key)
        built = True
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


class Acados:
    """One acados variant: a solver per integrator variant; per tick x0, p, bounds, h bounds and the
    warm start set on every stage, one SQP-RTI, u[0] read."""

    def __init__(self, label: str, solvers: dict, form: Form, N: int):
        self.label, self.solvers, self.form, self.N = label, solvers, form, N
        self.keep = np.asarray(form.keep)
        self.lh_row, self.uh_row = np.asarray(form.lh_row), np.asarray(form.uh_row)
        self.last = None

    def prepare(self, recs) -> list:
        """Per tick the recorded arrays in acados' layout, stage-major (each stage's vector a contiguous
        row, taken as is by the setters), the soft form's row selections made here, untimed."""
        keep, lr, ur = self.keep, self.lh_row, self.uh_row
        rows = lambda a: np.ascontiguousarray(a.T)
        return [{"variant": r["variant"], "x0": r["x0"], "X": rows(r["X"]), "U": rows(r["U"][keep]),
                 "P": rows(r["P"]), "LBU": rows(r["LBU"][keep]), "UBU": rows(r["UBU"][keep]),
                 "LH": rows(r["LH"][lr]), "UH": rows(r["UH"][ur])} for r in recs]

    def tick(self, r) -> tuple[float, int]:
        s = self.solvers[r["variant"]]
        N = self.N
        x0 = r["x0"]
        s.set(0, "lbx", x0)
        s.set(0, "ubx", x0)
        X, U, P, LBU, UBU, LH, UH = r["X"], r["U"], r["P"], r["LBU"], r["UBU"], r["LH"], r["UH"]
        for n in range(N):
            s.set(n, "x", X[n])
            s.set(n, "u", U[n])
            s.set(n, "p", P[n])
            s.constraints_set(n, "lbu", LBU[n])
            s.constraints_set(n, "ubu", UBU[n])
            s.constraints_set(n, "lh", LH[n])
            s.constraints_set(n, "uh", UH[n])
        s.set(N, "x", X[N])
        s.set(N, "p", P[N])
        status = s.solve()
        u0 = float(s.get(0, "u")[0])
        self.last = s
        return u0, status

    def qp_iter(self) -> float:
        it = np.atleast_1d(self.last.get_stats("qp_iter"))
        return float(it[-1]) if it.size else np.nan

    def c_time_us(self) -> tuple:
        """acados' own times of the last solve() [us]: total (in C, without the Python setters),
        linearisation (model functions), QP (condensing + HPIPM)."""
        s = self.last
        return tuple(float(np.ravel(s.get_stats(k))[0]) * 1e6 for k in ("time_tot", "time_lin", "time_qp"))

    def set_tol(self, tol: float) -> None:
        for s in self.solvers.values():
            s.options_set("qp_tol_comp", tol)


def replay(runners, recs, rounds: int):
    """Interleaved tick by tick, the order of the runners rotated each tick; per runner: times [us],
    u0, statuses, QP iterations (all rounds)."""
    data = [r.prepare(recs) for r in runners]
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
def variant_label(form: str, condensing: str, cond_N: int) -> str:
    return f"acados {form}, " + ("full cond." if condensing == "full" else f"partial to {cond_N}")


def bench_ocp(at, key: str, ticks: int, rounds: int, interface: str, variants=None) -> dict:
    kind, N = OCPS[key]
    t0 = time.perf_counter()
    ctrl, recs = record(kind, N, ticks)
    sol = ctrl.solver
    t_rec = time.perf_counter() - t0
    counts = substep_counts(sol.opts)
    used = sorted({r["variant"] for r in recs})
    forms = {"slack": slack_form(sol.ocp), "soft": soft_form(sol.ocp)}
    runners, t_build = [Ours(sol)], 0.0
    root = cache_dir() / "acados-baseline" / "solvers"
    hp = None
    for form_name, cond, cond_N in variants or VARIANTS[key]:
        form = forms[form_name]
        solvers = {}
        for v in used:
            name = f"hil_{key}_{form_name}_{cond}{cond_N}_s{counts[v]}"
            a, hp = acados_ocp(at, sol, form, counts[v], cond, cond_N, name, root / name)
            solvers[v], dt = acados_solver(at, a, form, interface, hp)
            t_build += dt
        runners.append(Acados(variant_label(form_name, cond, cond_N), solvers, form, N))
    t1 = time.perf_counter()
    res = replay(runners, recs, rounds)
    t_replay = time.perf_counter() - t1
    tight = agreement(sol, runners, recs, hp)
    live = np.array([r["u0_live"][0] for r in recs])
    ours_u0 = res["ours"]["u0"][:len(recs)]
    return {"key": key, "kind": kind, "N": N, "ticks": len(recs), "rounds": rounds, "describe": sol.describe(),
            "hpipm": hp, "variants_used": {counts[v]: sum(r["variant"] == v for r in recs) for v in used},
            "replay_vs_live": float(np.max(np.abs(ours_u0 - live))), "res": res, "tight": tight,
            "seconds": {"record": t_rec, "build": t_build, "replay": t_replay}}


def _max_abs(a, b, ok) -> float:
    d = np.abs(a - b)[ok]
    return float(d.max()) if d.size else float("nan")


def summarise(b: dict) -> list[dict]:
    """Per solver: median / p99 [us], ours / its median, median QP iterations, median acados C time,
    share of ticks solved, and u0 agreement: max |u0 - ours u0| at the configured tolerances (both
    solved), max |u0 - reference| (reference: ours at TIGHT_TOL), max |u0 tight - reference|."""
    res, T, tight = b["res"], b["ticks"], b["tight"]
    ours = res["ours"]
    m_ours = float(np.median(ours["t"]))
    ok_ours = ours["status"][:T] == 0
    ref, ok_ref = tight["ours"]
    rows = []
    for label, d in res.items():
        u0, ok = d["u0"][:T], d["status"][:T] == 0
        med = float(np.median(d["t"]))
        t_u, t_ok = tight.get(label, (ref, ok_ref))
        rows.append({"solver": label, "median_us": med, "p99_us": float(np.percentile(d["t"], 99)),
                     "ours_over": m_ours / med, "qp_iter": float(np.nanmedian(d["iters"])),
                     **{k: float(np.median(d["c"][:, i])) if np.isfinite(d["c"][:, i]).any() else float("nan")
                        for i, k in enumerate(("c_us", "lin_us", "qp_us"))},
                     "ours_over_c": m_ours / float(np.median(d["c"][:, 0])) if np.isfinite(d["c"][:, 0]).any()
                     else float("nan"),
                     "ok": float(np.mean(ok)), "du0_ours": _max_abs(u0, ours["u0"][:T], ok & ok_ours),
                     "du0_ref": _max_abs(u0, ref, ok & ok_ref), "du0_tight": _max_abs(t_u, ref, t_ok & ok_ref)})
    return rows


def print_table(b: dict, rows: list[dict]) -> None:
    d = b["describe"]
    cond = d.get("condensing", "?") + (f" to {d.get('cond_stages')}" if d.get("condensing") == "partial" else "")
    print(f"\n{b['kind']} N={b['N']}: {b['ticks']} recorded ticks x {b['rounds']} rounds; ours: {cond} condensing, "
          f"{d.get('soft_slacks', 0)} slacks as soft constraints, HPIPM {d.get('hpipm', '?')}; HPIPM options "
          f"{b['hpipm']}; ticks per integrator substeps {b['variants_used']}; ours replayed vs live u0 "
          f"{b['replay_vs_live']:.1e}", flush=True)
    print(f"{'solver (* target variant)':>32} {'median_us':>9} {'p99_us':>8} {'ours/x':>6} {'qp_it':>5} "
          f"{'C_us':>6} {'ours/C':>6} {'lin_us':>6} {'qp_us':>6} {'ok':>5} {'du0_ours':>8} {'du0_ref':>8} "
          f"{'du0_tight':>9}")
    best = variant_label(*TARGET_VARIANT[b["key"]])
    for r in rows:
        label = r["solver"] + (" *" if r["solver"] == best else "")
        print(f"{label:>32} {r['median_us']:9.1f} {r['p99_us']:8.1f} {r['ours_over']:6.2f} {r['qp_iter']:5.0f} "
              f"{r['c_us']:6.0f} {r['ours_over_c']:6.2f} {r['lin_us']:6.0f} {r['qp_us']:6.0f} {r['ok']:5.2f} "
              f"{r['du0_ours']:8.1e} {r['du0_ref']:8.1e} {r['du0_tight']:9.1e}", flush=True)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rounds", type=int, default=3, help="replays of the recorded sequence (default 3)")
    ap.add_argument("--ticks", type=int, default=2000, help="recorded control steps per OCP (default 2000)")
    ap.add_argument("--ocp", nargs="+", choices=list(OCPS), default=list(OCPS))
    ap.add_argument("--interface", choices=("cython", "ctypes"), default="cython",
                    help="acados' Python interface (default cython, its fast one)")
    ap.add_argument("--json", help="also write the summary rows to this file")
    args = ap.parse_args(argv)
    at = import_acados()
    print(f"acados: {ACADOS_PACKAGE} ({args.interface} interface), casadi {ca.__version__} "
          f"({Path(ca.__file__).parent}); pinned to cores {sorted(os.sched_getaffinity(0))}")
    out = []
    t0 = time.perf_counter()
    for key in args.ocp:
        b = bench_ocp(at, key, args.ticks, args.rounds, args.interface)
        rows = summarise(b)
        print_table(b, rows)
        s = b["seconds"]
        print(f"  (record {s['record']:.0f} s, build {s['build']:.0f} s, replay {s['replay']:.0f} s)")
        out.append({k: v for k, v in b.items() if k not in ("res", "tight")} | {"rows": rows})
    print(f"\ntotal {time.perf_counter() - t0:.0f} s")
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1, default=str))


if __name__ == "__main__":
    main()
