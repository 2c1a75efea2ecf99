"""Pre-emptive braking DT-NMPC `dt_nmpc` (paper section 4, eqs. (10), (12)-(17)).

Each tick: preview S_fut = S + V t_fut (10) of the path curvature K (17) and the friction mu,
speed limit V_max,n = min(V_veh,max, sqrt(F_s mu g / |K_n|)) [m/s] (16), then one RTI step of the
OCP in ``braking_model``: cost (14), tau_min <= tau_wh <= tau_wh,driver [Nm] hard, V and
|alpha_R| <= alpha_R,max [rad] soft (15). The wheel torque tau_wh goes to the motor when positive,
else to regen first and the friction brakes for the rest [bar]; within ``passthrough_margin_Nm``
of the driver's demand the driver's own request passes. Why: braking before a curve or a lane
change, not in it. Failed solves keep the last valid plan for ``failure_hold_ticks``, then
SOLVER_FALLBACK (the driver's request). Study notes and numbers: docs/braking-study.md.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Optional

import numpy as np

from ..config.tunable import tunable
from ..config.layers import Layer, resolve_layers
from ..config.loader import load_yaml
from ..config.vehicle import VehicleParams
from ..codegen import bind_function_buffer, compiled_or_interpreted
from ..models.constants import G_MPS2
from ..models.loads import drive_shares
from ..nmpc.ocp import SolverOptions
from ..nmpc.rti import RTISolver
from ..nmpc.stage_inputs import Copy, StageInputs
from ..paths import resolve_config
from ..preview.friction import FrictionMap
from ..preview.speed_limit import speed_limit_mps
from .braking_preview import curvature_preview_function, path_table
from .base import SOLVER_FAILED, SOLVER_FALLBACK, SOLVER_NOT_RUN, SOLVER_OK, ControlInput, ControlOutput, rows_slice
from .braking_model import (alpha_R_function, braking_ocp, max_friction_brake_torque_Nm,
                            regen_capacity_Nm, static_loads_N)

_WHEELS = ("omega_FL", "omega_FR", "omega_RL", "omega_RR")
ALPHA_R_MAX_LIMIT_DEG = 30.0    # alpha_R,max must be in (0, this) [deg]: the config check and set_alpha_R_max


@dataclass(frozen=True)
class BrakingNMPCConfig:
    """The defaults of `dt_nmpc`; configs/controllers/dt_nmpc.yaml and scenarios state what differs."""
    name: str = "dt_nmpc"
    horizon_steps: int = 17                    # N; H_P = N step_s = 3.4 s (paper, real time on ZEBRA)
    step_s: float = 0.2                        # T_s [s]
    weight_slack_V: float = 1.0e3              # W_eps,V per (m/s)^2
    weight_slack_alpha: float = 1.0e5          # W_eps,alphaR per rad^2
    weight_torque: float = 1.0                 # W_tau per (tau / torque_scale_Nm)^2
    torque_scale_Nm: float = 1000.0            # wheel-torque normalisation of the cost [Nm]
    safety_factor: float = tunable(0.8, "-", 0.05, 1.0, "F_s of (16): share of the grip the speed limit uses")
    alpha_R_max_deg: float = tunable(6.0, "deg", 0.5, 29.5, "alpha_R,max of (15): rear slip-angle bound")
    mu_source: Literal["map", "constant"] = "map"   # mu in (16) and the tyres: FrictionMap(S_fut) or one value
    mu_constant: Optional[float] = None        # "constant": this value; null: the map at the current S
    steering: Literal["path", "measured", "tracking"] = "path"  # path: atan(L K) + K_us V^2 K | measured: held
    #                                            | tracking: path + the driver model's P feedback (2 more states)
    tau_min_Nm: Optional[float] = None         # [Nm] wheel torque lower bound; null: -(brakes at max pressure + regen)
    V_veh_max_mps: Optional[float] = None      # V_veh,max of (16) [m/s]; null: vehicle max_speed_mps
    curvature_floor_1pm: float = 1.0e-4        # |K| below this counts as straight [1/m]
    use_regen: bool = True                     # negative wheel torque: regen first, then friction brakes
    passthrough_margin_Nm: float = tunable(1.0, "Nm", 0.0, 200.0, "tau_wh this near the driver demand: driver as is")
    reroll_threshold_Nm: float = 50.0          # warm start clipped by more than this -> states re-simulated
    tyre_model: Literal["combined", "pure"] = "combined"   # MF 5.2 combined-slip weighting | pure slip
    tyre_speed_floor_mps: float = 1.0          # v0 of the tyre slip regularisation [m/s]
    saturate_slip: bool = True                 # MF flat beyond the peak slip (robust RTI, see braking_model)
    load_transfer: Literal["forces", "kinematic"] = "kinematic"   # a_x ~ tau/(m R) | from the forces (plant-like)
    integrator: Literal["rk4", "ros2", "irk_euler"] = "ros2"   # L-stable: wheel speeds are stiff at T_s = 0.2 s
    substeps: int = 2                          # per shooting interval (h = 0.1 s)
    qp_solver: str = "hpipm"
    qp_fallback: Optional[str] = None
    qp_condensing: Literal["auto", "none", "partial", "full"] = "auto"   # HPIPM direct binding; auto: by N
    qp_cond_stages: int = 0                    # partial condensing: stages of the condensed QP (0: by N)
    qp_soft_slacks: bool = True                # direct: slack inputs as HPIPM soft constraints (nmpc.slacks)
    hessian_reg: float = 1.0e-6
    codegen: bool = True                       # C code + gcc (cached), else pure casadi
    call_period_s: float = 0.0                 # 0: the runtime's control period
    tau_min_grip_share: Optional[float] = 0.8   # tau_min >= -share mu m g R (what the tyres transmit); null: off
    failure_hold_ticks: int = 20               # failed solves in a row that keep the last valid plan (then FALLBACK)
    steering_preview_s: float = 0.0            # [s] "path" steer from K at S_n + V_n * this (driver preview)
    curvature_sampling: Literal["node", "interval"] = "interval"   # K of (16)/(17) at the nodes | over each stage
    driver_kp_lateral_rad_per_m: float = 0.15  # "tracking": the driver model's gains (sim_ecu DriverConfig
    driver_kp_heading: float = 0.9             #   kp_lateral_rad_per_m, kp_heading, schedule_speed_mps)
    driver_schedule_speed_mps: float = 8.0     #   [m/s], 0 = no speed scheduling
    driver_sideslip_feedforward: bool = False  #   heading error e_psi + beta_ss (DriverConfig sideslip_feedforward)
    tau_max_grip_share: Optional[float] = None  # planned tau_wh,n (n >= 1) <= share mu F_z,driven R; null: off

    def validate(self):
        if self.horizon_steps < 2:
            return ("horizon_steps", "expected >= 2")
        if self.step_s <= 0:
            return ("step_s", "expected > 0")
        if not 0.0 < self.safety_factor <= 1.0:
            return ("safety_factor", "expected 0 < F_s <= 1")
        if not 0.0 < self.alpha_R_max_deg < ALPHA_R_MAX_LIMIT_DEG:
            return ("alpha_R_max_deg", f"expected 0 to {ALPHA_R_MAX_LIMIT_DEG:g} deg")
        if self.tau_min_grip_share is not None and not 0.0 < self.tau_min_grip_share <= 1.5:
            return ("tau_min_grip_share", "expected 0 < share <= 1.5")
        if self.failure_hold_ticks < 1:
            return ("failure_hold_ticks", "expected >= 1")
        if self.steering_preview_s < 0:
            return ("steering_preview_s", "expected >= 0 s")
        if self.driver_kp_lateral_rad_per_m < 0 or self.driver_kp_heading < 0 or self.driver_schedule_speed_mps < 0:
            return ("driver_kp_lateral_rad_per_m", "expected driver-model gains and speed >= 0")
        if self.tau_max_grip_share is not None and not 0.0 < self.tau_max_grip_share <= 1.5:
            return ("tau_max_grip_share", "expected 0 < share <= 1.5")
        if self.substeps < 1:
            return ("substeps", "expected >= 1")
        if self.qp_cond_stages < 0 or self.qp_cond_stages > self.horizon_steps:
            return ("qp_cond_stages", f"expected 0 (by N) to horizon_steps = {self.horizon_steps}")
        if self.tau_min_Nm is not None and self.tau_min_Nm >= 0:
            return ("tau_min_Nm", "expected a negative wheel torque [Nm]")
        if self.mu_constant is not None and not 0.0 < self.mu_constant <= 1.5:
            return ("mu_constant", "expected mu in (0, 1.5]")


def load_braking_config(path: str | Path, **overrides) -> BrakingNMPCConfig:
    """The defaults with the keys of ``path`` and then ``overrides`` (errors name ``path``), validated."""
    return resolve_layers(BrakingNMPCConfig, [Layer(str(path), load_yaml(path)),
                                              Layer(str(path), overrides, "controller_overrides")]).config


class BrakingNMPC:
    """Controller protocol implementation of `dt_nmpc`."""

    def __init__(self, cfg: BrakingNMPCConfig, vehicle: VehicleParams, friction: FrictionMap, path=None,
                 period_s: float = 0.01):
        self.cfg, self.veh, self.friction, self.path = cfg, vehicle, friction, path
        self.name = cfg.name
        self.period_s = cfg.call_period_s or period_s
        b = vehicle.brakes
        self._nm_per_bar = 2.0 * (b.front_torque_per_bar_Nm + b.rear_torque_per_bar_Nm)
        self._ig = vehicle.driveline.gear_ratio
        # awd: the drive torque per axle by the vehicle's capacity shares; gear ratio per motor
        self._shares = drive_shares(vehicle)
        self._igs = tuple(d.driveline.gear_ratio for d in vehicle.drives)
        self.tau_min = cfg.tau_min_Nm if cfg.tau_min_Nm is not None else \
            -(max_friction_brake_torque_Nm(vehicle) + (regen_capacity_Nm(vehicle, 1.0) if cfg.use_regen else 0.0))
        self.v_veh_max = cfg.V_veh_max_mps or vehicle.max_speed_mps
        fzf, fzr = static_loads_N(vehicle)
        self._fz_driven_N = sum(2.0 * (fzf if d.axle == "front" else fzr) for d in vehicle.drives)
        N, Ts = cfg.horizon_steps, cfg.step_s
        self._driver_model = (cfg.driver_kp_lateral_rad_per_m, cfg.driver_kp_heading, cfg.driver_schedule_speed_mps,
                              cfg.driver_sideslip_feedforward) if cfg.steering == "tracking" else None
        self.ocp = braking_ocp(vehicle, cfg, self.tau_min, self._driver_model)
        self.opts = SolverOptions(integrator=cfg.integrator, substeps=cfg.substeps, qp_solver=cfg.qp_solver,
                                  qp_fallback=cfg.qp_fallback, hessian_reg=cfg.hessian_reg, codegen=cfg.codegen,
                                  qp_condensing=cfg.qp_condensing, qp_cond_stages=cfg.qp_cond_stages,
                                  qp_soft_slacks=cfg.qp_soft_slacks,
                                  fallback_after=cfg.failure_hold_ticks + 1)
        self.solver = RTISolver(self.ocp, self.opts)
        sol = self.solver
        self._ix, self._ip = sol.ix, sol.ip
        # x0 rows of the measured states, the scalar parameter rows (one assignment each per tick)
        self._ix_meas = rows_slice([sol.ix[n] for n in ("S", "V", "beta", "psi_dot", *_WHEELS)])
        self._ip_scalars = rows_slice([sol.ip[n] for n in ("delta_meas", "w_path", "tau_wh_driver", "regen_max")])
        self._p_scalars = np.zeros((4, 1))
        self._codegen_info = 1.0 if sol.backend == "codegen" else 0.0
        self._tau_lb, self._tau_ub = sol.input_bounds("tau_wh")
        self._vmax_ub = sol.h_bounds("V_soft")[1]
        # rows of the plan (views of the solver's fixed buffers: X, U are written in place)
        self._plan_S, self._plan_V, self._plan_beta = (sol.state(n) for n in ("S", "V", "beta"))
        self._plan_tau, self._plan_eps_V, self._plan_eps_aR = (sol.input(n) for n in ("tau_wh", "eps_V", "eps_alphaR"))
        self._tau_over = np.zeros(N)          # planned tau_wh over its new upper bound [Nm] (warm start)
        # alpha_R over the horizon [rad]: casadi's map (compiled with codegen: the same IEEE results) evaluated
        # from X into a fixed buffer (no argument conversion)
        alpha = alpha_R_function(vehicle, cfg.tyre_model, cfg.tyre_speed_floor_mps, self._driver_model).map(N + 1)
        self._alpha = compiled_or_interpreted(alpha, self.opts.compiler) if cfg.codegen else alpha
        self._alpha_out = np.zeros(N + 1)
        if not sol.X.flags.f_contiguous:      # the buffer has to read X itself, not a copy of it
            raise RuntimeError("BrakingNMPC: the solver's X buffer is not Fortran-ordered")
        self._alpha_buf, self._alpha_eval = bind_function_buffer(self._alpha, [sol.X], [self._alpha_out])
        self.N, self.Ts = N, Ts
        self.t_fut = np.arange(N + 1) * Ts
        self._x0 = np.zeros(self.ocp.model.nx)
        self._init_stage_inputs()
        self.set_alpha_R_max(math.radians(cfg.alpha_R_max_deg))
        self.reset()

    def _init_stage_inputs(self) -> None:
        """The preview's buffers and, with curvature_sampling "interval" on a path, the compiled curvature preview
        and speed limit (``braking_preview``) run in the solver's tick (``nmpc.stage_inputs``), its K_ref (K_car)
        into P and V_max into the soft speed bound; mu into P there too."""
        sol, n = self.solver, self.N + 1
        self._S_fut, self._mu = np.zeros(n), np.zeros(n)      # S_fut (10) [m], mu [-] per node
        self._plan_in = np.zeros((2, n))      # the plan the steering's curvature is taken along: S_n [m], V_n [m/s]
        self._q = np.zeros(2)                 # V [m/s], F_s [-]
        self._K, self._K_ref, self._K_car, self._vmax = (np.zeros(n) for _ in range(4))
        driver = self._driver_model is not None
        copies = [Copy(self._mu, sol.P[self._ip["mu"]])]
        fun, ins, outs = None, [], []
        self._compiled_preview = self.path is not None and self.cfg.curvature_sampling == "interval"
        if self._compiled_preview:
            self._path_table = path_table(self.path.s_m, self.path.curvature_1pm)
            fun = curvature_preview_function(n, self.path.s_m.size, self.Ts, self.cfg.steering_preview_s, driver,
                                             self.v_veh_max, self.cfg.curvature_floor_1pm)
            ins = [self._S_fut, self._plan_in.reshape(-1), self._q, self._mu, self._path_table]
            outs = [self._K, self._K_ref, self._K_car, self._vmax]
            copies.append(Copy(self._K_ref, sol.P[self._ip["K_ref"]]))
            if driver:
                copies.append(Copy(self._K_car, sol.P[self._ip["K_car"]]))
            copies.append(Copy(self._vmax[:self.N], self._vmax_ub))
        self._inputs = StageInputs(fun, ins, outs, copies, codegen=self.cfg.codegen, compiler=self.opts.compiler)
        self._inputs_in_tick = sol.bind_stage_inputs(self._inputs)

    # ---- runtime parameters ---------------------------------------------------------------
    def set_alpha_R_max(self, alpha_rad: float) -> None:
        """alpha_R,max of (15) [rad], constant over the horizon, may change between calls."""
        if not 0.0 < alpha_rad < math.radians(ALPHA_R_MAX_LIMIT_DEG):
            raise ValueError(f"alpha_R_max {alpha_rad} rad: expected 0 to {ALPHA_R_MAX_LIMIT_DEG:g} deg")
        self.alpha_R_max = float(alpha_rad)
        self.solver.h_bounds("alpha_R_upper")[1][:] = self.alpha_R_max
        self.solver.h_bounds("alpha_R_lower")[0][:] = -self.alpha_R_max

    def retuned(self, values: dict) -> None:
        """Live calibration replaced ``self.cfg`` with ``values``: move what derives from them."""
        if "alpha_R_max_deg" in values:
            self.set_alpha_R_max(math.radians(self.cfg.alpha_R_max_deg))

    def reset(self) -> None:
        self._cold = True
        self._tau_last = None          # last commanded wheel torque while active [Nm]

    # ---- helpers --------------------------------------------------------------------------
    def driver_wheel_torque_Nm(self, motor_torque_Nm: float, brake_pedal_pct: float,
                               motor_torque_rear_Nm: float = 0.0) -> float:
        """tau_wh,driver [Nm]: motor torque * i_g (awd: of both motors) - pedal brake torque summed over the wheels."""
        p = max(brake_pedal_pct, 0.0) * self.veh.brakes.max_pressure_bar / 100.0
        drive = motor_torque_Nm * self._ig
        if len(self._igs) > 1:
            drive += motor_torque_rear_Nm * self._igs[1]
        return drive - p * self._nm_per_bar

    def split(self, tau_wh: float, speed_mps: float) -> tuple[float, float]:
        """(motor torque [Nm] of the front or only motor, brake pressure [bar]) for a total wheel torque [Nm]."""
        motors, brake = self.split_all(tau_wh, speed_mps)
        return motors[0], brake

    def _regen_capacity(self, speed_mps: float) -> float:
        """The regenerative wheel torque available [Nm] (0 without use_regen)."""
        return regen_capacity_Nm(self.veh, speed_mps) if self.cfg.use_regen else 0.0

    def split_all(self, tau_wh: float, speed_mps: float) -> tuple[tuple[float, ...], float]:
        """(torque per motor [Nm], brake pressure [bar]) for a total wheel torque [Nm]; awd: the drive
        (or regenerative) torque shared by the axles' capacities."""
        return self._split_with_capacity(tau_wh, self._regen_capacity(speed_mps))

    def _split_with_capacity(self, tau_wh: float, regen_cap: float) -> tuple[tuple[float, ...], float]:
        """``split_all`` with the regen capacity [Nm] of the speed given (``_regen_capacity``)."""
        if tau_wh >= 0.0:
            return tuple(sh * tau_wh / ig for sh, ig in zip(self._shares, self._igs)) if len(self._igs) > 1 \
                else (tau_wh / self._ig,), 0.0
        regen = max(tau_wh, -regen_cap) if self.cfg.use_regen else 0.0
        motors = tuple(sh * regen / ig for sh, ig in zip(self._shares, self._igs)) if len(self._igs) > 1 \
            else (regen / self._ig,)
        return motors, min(-(tau_wh - regen) / self._nm_per_bar, self.veh.brakes.max_pressure_bar)

    def _steer_plan(self, S_fut, V: float):
        """(S_n [m], V_n [m/s]) the steering curvature is taken along: the last plan's, S_fut (10) when cold."""
        if self._cold:
            return S_fut, np.full(self.N + 1, V)
        return self._plan_S, self._plan_V

    def _curvatures(self, S_fut, V: float):
        """(K of (16)/(17), K_ref of the steering, K_car of the driver model or None) per node [1/m]."""
        driver = self._driver_model is not None
        if self.path is None:
            K = np.zeros(self.N + 1)
            return K, K, (K if driver else None)
        K = np.asarray(self.path.curvature_at(S_fut), float)
        if not (self.cfg.steering_preview_s > 0 or driver):
            return K, K, None
        # steer curvature along the predicted positions, a preview time ahead as the driver model looks;
        # K_car at the car for the heading error
        Sn, Vn = self._steer_plan(S_fut, V)
        K_ref = self.path.curvature_at(Sn + Vn * self.cfg.steering_preview_s)
        return K, K_ref, (self.path.curvature_at(Sn) if driver else None)

    def _preview(self, S: float, V: float):
        """S_fut (10) [m], K (17) [1/m], mu [-], V_max,n (16) [m/s] per node, the steering's (K_ref, K_car) [1/m]
        (buffers). With the compiled preview K, V_max and the steering's curvatures are the tick's (its inputs
        are set here; None for the steering's), else computed here."""
        S_fut = self._S_fut
        np.multiply(self.t_fut, V, out=S_fut)
        S_fut += S
        mu = self._mu
        if self.cfg.mu_source == "map":
            self.friction.mu_at_min_into(S_fut, 0.0, out=mu)
        else:
            mu.fill(self.cfg.mu_constant if self.cfg.mu_constant is not None else self.friction.mu_at1(S))
        if self._compiled_preview:
            Sn, Vn = self._steer_plan(S_fut, V)
            self._plan_in[0], self._plan_in[1] = Sn, Vn
            self._q[0], self._q[1] = V, self.cfg.safety_factor
            return S_fut, self._K, mu, self._vmax, None
        K, K_ref, K_car = self._curvatures(S_fut, V)
        vmax = speed_limit_mps(K, mu, self.cfg.safety_factor, self.v_veh_max, self.cfg.curvature_floor_1pm)
        return S_fut, K, mu, vmax, (K_ref, K_car)

    # ---- the tick -------------------------------------------------------------------------
    def step(self, inp: ControlInput) -> ControlOutput:
        t0 = time.perf_counter()
        est, drv = inp.estimate, inp.driver
        tau_m_d, pedal = float(drv.motor_torque_Nm), float(drv.brake_pedal_pct)
        p_driver = max(pedal, 0.0) * self.veh.brakes.max_pressure_bar / 100.0
        valid = est.valid.get          # Estimate.is_valid of one name, without its generator (~1 us a name)
        measured = valid("speed_mps", False) and valid("wheel_speed_rad_s", False)
        if not measured or not (math.isfinite(tau_m_d) and math.isfinite(pedal)):
            self._cold = True
            return _invalid_input_output(tau_m_d, p_driver, t0, float(drv.motor_torque_rear_Nm))
        V, S = float(est.speed_mps), float(est.distance_m)
        tau_m_d_rear = float(drv.motor_torque_rear_Nm)
        tau_d = self.driver_wheel_torque_Nm(tau_m_d, pedal, tau_m_d_rear)
        x0 = self._initial_state(est, S, V, valid)
        S_fut, K, mu, vmax, steer = self._preview(S, V)
        tmin = self._torque_floor(float(mu[0]))
        ub = max(tau_d, tmin)
        regen_cap = self._regen_capacity(V)
        delta_meas = est.road_wheel_angle_rad if valid("road_wheel_angle_rad", False) else 0.0
        self._set_parameters(tau_d, regen_cap, delta_meas, steer)
        self._set_bounds(ub, tmin, mu, vmax)
        self._warm_start(x0, ub, tmin)
        status = self._solve(x0, t0)
        tau_cmd = self._command(status, tau_d, tmin, ub)
        if tau_cmd >= tau_d - self.cfg.passthrough_margin_Nm:
            motors, brake = (tau_m_d, tau_m_d_rear), p_driver
        else:
            motors, brake = self._split_with_capacity(tau_cmd, regen_cap)
        motor, rear = motors[0], (motors[1] if len(self._igs) > 1 else 0.0)
        pred = self._prediction(inp.t_s, S_fut, K, mu, vmax)
        info = self._info(tau_d, tau_cmd, vmax, pred)
        return ControlOutput(motor_torque_Nm=float(motor), brake_pressure_bar=float(brake),
                             motor_torque_rear_Nm=float(rear), solver_status=status,
                             solve_time_s=time.perf_counter() - t0, prediction=pred, info=info)

    def _initial_state(self, est, S: float, V: float, valid) -> np.ndarray:
        """x0 from the estimate (sideslip and yaw rate 0 when not ``valid(name, False)``)."""
        x0, ix = self._x0, self._ix
        beta = est.sideslip_rad if valid("sideslip_rad", False) else 0.0
        r = est.yaw_rate_rad_s if valid("yaw_rate_rad_s", False) else 0.0
        x0[self._ix_meas] = (S, V, beta, r, *est.wheel_speed_rad_s)
        if self._driver_model is not None:   # on the line, moving along it (lateral offset not measured)
            x0[ix["e_lat"]], x0[ix["e_psi"]] = 0.0, -x0[ix["beta"]]
        return x0

    def _torque_floor(self, mu0: float) -> float:
        """tau_min of this tick [Nm]: the configured floor, raised to -share mu m g R with tau_min_grip_share."""
        tmin = self.tau_min
        if self.cfg.tau_min_grip_share is not None:
            c = self.veh.chassis
            tmin = max(tmin, -self.cfg.tau_min_grip_share * mu0 * c.mass_kg * G_MPS2 * self.veh.wheel.radius_m)
        return tmin

    def _set_parameters(self, tau_d: float, regen_cap: float, delta_meas: float, steer) -> None:
        """The per-stage parameters p of the OCP (mu and the compiled preview's: the stage inputs); ``steer``:
        (K_ref, K_car or None) of ``_curvatures`` [1/m], None: the compiled preview's."""
        P, ip = self.solver.P, self._ip
        if steer is not None:
            K_ref, K_car = steer
            P[ip["K_ref"]] = K_ref
            if K_car is not None:
                P[ip["K_car"]] = K_car
        col = self._p_scalars       # delta_meas, w_path, tau_wh_driver, regen_max: constant over the horizon
        col[0, 0] = delta_meas
        col[1, 0] = 0.0 if self.cfg.steering == "measured" else 1.0
        col[2, 0] = tau_d
        col[3, 0] = regen_cap
        P[self._ip_scalars] = col

    def _set_bounds(self, ub: float, tmin: float, mu, vmax) -> None:
        """Wheel-torque bounds per stage and the soft speed limit V_max,fut,n."""
        tau_ub = self._tau_ub
        tau_ub.fill(ub)
        if self.cfg.tau_max_grip_share is not None:
            # no planned traction torque beyond what the driven axle transmits (stages n >= 1; stage 0
            # keeps the driver's demand): a wound-up driver demand spins the predicted driven wheels,
            # whose flat (saturated) force lets them diverge and the RTI linearisation with them
            cap = self.cfg.tau_max_grip_share * mu[1:self.N] * self._fz_driven_N * self.veh.wheel.radius_m
            tau_ub[1:] = np.maximum(np.minimum(ub, cap), tmin)
        self._tau_lb.fill(tmin)
        if not self._compiled_preview:
            self._vmax_ub[:] = vmax[:self.N]

    def _warm_start(self, x0, ub: float, tmin: float) -> None:
        """Cold: roll out from the last commanded torque; warm: shift the plan and clip it to the bounds."""
        sol = self.solver
        if self._cold:
            # cold (re)start from the last commanded torque, not the driver's (a driver winding up
            # against the braking would put the first linearisation far beyond the grip limit)
            u_start = ub if self._tau_last is None else min(ub, max(self._tau_last, tmin))
            u0 = np.zeros(sol.nu)
            u0[sol.iu["tau_wh"]] = u_start
            self._inputs.run()              # the rollout's parameters: this tick's
            sol.rollout(x0, u0)
            sol.reset_failures()
            self._cold = False
        else:
            sol.shift(self.period_s)
            tau_plan = self._plan_tau
            over = np.subtract(tau_plan, self._tau_ub, out=self._tau_over)
            over = float(over[over.argmax()])      # the max (NaN if any), without ufunc.reduce's set-up
            tau_plan.clip(tmin, self._tau_ub, out=tau_plan)
            if over > self.cfg.reroll_threshold_Nm:
                # the driver's demand dropped below the planned torque: re-simulate the states with
                # the clipped inputs, so the RTI does not start from large shooting gaps
                self._inputs.run()
                sol.rollout(x0)

    def _solve(self, x0, t0: float) -> int:
        """One RTI step; a failed one keeps the last valid plan (or FALLBACK, which makes the next tick cold)."""
        sol = self.solver
        if not self._inputs_in_tick:
            self._inputs.run()
        try:
            status = sol.step(x0)
        except RuntimeError:        # casadi's QP interface raises on NaN bounds (diverged linearisation)
            status = sol.record_failure()
            sol.last_info = {"qp_violation": float("nan"), "qp_solver": "exception", "qp_ok": 0.0,
                             "solve_time_s": time.perf_counter() - t0}
        if status == SOLVER_OK:
            return status
        # SOLVER_FAILED (up to failure_hold_ticks in a row, SolverOptions.fallback_after): keep the last
        # valid (shifted) plan, re-simulated from the measured state so the next RTI starts without gaps
        finite = bool(np.all(np.isfinite(sol.X)) and np.all(np.isfinite(sol.U)))
        if finite and status == SOLVER_FAILED:
            sol.rollout(x0)
            finite = bool(np.all(np.isfinite(sol.X)))
        else:
            status = SOLVER_FALLBACK
        if not finite:
            self._cold = True
        return status

    def _command(self, status: int, tau_d: float, tmin: float, ub: float) -> float:
        """Commanded wheel torque [Nm]: the plan's first input clipped, the driver's on FALLBACK."""
        if status == SOLVER_FALLBACK:
            self._cold = True
            self._tau_last = None
            return tau_d
        tau_cmd = min(max(float(self._plan_tau[0]), tmin), ub)
        self._tau_last = tau_cmd
        return tau_cmd

    def _prediction(self, t_s: float, S_fut, K, mu, vmax) -> dict:
        """The horizon view of ControlOutput.prediction (copies: the plan's buffers change next tick)."""
        self._alpha_eval()          # alpha_R of X into self._alpha_out
        return {"t_s": t_s + self.t_fut, "S_m": self._plan_S.copy(), "S_fut_m": S_fut.copy(),
                "V_mps": self._plan_V.copy(), "V_max_mps": vmax.copy(), "curvature_1pm": K.copy(),
                "mu_preview": mu.copy(),
                "alpha_R_rad": self._alpha_out.copy(), "beta_rad": self._plan_beta.copy(),
                "tau_wh_Nm": self._plan_tau.copy(), "eps_V": self._plan_eps_V.copy(),
                "eps_alphaR": self._plan_eps_aR.copy()}

    def _info(self, tau_d: float, tau_cmd: float, vmax, pred: dict) -> dict:
        """ControlOutput.info: the solver's and this tick's numbers."""
        last = self.solver.last_info
        return {**last, "qp_solver": 0.0 if last.get("qp_solver") == self.cfg.qp_solver else 1.0,
                "codegen": self._codegen_info, "tau_wh_driver_Nm": tau_d, "tau_wh_Nm": tau_cmd,
                "V_max_now_mps": float(vmax[0]), "V_max_min_mps": float(vmax.min()),
                "alpha_R_max_rad": self.alpha_R_max, "eps_V_max": float(pred["eps_V"].max()),
                "eps_alphaR_max": float(pred["eps_alphaR"].max())}


def _invalid_input_output(tau_m_d: float, p_driver: float, t0: float, tau_m_d_rear: float = 0.0) -> ControlOutput:
    """The driver's request as is (0 where not finite), solver not run."""
    return ControlOutput(motor_torque_Nm=tau_m_d if math.isfinite(tau_m_d) else 0.0,
                         motor_torque_rear_Nm=tau_m_d_rear if math.isfinite(tau_m_d_rear) else 0.0,
                         brake_pressure_bar=p_driver if math.isfinite(p_driver) else 0.0,
                         solver_status=SOLVER_NOT_RUN, solve_time_s=time.perf_counter() - t0,
                         info={"invalid_input": 1.0})


def make_braking_controller(vehicle: VehicleParams, friction: FrictionMap, path=None, *, period_s: float = 0.01,
                            overrides: dict | None = None, config_path: str | Path | None = None) -> BrakingNMPC:
    """Load configs/controllers/dt_nmpc.yaml (+ overrides, keys of BrakingNMPCConfig) and build."""
    if config_path is None:
        config_path = resolve_config("dt_nmpc", "controllers")
    cfg = load_braking_config(config_path, **(overrides or {}))
    return BrakingNMPC(cfg, vehicle, friction, path, period_s)


__all__ = ["BrakingNMPCConfig", "BrakingNMPC", "load_braking_config", "make_braking_controller",
           "speed_limit_mps"]
