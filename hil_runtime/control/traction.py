"""Traction NMPC `pre_nmpc` (friction preview + delay compensation) and `nmpc` (reactive).

One implementation (paper section 3.1); ``TractionNMPCConfig.preview`` switches:
- preview on:  mu_fut = mu_map(S_fut + dx_delay), S_fut = S + V t_fut (10), dx_delay = V dt_delay (11),
  mu_map eroded by ``localisation_margin_m`` (the lowest mu within +- the margin: GPS error);
- preview off (the paper's reactive benchmark): mu_fut = the current friction at the driven wheels on
  every node, dx_delay = 0: ``Estimate.mu_current``, the on-board estimate (estimation.friction), or
  in paper conditions the road's truth there; never the V2X map;
- preview on, ``map_check`` (off by default): where the on-board estimate is below the map at
  the driven wheels by more than ``map_check_tolerance_mu`` (a map that says dry on ice), every
  node's mu is capped at the estimate.
Two additions, both config switches: (a) the delay predictor: the measured state is propagated
over dt_delay with the internal model and the requests already in the powertrain's pipe, so
node 0 of the OCP is t + dt_delay, where (11) already puts the friction map; (b)
``preview_kinematics: constant_acceleration`` extrapolates S_fut and dx_delay with the measured
a_x (>= 0) as well as V, so the torque cut is not late under full throttle (docs/braking-study.md).
mu_fut feeds sigma_ref(mu, F_z) (8) and the tyre model of the prediction (see
``traction_model`` for exactly what the internal model contains). Cost (5), constraints (6)-(7).
The motor request is the first input of the RTI solution, clipped to [0, tau_m_driver].
"""
from __future__ import annotations

import logging
import math
import struct
import time
from dataclasses import asdict, dataclass
from functools import partial
from pathlib import Path
from typing import Optional

import casadi as ca
import numpy as np

from ..config.tunable import tunable
from ..config.layers import Layer, resolve_layers
from ..config.loader import load_yaml
from ..config.vehicle import VehicleParams
from ..codegen import compiled_with_library
from ..nmpc.ocp import SolverOptions, discretize, variant_options
from ..nmpc.rti import RTISolver
from ..nmpc.stage_inputs import Copy, StageInputs
from ..models.tyre import peak_longitudinal_slip
from ..estimation.delay import DelayEstimateConfig, DelayEstimator
from ..preview.friction import FrictionMap
from .base import SOLVER_FALLBACK, SOLVER_OK, ControlInput, ControlOutput
from .slip_reference import load_slip_reference
from .traction_inputs import TickSpec, feed_size, tick_function
from .traction_preview import TABLE_CAPACITY, fill_table
from .traction_model import (WHEEL_NAMES, WheelLoads, smoothed_slip, stiffest_rate_table, traction_ocp, wheel_loads_N,
                             wheel_torque_Nm)

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TractionNMPCConfig:
    """Defaults of ``pre_nmpc`` and ``nmpc``; configs/controllers/{pre_nmpc,nmpc}.yaml state what differs."""
    name: str                                  # "pre_nmpc" or "nmpc"
    preview: bool                              # friction preview + delay compensation
    horizon_steps: int = 10                    # N
    step_s: float = 0.025                      # T_s; H_P = N T_s
    delay_compensation_s: float = 0.1          # dt_delay of eq. (11) (the powertrain pure delay)
    weight_slack: float = 1.0e5                # W_eps, per (slip ratio)^2
    weight_torque: float = 1.0                 # W_tau, per (torque / motor max torque)^2
    weight_torque_rate: float = 3.0            # addition to (5), anti-jerk: per ((tau_mod - tau_m) / max torque)^2
    #                                            = (T_pt dtau_m/dt / max torque)^2; 0 = the paper
    slip_reference_table: str = "configs/tables/slip_reference_tell_ev.yaml"
    slip_smoothing_m2ps2: float = 0.1          # e0 in sigma = s w R / ((w R)^2 + e0)
    tyre_speed_floor_mps: float = 2.5          # v0 [m/s] in kappa = s / sqrt(V^2 + v0^2): caps the slip stiffness
    map_offset_m: float = tunable(0.0, "m", -20.0, 20.0, "friction looked up at S + offset (contact patch)")
    localisation_margin_m: float = tunable(2.0, "m", 0.0, 20.0, "preview: lowest mu within +- this of S_fut "
                                           "(the along-path position error the preview tolerates)")
    # S_fut (10) and dx_delay (11): "constant_speed" (the paper) | "constant_acceleration" (+ 1/2 a_x t^2)
    preview_kinematics: str = "constant_acceleration"
    use_measured_ax: bool = True               # load transfer from measured a_x (else driver torque)
    integrator: str = "rk4"                    # "rk4" | "ros2" | "irk_euler" | "radau3" | "radau5"
    substeps: int = 25                         # per shooting interval (the finest, always safe): RK4 step 1 ms
    substep_variants: tuple[int, ...] = (16, 11, 8, 6)   # coarser counts, picked per tick by speed and load
    rk4_h_lambda_max: float = 2.5              # variant allowed where h |lambda_max(V, F_z)| <= this (RK4 limit 2.78)
    # rk4: one more variant, ros2 (L-stable) with this many substeps, taken where it is cheaper than the RK4
    # variant the speed allows (a ros2 substep costs about two RK4 substeps) and every driven wheel's tyre slip
    # is within implicit_slip_share of the tyre's peak slip (beyond the peak the slip mode is unstable and
    # ros2's I - g h J can become singular), at speeds from tyre_speed_floor_mps (not the launch); 0: none
    implicit_substeps: int = 4
    implicit_slip_share: float = 0.5           # [-] of the peak slip (models.tyre.peak_longitudinal_slip)
    newton_iters: int = 3                      # radau*: unrolled Newton iterations per step
    qp_solver: str = "hpipm"
    qp_iter_max: int = 50                      # hpipm interior-point iteration limit per tick
    qp_mu0: float = 0.01                       # hpipm initial barrier parameter (its default 10: ~2x the iterations)
    qp_tol_comp: float = 1.0e-7                # hpipm complementarity tolerance (scaled QP; its default 1e-8)
    qp_fallback: Optional[str] = None          # e.g. "qrqp": tried in the same tick if the QP fails
    qp_interface: str = "auto"                 # hpipm: "direct" (memory created once) | "conic" (casadi) | "auto"
    qp_condensing: str = "auto"                # direct: "none" | "partial" | "full" | "auto" (by N)
    qp_cond_stages: int = 0                    # partial condensing: stages of the condensed QP (0: by N)
    qp_soft_slacks: bool = True                # direct: slack inputs as HPIPM soft constraints (nmpc.slacks)
    hessian_reg: float = 1.0e-6
    codegen: bool = True
    call_period_s: float = 0.0                 # 0: use the period given to the constructor
    delay_margin_s: float = 0.0                # added to dt_delay (bus/lockstep transport latency)
    delay_predictor: bool = True               # preview on: x_in = internal model run over dt_delay
    delay_estimate: bool = True                # preview on: dt_delay estimated online from request vs motor torque
    delay_estimate_max_s: float = 0.3          # largest delay the estimate considers [s]
    weight_split: float = 0.01                 # awd: per ((tau_k,mod - tau_k,driver) / max torque_k)^2 per motor:
    #                                            the vehicle's own split where the slip constraints leave it free
    map_check: bool = False                    # preview on: cap mu at the on-board estimate where the map is higher
    #                                            (off by default: docs/friction-estimate.md)
    map_check_tolerance_mu: float = 0.2        # ... by more than this [-] (the estimate's error on dry)

    def validate(self):
        if self.horizon_steps < 2:
            return ("horizon_steps", "expected >= 2")
        if self.step_s <= 0:
            return ("step_s", "expected > 0")
        if self.preview_kinematics not in ("constant_speed", "constant_acceleration"):
            return ("preview_kinematics", "expected constant_speed or constant_acceleration")
        if self.integrator not in ("rk4", "ros2", "irk_euler", "radau3", "radau5"):
            return ("integrator", "expected rk4, ros2, irk_euler, radau3 or radau5")
        if self.substeps < 1:
            return ("substeps", "expected >= 1")
        if self.implicit_substeps < 0:
            return ("implicit_substeps", "expected >= 0 (0: no ros2 variant)")
        if not 0.0 < self.implicit_slip_share <= 1.0:
            return ("implicit_slip_share", "expected 0 to 1")
        if self.qp_condensing not in ("auto", "none", "partial", "full"):
            return ("qp_condensing", "expected auto, none, partial or full")
        if self.qp_cond_stages < 0 or self.qp_cond_stages > self.horizon_steps:
            return ("qp_cond_stages", f"expected 0 (by N) to horizon_steps = {self.horizon_steps}")
        if not 0.0 < self.delay_estimate_max_s <= 0.5:
            return ("delay_estimate_max_s", "expected 0 to 0.5 s")
        if not 0.0 <= self.delay_compensation_s <= 0.5:
            return ("delay_compensation_s", "expected 0 to 0.5 s")


def load_traction_config(path: str | Path) -> TractionNMPCConfig:
    """The defaults with the keys of ``path`` (configs/controllers/{pre_nmpc,nmpc}.yaml), validated."""
    return resolve_layers(TractionNMPCConfig, [Layer(str(path), load_yaml(path))]).config


@dataclass(frozen=True)
class _Layout:
    """Rows of the OCP the controller reads and writes, per motor and per driven wheel, from the
    model's names (one driven axle: the paper's names; awd: ``traction_model._two_axle_model``)."""
    wheels: tuple[int, ...]          # driven wheels (0..3, FL FR RL RR)
    x_tau: tuple[int, ...]           # per motor: its torque state
    x_s: tuple[int, ...]             # per driven wheel: slip speed state
    x_w: tuple[int, ...]             # per driven wheel: wheel speed state
    u_tau: tuple[str, ...]           # per motor: its request input
    p_mu: tuple[str, ...]            # friction parameters (one per axle of the OCP)
    mu_offset_m: tuple[float, ...]   # where each mu is looked up, relative to S [m]
    p_fz: tuple[str, ...]            # per driven wheel: load parameter
    p_tau_d: tuple[str, ...]         # per motor: the driver's demand parameter
    eps: tuple[str, ...]             # per driven wheel: slack input


def _layout(vehicle: VehicleParams, sol: RTISolver) -> _Layout:
    ix, drives = sol.ix, vehicle.drives
    wheels = vehicle.driven_wheels
    names = [WHEEL_NAMES[i] for i in wheels]
    if len(drives) == 1:
        tau, u_tau, p_mu, off, tau_d = ("tau_m",), ("tau_m_mod",), ("mu",), (0.0,), ("tau_m_driver",)
    else:   # the rear axle's friction where the rear wheels are: a wheelbase behind the front's
        tau, u_tau, p_mu = ("tau_F", "tau_R"), ("tau_F_mod", "tau_R_mod"), ("mu_F", "mu_R")
        off, tau_d = (0.0, -vehicle.chassis.wheelbase_m), ("tau_F_driver", "tau_R_driver")
    return _Layout(wheels, tuple(ix[n] for n in tau), tuple(ix[f"s_{n}"] for n in names),
                   tuple(ix[f"omega_{n}"] for n in names), u_tau, p_mu, off,
                   tuple(f"Fz_{n}" for n in names), tau_d, tuple(f"eps_{n}" for n in names))


class TractionNMPC:
    """Controller protocol implementation for `pre_nmpc` / `nmpc`, on the vehicle's driven axle(s)."""

    def __init__(self, cfg: TractionNMPCConfig, vehicle: VehicleParams, friction: FrictionMap,
                 period_s: float = 0.01, **overrides):
        if overrides:   # checked and validated like a scenario's controller_overrides
            cfg = resolve_layers(TractionNMPCConfig, [Layer(cfg.name, asdict(cfg)),
                                                      Layer("TractionNMPC(**overrides)", overrides)]).config
        self.cfg, self.veh, self.friction = cfg, vehicle, friction
        self.name = cfg.name
        self.period_s = cfg.call_period_s or period_s
        tpath = Path(cfg.slip_reference_table)
        self.table = load_slip_reference(tpath)   # resolves "configs/..." in a checkout or an installed package
        N, Ts = cfg.horizon_steps, cfg.step_s
        self.ocp = traction_ocp(vehicle, self.table, cfg)
        self.solver = RTISolver(self.ocp, _solver_options(cfg))
        self._init_indices()
        self.N, self.Ts = N, Ts
        self._init_step_schedule()
        self._n_hold = max(1, min(N, int(round(self.period_s / Ts))))   # shooting intervals per control period
        self._calm_needed = int(np.ceil(N * Ts / self.period_s))        # ticks: a horizon's plan made anew

        self.t_fut = np.arange(N + 1) * Ts
        self._R = vehicle.wheel.radius_m
        self._tmax = [d.motor.max_torque_Nm for d in vehicle.drives]
        self._ig = [d.driveline.gear_ratio for d in vehicle.drives]
        self._x0 = np.zeros(self.solver.nx)
        self._mu_grid = np.asarray(self.table.mu, float)
        self._preview_accel = cfg.preview_kinematics == "constant_acceleration"
        self._mu_cap = None             # map_check: the on-board estimate capping this tick's mu (None: not)
        ch = vehicle.chassis            # the (first) driven axle's offset from the CoG along the path [m]
        self._axle_offset_m = ch.cog_to_front_axle_m if vehicle.drives[0].axle == "front" \
            else -ch.cog_to_rear_axle_m
        self._init_delay_compensation()
        self._init_preview_buffers()
        self._init_stage_inputs()
        self._codegen_info = 1.0 if self.solver.backend == "codegen" else 0.0   # ControlOutput.info["codegen"]
        # the driver's demand the parameters and bounds hold (None: none yet), its bounds
        self._demand, self._ubs = None, []
        self._drives = False
        self.predictions = True         # fill ControlOutput.prediction (the recorder's horizon view)
        self.reset()

    def _init_indices(self) -> None:
        """Rows of the states, parameters and inputs the controller reads and writes (views into the solver)."""
        sol = self.solver
        self._lay = lay = _layout(self.veh, sol)
        self._ip = sol.ip
        self._tau_plan = [sol.input(n) for n in lay.u_tau]          # views into the solver's buffers
        self._tau_ub = [sol.input_bounds(n)[1] for n in lay.u_tau]
        # rows of the delay predictor's [u; p] per control period
        self._up_u = [sol.iu[n] for n in lay.u_tau]
        ip = self._ip
        self._up_mu = [sol.nu + ip[n] for n in lay.p_mu]
        self._up_fz = [sol.nu + ip[n] for n in lay.p_fz]
        self._up_tau_d = [sol.nu + ip[n] for n in lay.p_tau_d]
        P = sol.P                                                    # rows of P (views) the controller writes
        self._P_mu, self._P_tau_d = [P[ip[n]] for n in lay.p_mu], [P[ip[n]] for n in lay.p_tau_d]
        self._wheel_rows = tuple(zip(lay.x_w, lay.x_s, lay.wheels))   # (omega row, s row, wheel) per driven wheel
        self._slips = [0.0] * len(lay.x_s)                            # this tick's measured slip speeds [m/s]
        self._plan_rows = [(sol.X[i_w], sol.X[i_s]) for i_w, i_s in zip(lay.x_w, lay.x_s)]   # (omega, s) rows of X
        self._variant = sol.variant                                  # the integrator variant buffer (1 element)
        self._n_variants = float(sol.n_variants)                     # one above the last variant index

    def _init_delay_compensation(self) -> None:
        """dt_delay, its online estimate (one per motor) and the predictor over the periods in the pipe."""
        cfg = self.cfg
        # delay compensation of the initial state (pairs with eq. 11): with dx_delay = V dt_delay the
        # OCP's node 0 is t + dt_delay, so x_in is the measured state propagated over dt_delay with
        # the internal model and the requests already sent (they are in the powertrain's pipe).
        self._dt_delay = cfg.delay_compensation_s + cfg.delay_margin_s if cfg.preview else 0.0
        # online estimate of dt_delay per motor (the configured value is its prior): the predictor then runs
        # over up to delay_estimate_max_s, the periods beyond the (largest) estimate switched off (identity)
        self._delay_est = None
        if cfg.preview and cfg.delay_estimate:
            self._delay_est = [DelayEstimator(self.period_s, d.motor.time_constant_s, cfg.delay_compensation_s,
                                              DelayEstimateConfig(max_delay_s=cfg.delay_estimate_max_s), cfg.codegen)
                               for d in self.veh.drives]
        predict = cfg.preview and cfg.delay_predictor
        nd = int(round(self._dt_delay / self.period_s)) if predict else 0
        if predict and self._delay_est is not None:
            nd = max(nd, self._delay_est[0].n + int(round(cfg.delay_margin_s / self.period_s)))
        self._nd = nd
        if nd > 0:
            self._init_predictor(nd)
        self._req_hist = np.zeros((len(self.veh.drives), max(nd, 1)))   # per motor, oldest first
        self._req_shift = [(row[:-1], row[1:], row) for row in self._req_hist]   # per motor: views for the shift

    def _init_predictor(self, nd: int) -> None:
        """The compiled delay predictor over nd periods and its argument / result buffers."""
        sol = self.solver
        rows = sol.nu + sol.np + (1 if self._delay_est is not None else 0)
        pred, library = self._predictor_function(nd, switchable=self._delay_est is not None)
        self._UP = np.zeros((rows, nd), order="F")
        self._pred_x0 = np.zeros(sol.nx)
        self._pred_out = np.zeros(sol.nx)
        up_flat = self._UP.reshape(-1, order="F")         # a view: the same memory
        self._pred_buf, self._pred_eval = pred.buffer()
        self._pred_buf.set_arg(0, memoryview(self._pred_x0))
        self._pred_buf.set_arg(1, memoryview(up_flat))
        self._pred_buf.set_arg(2, memoryview(self.solver.variant))   # the OCP's integrator variant
        self._pred_buf.set_res(0, memoryview(self._pred_out))
        self._pred = pred
        self._pred_t = (np.arange(nd) + 0.5) * self.period_s
        self._UP_tau_d = [self._UP[r] for r in self._up_tau_d]
        # the prediction in the solver's one C call per tick where it has one (the motor torques clipped to
        # [0, max] there, as in _predict_delay); else (and on a cold start, which needs x0 first) from here
        self._pred_lo, self._pred_hi = np.full(sol.nx, -np.inf), np.full(sol.nx, np.inf)
        for k, i in enumerate(self._lay.x_tau):
            self._pred_lo[i], self._pred_hi[i] = 0.0, self._tmax[k]
        self._pred_in_tick = library is not None and sol.bind_predictor(
            library, pred.name(), [self._pred_x0, up_flat, sol.variant], self._pred_out, self._pred_x0,
            self._pred_lo, self._pred_hi)

    def _predictor_function(self, nd: int, switchable: bool = False):
        """(function, its compiled library or None) of the predictor: (x, [u; p] per control period
        (nu + np, nd), variant) -> x after nd periods: the internal
        model with the OCP's integrator at (at most) the step size of each of its variants. One period
        is an SX function; the nd periods are a loop (mapaccum), so the code does not grow with nd.
        ``switchable``: one more row per period, 1 = the period runs, 0 = it is skipped (x unchanged)."""
        cfg = self.cfg
        model = self.ocp.model
        nx, nu, npar = model.nx, model.nu, model.p.numel()
        rows = nu + npar + (1 if switchable else 0)
        name = "traction" if model.name == "traction" else model.name   # the FWD names as before
        xs, up = ca.SX.sym("x", nx), ca.SX.sym("up", rows)
        X, UP, iv = ca.MX.sym("x", nx), ca.MX.sym("UP", rows, nd), ca.MX.sym("variant")
        branches = []
        for vopts in variant_options(self.solver.opts):
            per_period = max(1, int(np.ceil(vopts.substeps * self.period_s / cfg.step_s - 1e-9)))
            phi = discretize(model, self.period_s, SolverOptions(integrator=vopts.integrator, substeps=per_period))
            tag = str(per_period) if vopts.integrator == cfg.integrator else f"{vopts.integrator}x{per_period}"
            one = ca.Function(f"pred_period_{tag}", [xs, up], [phi(xs, up[:nu], up[nu:nu + npar])])
            if switchable:      # a switch, not if_else: a period that is off costs nothing
                skip = ca.Function(f"pred_skip_{tag}", [xs, up], [xs])
                sel = ca.Function.conditional(f"pred_sel_{tag}", [skip], one)
                xm, um = ca.MX.sym("x", nx), ca.MX.sym("up", rows)
                one = ca.Function(f"pred_period_sw_{tag}", [xm, um], [sel(um[nu + npar], xm, um)])
            branches.append(ca.Function(f"pred_{tag}", [X, UP], [one.mapaccum("acc", nd)(X, UP)[:, -1]]))
        sw = ca.Function.conditional("pred_sw", branches, branches[0]) if len(branches) > 1 else None
        out = branches[0](X, UP) if sw is None else sw(iv, X, UP)
        fun = ca.Function(f"{name}_pred_sw" if switchable else f"{name}_pred", [X, UP, iv], [out])
        compiled, library = compiled_with_library(fun) if self.cfg.codegen else (fun, None)
        # pure casadi: a switch stays MX (expand would evaluate every branch); one branch: SX
        return (compiled if compiled is not fun or sw is not None else fun.expand()), library

    def _init_step_schedule(self):
        """Integrator variant by speed and load: the slip modes' stiffest rate lambda_max falls
        like 1/V, so above walking speed far fewer RK4 substeps stay stable. Table of
        lambda_max over (V, F_z) from the model Jacobian; per tick the variant with the fewest
        substeps whose h lambda_max(0.9 V, F_z) <= rk4_h_lambda_max (else the finest); the ros2 variant
        (``implicit_substeps``) instead where it is cheaper and the slip allows it (``_implicit_allowed``)."""
        cfg = self.cfg
        counts = [cfg.substeps, *cfg.substep_variants]
        self._tick_schedule = None
        # the ros2 variant: (its index, the RK4 variants it replaces, the slip bound [-], v0^2 [m^2/s^2]); None: none
        self._implicit = None
        if len(counts) < 2 or cfg.integrator != "rk4":
            return
        if cfg.implicit_substeps > 0:
            fz_static = wheel_loads_N(self.veh, 0.0)[self.veh.driven_wheels[0]]
            kappa_max = cfg.implicit_slip_share * peak_longitudinal_slip(self.veh.tyre, fz_static, 1.0)
            dearer = {i for i, n in enumerate(counts) if n >= 2 * cfg.implicit_substeps}
            self._implicit = (len(counts), dearer, kappa_max, cfg.tyre_speed_floor_mps ** 2)
        static0 = wheel_loads_N(self.veh, 0.0)
        static = max(static0[i] for i in self.veh.driven_wheels)
        self._sched_V = np.array([0.0, 1, 2, 3, 4, 5, 6, 7, 8, 10, 12, 15, 20, 25, 30, 40, 60])
        self._sched_fz = static * np.linspace(0.3, 1.7, 29)      # 5 % of the static load apart
        model = self.ocp.model
        self._sched_lam = np.stack([stiffest_rate_table(model, self.veh, self._sched_V, fz) for fz in self._sched_fz])
        h = self.Ts / np.array(counts, float)
        order = [int(i) for i in np.argsort(counts)]          # fewest substeps first
        # per load row and variant: the lowest speed from which h lambda_max(V) <= the limit
        # (lambda_max falls with V), on a fine grid of the interpolated table
        Vf = np.linspace(0.0, self._sched_V[-1], 1201)
        vmin = []
        for row in self._sched_lam:
            lam = np.interp(Vf, self._sched_V, row)
            vmin.append([float(Vf[np.argmax(h[i] * lam <= cfg.rk4_h_lambda_max)])
                         if np.any(h[i] * lam <= cfg.rk4_h_lambda_max) else np.inf for i in order])
        # the tick function's table: the rows' loads, per load row the (variant, from speed) in order, the ros2
        # variant's part
        rows = [list(zip(order, row)) for row in vmin]
        imp = self._implicit
        self._tick_schedule = ([float(f) for f in self._sched_fz], rows, sorted(imp[1]) if imp else [],
                               imp[0] if imp else None)

    def _implicit_allowed(self, V: float, kappa_max: float, v0_sq: float) -> bool:
        """The ros2 variant may run: not a cold start nor the launch (V [m/s] below the tyre model's speed floor
        v0, where its slip regularisation dominates), the last tick solved, every driven wheel's measured tyre
        slip |s| / sqrt(V^2 + v0^2) (the model's) within ``kappa_max`` [-], and the plan it linearises along
        calm: since a reset, every node of the plan within the bound (checked once); after a spin or a failed
        solve, a horizon's worth of ticks in a row within it (the plan made anew). A tick it fails runs again
        with the RK4 variant (``RTISolver.step``'s ``retry_variant``)."""
        if self._cold or self._last_status != SOLVER_OK:
            self._upset()
            return False
        if V < self.cfg.tyre_speed_floor_mps:
            return False
        bound = kappa_max * math.sqrt(V * V + v0_sq)
        for s in self._slips:
            if abs(s) > bound:
                self._upset()
                return False
        self._calm_ticks += 1
        if self._upset_since_reset:
            return self._calm_ticks > self._calm_needed
        if not self._plan_calm:
            self._plan_calm = self._plan_within(kappa_max, v0_sq)
        return self._plan_calm

    def _plan_within(self, kappa_max: float, v0_sq: float) -> bool:
        """Every node of the plan has each driven wheel's slip |s| within kappa_max sqrt(V_n^2 + v0^2), V_n the
        mean of the wheels' omega R - s (np.mean's operations: summed in order, then divided), over Python
        floats (it runs on the first warm tick after a cold start, where it took 27-30 µs on numpy buffers and the
        variant choice around np.mean 70-80 µs, on a cold cache)."""
        R = self._R
        rows = [(w.tolist(), sl.tolist()) for w, sl in self._plan_rows]
        n = len(rows)
        for node in range(len(rows[0][0])):
            V_n = 0.0
            for k, (w, sl) in enumerate(rows):
                v = w[node] * R - sl[node]
                V_n = v if k == 0 else V_n + v
            V_n /= n
            bound = kappa_max * math.sqrt(V_n * V_n + v0_sq)
            for _, sl in rows:
                if not abs(sl[node]) <= bound:
                    return False
        return True

    def _upset(self) -> None:
        """A spin, a failed solve or a cold start: the ros2 variant waits for a calm plan (``_implicit_allowed``)."""
        self._calm_ticks = 0
        self._plan_calm = False
        if not self._cold:
            self._upset_since_reset = True

    def reset(self) -> None:
        self._cold = True
        self._last_status = None        # the solver's status of the last tick (None: none since the reset)
        self._plan_calm = False         # the plan's slip has been within the ros2 variant's bound since it was checked
        self._calm_ticks = 0            # ticks in a row with the slip within that bound
        self._upset_since_reset = False  # a spin or a failed solve since the reset
        self._hist_unknown = True      # requests in the powertrain's pipe: not known before the first tick

    def _init_preview_buffers(self) -> None:
        """The buffers of the compiled preview (``traction_preview``): the lookup times [s] (the N + 1 preview
        nodes, then with the delay predictor its nd periods), [S + map offset, V, a], the friction table, the
        cap; its results, the lookup distances [m] and their mu [-], one row per friction parameter."""
        n, n_pred = self.N + 1, max(self._nd, 0)
        k = len(self._lay.p_mu)
        if self._lay.mu_offset_m[0] != 0.0:          # row 0 is looked up at S_fut itself
            raise ValueError("the first friction parameter is expected at offset 0")
        # the lookup times [s] without the delay estimate (fixed): t_fut + dt_delay, the predictor's midpoints
        self._T = np.concatenate([self.t_fut + self._dt_delay, self._pred_t if n_pred else []])
        self._table = (np.zeros(TABLE_CAPACITY + 2), np.zeros(TABLE_CAPACITY + 2))   # edges [m], mu [-]
        self._table_key = None                   # (map version, margin) the table holds
        self._cap = np.full(1, np.inf)           # map_check: every mu capped at this [-] (inf: not)
        self._Q = np.zeros((k, n + n_pred))      # row j: the function's column j (column-major (n + n_pred, k))
        self._MU = np.zeros((k, n + n_pred))
        self._S = self._Q[0, :n]                 # S_fut [m] of the nodes
        self._mu_now = np.zeros(k)               # preview off: the current friction per parameter [-]
        if self._nd > 0:                         # the measured state is the predictor's argument
            self._x0 = self._pred_x0

    def _init_stage_inputs(self) -> None:
        """The per-tick arithmetic run in the solver's tick (``nmpc.stage_inputs``): the compiled tick function
        (``traction_inputs``: delay estimate, preview, loads, integrator variant), then its mu into P's friction
        rows (nodes) and the predictor's (periods), the loads into P's and the predictor's load rows, the
        predictor's switched periods, the requests in the pipe into its input rows, the variant, and the shifted
        plan's motor torques clipped at this tick's bounds."""
        sol, lay, nd, n, cfg = self.solver, self._lay, self._nd, self.N + 1, self.cfg
        P, ip = sol.P, self._ip
        ests = tuple(self._delay_est or ())
        spec = TickSpec(nx=sol.nx, x_tau=tuple(lay.x_tau), t_fut_s=tuple(float(t) for t in self.t_fut),
                        period_s=self.period_s, n_periods=max(nd, 0), offsets_m=tuple(lay.mu_offset_m),
                        preview=cfg.preview, preview_accel=self._preview_accel, margin_s=cfg.delay_margin_s,
                        estimators=ests, loads=WheelLoads(self.veh, lay.wheels), use_measured_ax=cfg.use_measured_ax,
                        gear_ratios=tuple(self._ig), radius_m=self._R, mass_kg=self.veh.chassis.mass_kg,
                        schedule=self._tick_schedule)
        fun, in_names, out_names = tick_function(spec)
        self._feed = np.zeros(feed_size(spec))      # FEED, the demand per motor, per estimator [request, ok]
        # writes the feed's numbers as doubles in one call (a third of numpy's list assignment per tick)
        self._write_feed = partial(struct.Struct(f"{self._feed.size}d").pack_into, memoryview(self._feed), 0)
        self._fz = np.zeros(len(lay.p_fz))           # per driven wheel [N]
        self._ub = np.zeros(len(lay.u_tau))          # per motor [Nm]
        self._variant_out = np.zeros(2)              # [variant, the RK4 variant a failed ros2 tick runs again with]
        self._delay_out = np.array([self._dt_delay, 0.0])   # [dt_delay [s], every estimator identified]
        self._switch = np.zeros(max(nd, 0))          # the predictor's periods that run (1)
        buffers = {"x": self._x0, "feed": self._feed, "T": self._T, "edges": self._table[0],
                   "mu_table": self._table[1], "cap": self._cap, "mu_now": self._mu_now,
                   "positions": self._Q.reshape(-1), "mu": self._MU.reshape(-1), "fz": self._fz,
                   "variant": self._variant_out, "delay": self._delay_out, "switch": self._switch}
        for k, de in enumerate(ests):
            buffers[f"delay_state_{k}"], buffers[f"delay_state_next_{k}"] = de.state, de.next
        copies = []
        for j, name in enumerate(lay.p_mu):
            copies.append(Copy(self._MU[j, :n] if cfg.preview else self._mu_now[j:j + 1], P[ip[name]]))
            if nd > 0:
                copies.append(Copy(self._MU[j, n:], self._UP[self._up_mu[j]]))   # (a predictor: a preview)
        for k, name in enumerate(lay.p_fz):
            copies.append(Copy(self._fz[k:k + 1], P[ip[name]]))
            if nd > 0:
                copies.append(Copy(self._fz[k:k + 1], self._UP[self._up_fz[k]]))
        if nd > 0:
            copies += [Copy(self._req_hist[m], self._UP[r]) for m, r in enumerate(self._up_u)]
            if ests:
                copies.append(Copy(self._switch, self._UP[-1]))
        if spec.schedule is not None:
            # "min": step() sets the variant above every index first, so this writes the choice; a retried tick
            # (RTISolver.step's retry_variant, set before the tick runs again) keeps the retry's variant
            copies.append(Copy(self._variant_out[0:1], sol.variant, "min"))
        copies += [Copy(self._ub[m:m + 1], sol.U[sol.iu[name]], "min") for m, name in enumerate(lay.u_tau)]
        self._inputs = StageInputs(fun, [buffers[k] for k in in_names], [buffers[k] for k in out_names], copies,
                                   codegen=cfg.codegen)
        self._inputs_in_tick = sol.bind_stage_inputs(self._inputs)
        self._retry_variant = self._variant_out[1:2] if spec.schedule is not None else None

    def _predict_delay(self, x0):
        """x after dt_delay from x0 under the requests of the last dt_delay (oldest first); its inputs are the
        stage inputs' (friction, loads, requests) and ``_demand_bounds``' (the demand); where the solver's tick
        predicts (``_pred_in_tick``, not on a cold start) nothing is done here. ``x0`` is the predictor's
        argument ``_pred_x0`` itself (``_initial_state`` writes it)."""
        if self._pred_in_tick and not self._cold:
            return x0                  # the solver's tick predicts from _pred_x0 and _UP (the measured x0 here)
        self._pred_eval()
        xp = self._pred_out
        if not np.isfinite(xp).all():
            return x0
        xp = xp.copy()
        for k, i in enumerate(self._lay.x_tau):
            xp[i] = min(max(xp[i], 0.0), self._tmax[k])
        return xp

    def _remember(self, taus):
        """Append this tick's requests [Nm] to the history of the powertrain's pipe (oldest first)."""
        if self._nd > 0:
            for (older, newer, row), t in zip(self._req_shift, taus):
                older[...] = newer
                row[-1] = t

    def _wheel_torque(self, taus, positive: bool = True) -> float:
        """The total wheel torque [Nm] of the motor torques ``taus`` [Nm] (``positive``: each clipped at 0)."""
        return wheel_torque_Nm(taus, self._ig, max if positive else None)

    def _measured_torques(self, est) -> list:
        """The motors' actual torques [Nm] (front or only motor first) as floats."""
        if len(self._tmax) == 1:
            return [float(est.motor_torque_Nm)]
        return [float(est.motor_torque_Nm), float(est.motor_torque_rear_Nm)]

    def _driver_torques(self, driver) -> list:
        """The driver's demand per motor [Nm] (the vehicle's own split for awd)."""
        if len(self._tmax) == 1:
            return [float(driver.motor_torque_Nm)]
        return [float(driver.motor_torque_Nm), float(driver.motor_torque_rear_Nm)]

    def _output(self, taus, status, t0, info: dict, prediction: Optional[dict] = None) -> ControlOutput:
        """The motor requests ``taus`` [Nm] with the solver status, the step's time since ``t0`` [s] and the records."""
        rear = float(taus[1]) if len(taus) > 1 else 0.0
        return ControlOutput(motor_torque_Nm=float(taus[0]), brake_pressure_bar=0.0, motor_torque_rear_Nm=rear,
                             solver_status=status, solve_time_s=time.perf_counter() - t0,
                             prediction={} if prediction is None else prediction, info=info)

    def step(self, inp: ControlInput) -> ControlOutput:
        t0 = time.perf_counter()
        est = inp.estimate
        tau_d = self._driver_torques(inp.driver)
        if self._nd > 0 and inp.last_request_Nm is not None and not self._hist_unknown:
            # what the gate really sent (BACKUP, ramps) is in the pipe
            self._req_hist[0, -1] = inp.last_request_Nm
            if len(tau_d) > 1 and inp.last_request_rear_Nm is not None:
                self._req_hist[1, -1] = inp.last_request_rear_Nm
        finite = all(map(math.isfinite, tau_d))
        valid = est.valid                 # (Estimate.is_valid, without its generator)
        if not (valid.get("speed_mps") and valid.get("wheel_speed_rad_s")) or not finite:
            self._cold = True
            held = [t if math.isfinite(t) else 0.0 for t in tau_d]
            self._remember(held)
            return self._output(held, SOLVER_FALLBACK, t0, {"invalid_input": 1.0})
        V, S = float(est.speed_mps), float(est.distance_m)
        x0 = self._initial_state(est, V)
        self._tick_inputs(inp, est, valid, S, V, tau_d)
        sol = self.solver
        ub = self._demand_bounds(tau_d)
        cold = self._cold
        if not cold:                      # warm: the plan moved by a period (its torques clipped: stage inputs)
            sol.shift(self.period_s)
        if self._nd > 0 and self._hist_unknown:   # first tick: assume the pipe holds the measured motor torque
            for k, i in enumerate(self._lay.x_tau):
                self._req_hist[k, :] = x0[i]
            self._hist_unknown = False
        if self._tick_schedule is not None:       # above every variant: the tick's "min" copy writes its choice
            self._variant[0] = self._n_variants
        if cold or not self._inputs_in_tick:      # needed here (cold: the predictor) or not run by the tick
            self._inputs.run()
        if self._nd > 0:
            x0 = self._predict_delay(x0)
        if cold:                          # the trajectory from x0 at the bound
            u_init = np.zeros(sol.nu)
            u_init[:len(ub)] = ub
            sol.init_trajectory(x0, u_init)
            self._cold = False
        status = self._last_status = sol.step(x0, retry_variant=self._retry_variant)
        taus = self._command(status, tau_d, ub)
        self._remember(taus)
        pred = self._prediction(inp.t_s, self._S, S, V, self._P_mu[0], self._fz[0]) if self.predictions else None
        return self._output(taus, status, t0, self._info(V), pred)

    def _initial_state(self, est, V: float) -> np.ndarray:
        """x0 = [tau per motor, s per driven wheel, omega per driven wheel] from the estimate (s = omega R - V)."""
        w = est.wheel_speed_rad_s
        R = self._R
        x0 = self._x0
        for i, t in zip(self._lay.x_tau, self._measured_torques(est)):
            x0[i] = t
        slips = self._slips
        for k, (i_w, i_s, j) in enumerate(self._wheel_rows):
            wj = float(w[j])
            x0[i_w] = wj
            x0[i_s] = slips[k] = wj * R - V
        return x0

    def _tick_inputs(self, inp: ControlInput, est, valid: dict, S: float, V: float, tau_d: list) -> None:
        """This tick's numbers for the compiled tick function (``traction_inputs.FEED``, the demand per motor, per
        delay estimator the request sent last period and whether it and the motor's torque are there, each
        estimator's state moved on), the friction table (on a new map or margin) and the map_check cap; preview
        off (the reactive controller): the current friction at the driven wheels on every node, never the map."""
        ax_ok = bool(valid.get("ax_mps2"))
        imp = self._implicit
        implicit_ok = imp is not None and self._implicit_allowed(V, imp[2], imp[3])
        feed = [S + self.cfg.map_offset_m, V, float(est.ax_mps2) if ax_ok else 0.0, ax_ok,
                bool(valid.get("motor_torque_Nm")), implicit_ok, *tau_d]
        if self._delay_est is not None:
            for de, req, key in zip(self._delay_est, (inp.last_request_Nm, inp.last_request_rear_Nm),
                                    ("motor_torque_Nm", "motor_torque_rear_Nm")):
                de.commit()
                if req is not None and valid.get(key):
                    feed += (req, 1.0)
                else:
                    feed += (0.0, 0.0)
        self._write_feed(*feed)
        if not self.cfg.preview:
            self._mu_now[:] = self._current_mu(est, self._mu_now.size)
            return
        margin = self.cfg.localisation_margin_m
        key = (self.friction.version, margin)
        if key != self._table_key:
            if fill_table(*self._table, *self.friction.lookup_table(margin)):
                log.warning("friction map of more than %d edges: coarsened (each merged piece at the lower mu)",
                            TABLE_CAPACITY)
            self._table_key = key
        if self.cfg.map_check:
            cap = self._map_cap(est, S)
            self._cap[0] = np.inf if cap is None else cap

    @staticmethod
    def _current_mu(est, n: int) -> list:
        """The current friction at the driven wheels [-] (the reactive controller's only friction information):
        the estimation layer's ``mu_current`` (on-board estimate; the road's truth in paper conditions); for the
        two-axle OCP (n = 2) each axle's own (``mu_current_axles``)."""
        if n > 1 and len(est.mu_current_axles) == n:
            return [float(m) for m in est.mu_current_axles]
        return [float(est.mu_current)] * n

    def _map_cap(self, est, S: float) -> Optional[float]:
        """The on-board estimate [-] when the map under the (first) driven axle is higher than it by more than
        the tolerance (the wheels contradict the map: every mu is capped at it), else None. Sets ``_mu_cap``."""
        self._mu_cap = None
        if not est.mu_onboard_identified:
            return None
        if self.friction.mu_at1(S + self._axle_offset_m) - est.mu_onboard <= self.cfg.map_check_tolerance_mu:
            return None
        self._mu_cap = float(est.mu_onboard)
        return self._mu_cap

    def _demand_bounds(self, tau_d) -> list:
        """The motor-torque upper bounds (per motor) [Nm]: one motor: the driver's demand; two: each motor's limit
        within the driver's total. They, the demand's parameter rows (of P and of the delay predictor) and
        ``_drives`` (the driver drives: else his torque passes through) are set where the demand changed (and
        always for a zero: 0.0 == -0.0)."""
        key = tuple(tau_d)
        if key == self._demand and 0.0 not in key:
            return self._ubs
        for row, td in zip(self._P_tau_d, tau_d):
            row.fill(td)
        if self._nd > 0:
            for row, td in zip(self._UP_tau_d, tau_d):
                row.fill(td)
        if len(tau_d) == 1:
            ubs = [min(max(tau_d[0], 0.0), self._tmax[0])]
        else:
            total = self._wheel_torque(tau_d)
            ubs = [min(total / ig, tmax) for ig, tmax in zip(self._ig, self._tmax)]
        for bound, ub in zip(self._tau_ub, ubs):
            bound.fill(ub)
        self._ub[:] = ubs                 # the stage inputs clip the shifted plan at it
        self._demand, self._ubs = key, ubs
        self._drives = self._wheel_torque(tau_d, positive=False) > 0 if len(tau_d) > 1 else tau_d[0] > 0
        return ubs

    def _command(self, status: int, tau_d, ub) -> list:
        """Motor torque requests [Nm]: the plan over the control period, clipped; the driver's on FALLBACK
        or when the driver does not drive (regeneration passes through)."""
        if status == SOLVER_FALLBACK:
            self._cold = True
            return list(tau_d)
        if not self._drives:
            return list(tau_d)
        # the plan averaged over the control period it will be held for (ZOH): with T_s shorter
        # than the period (N = 50: 5 ms vs 10 ms) the first input alone is not what the plant gets
        n = self._n_hold
        out = []
        for plan, b in zip(self._tau_plan, ub):
            out.append(min(max(float(plan[0]) if n == 1 else float(plan[:n].mean()), 0.0), b))
        return out

    def _prediction(self, t_s: float, Sfut, S: float, V: float, mu, fz0: float) -> dict:
        """The horizon view of ControlOutput.prediction (keys per driven wheel; tau_m_Nm: the first motor)."""
        X, u, lay = self.solver.X, self.solver.input, self._lay
        sig = smoothed_slip(X[list(lay.x_s)], X[list(lay.x_w)], self._R, self.cfg.slip_smoothing_m2ps2)
        if not self.cfg.preview:
            Sfut = S + V * self.t_fut
        out = {"t_s": t_s + self.t_fut, "S_m": Sfut.copy(), "mu_preview": np.array(mu, float),
               "sigma_ref": np.interp(mu, self._mu_grid, self.table.row_at(fz0))}
        for k, j in enumerate(lay.wheels):
            out[f"slip_ratio_{WHEEL_NAMES[j]}"] = sig[k]
        out["tau_m_Nm"] = X[lay.x_tau[0]].copy()
        if len(lay.x_tau) > 1:
            out["tau_m_rear_Nm"] = X[lay.x_tau[1]].copy()
        for n in lay.eps:
            out[n] = u(n).copy()
        return out

    def _info(self, V: float) -> dict:
        """ControlOutput.info: the solver's and the delay compensation's numbers."""
        info = self.solver.last_info.copy()
        dt_delay = float(self._delay_out[0])
        info["qp_solver"] = 0.0 if info.get("qp_solver") == self.cfg.qp_solver else 1.0
        info["dx_delay_m"] = V * dt_delay
        if self.cfg.preview and self.cfg.map_check:
            info["map_check_active"] = float(self._mu_cap is not None)
        if self._delay_est is not None:
            info["delay_estimate_s"] = dt_delay
            info["delay_identified"] = float(self._delay_out[1])
        info["codegen"] = self._codegen_info
        return info


def _solver_options(cfg: TractionNMPCConfig) -> SolverOptions:
    """The RTI solver's options of ``cfg`` (hpipm: its iteration limit, barrier start and tolerance)."""
    variants = tuple(cfg.substep_variants)
    if cfg.integrator == "rk4" and cfg.implicit_substeps > 0 and variants:
        variants += (("ros2", cfg.implicit_substeps),)
    return SolverOptions(integrator=cfg.integrator, substeps=cfg.substeps, newton_iters=cfg.newton_iters,
                         substep_variants=variants,
                         qp_solver=cfg.qp_solver,
                         qp_options={"hpipm": {"iter_max": cfg.qp_iter_max, "mu0": cfg.qp_mu0,
                                               "res_m_max": cfg.qp_tol_comp}} if cfg.qp_solver == "hpipm" else {},
                         qp_fallback=cfg.qp_fallback, qp_interface=cfg.qp_interface,
                         qp_condensing=cfg.qp_condensing, qp_cond_stages=cfg.qp_cond_stages,
                         qp_soft_slacks=cfg.qp_soft_slacks,
                         hessian_reg=cfg.hessian_reg, codegen=cfg.codegen)


def horizon_overrides(cfg: TractionNMPCConfig, N: int, step_s: float) -> dict:
    """Overrides for horizon N with shooting interval step_s that keep the configured
    integration step sizes (substeps and substep_variants are counts per ``cfg.step_s``)."""
    scale = step_s / cfg.step_s
    substeps = max(1, int(round(cfg.substeps * scale)))
    variants = tuple(sorted({max(1, int(round(n * scale))) for n in cfg.substep_variants} - {substeps},
                            reverse=True))
    implicit = max(1, int(round(cfg.implicit_substeps * scale))) if cfg.implicit_substeps > 0 else 0
    return {"horizon_steps": N, "step_s": step_s, "substeps": substeps, "substep_variants": variants,
            "implicit_substeps": implicit}


__all__ = ["TractionNMPCConfig", "TractionNMPC", "load_traction_config", "horizon_overrides",
           "SOLVER_OK"]
