"""Pre-emptive braking DT-NMPC `dt_nmpc` (paper section 4, eqs. (10), (12)-(17)).

Each call: S_fut = S + V t_fut (10); K_ref,fut = path.curvature_at(S_fut) (17); mu along the
horizon from the FrictionMap at S_fut ("map") or one value ("constant"); V_max,fut,n =
min(V_veh,max, sqrt(F_s mu g / |K_n|)) (16). One RTI step of the OCP in ``braking_model``:
cost (14), tau_min <= tau_wh <= tau_wh,driver hard, V_n - eps_V <= V_max,n and
|alpha_R,n| - eps_aR <= alpha_R,max soft (15). alpha_R,max is a runtime parameter
(``set_alpha_R_max``).

tau_wh,driver = driver motor torque * i_g - pedal % * p_max / 100 * (sum of torque per bar).

Steering over the horizon (config ``steering``), default "path": delta_n = atan(L K_n) +
K_us V_n^2 K_n, the steer a path-following driver needs at the predicted speed. Holding the
measured road-wheel angle ("measured") predicts a straight car on the approach to a curve or
a lane change, so the alpha_R constraint could only act once the driver already steers, too
late for the ISO 3888-2 entry; the path is known anyway (it is the curvature preview).
"tracking": the feed-forward plus the path-tracking driver's P feedback on the predicted lateral
and heading errors (two more states, ``driver_*`` gains, see braking_model): in a lane change the
driver's feedback adds steer and the rear slip angle, which the feed-forward alone under-predicts
by about 1 deg (3.4 vs 4.4 deg on ISO 3888-2 at 14 m/s). The errors start at e = 0, e_psi = -beta
(the car on the line, moving along it): the runtime does not measure the lateral offset.

Curvature along the horizon (``curvature_sampling``): "node" takes K at the 18 shooting nodes
S_fut,n of (10), 3-4 m apart at 15-20 m/s, which misses a curvature peak 3 m long (ISO 3888-2 after
section 1: K = 0.045 1/m, seen as <= 0.035). "interval" (default): V_max,fut,n of (16) from the
largest |K| between S_fut,n - V T_s and S_fut,n + V T_s (braking into a curve the car is faster
than V_n until the next node, accelerating out of it since the previous one: V_n <= V_max over both
stretches keeps the speed under the limit in between, and the intervention ends as the car leaves
the curve, not one stage before: U-turn release 59.8 m, arc end 59.9 m; 58.0 m with the forward
stretch only), and the steer of stage n from the mean curvature over the stage (piecewise-constant
steer with the right area).

Integrator: the wheel-speed states are stiff at T_s = 0.2 s (wheel-slip eigenvalue ~ -R^2 C_x /
(J_w V) = -300 ... -1300 1/s against body modes of ~ -10 ... -30 1/s): explicit RK4 would need
~50-100 substeps per interval. The engine's L-stable 2-stage Rosenbrock "ros2" with 2 substeps
(h = 0.1 s) damps the wheel mode onto its quasi-static slip and keeps the body accurate (against
RK4 with 400 substeps over the 3.4 s horizon: V < 0.05 m/s, beta and alpha_R < 0.6 deg in
lane-change and curve-braking rollouts; 1 substep: ~1.2 deg, 3 substeps: 2x the solve time).
The MF curves are made flat beyond the peak slip (``saturate_slip``) so that no unstable wheel
mode remains for the RTI linearisation (see braking_model).

Actuation split of the first input tau_wh: tau >= 0 -> motor tau / i_g; tau < 0 -> regenerative
motor torque down to the motor's envelope min(|T_min|, P_max / omega_m), then friction brake
pressure -rest / (sum over wheels of torque per bar). If tau_wh is within ``passthrough_margin_Nm``
of the driver demand, the driver's own request (motor torque and pedal pressure) goes through.

Lower torque bound: tau_min = max(actuators, -tau_min_grip_share mu m g R) when the share is set: a
planned torque beyond what the tyres transmit locks the predicted wheels, whose (saturated, flat)
force then has no sensitivity to the torque and the RTI step diverges (seen at F_s = 1 on ISO 3888-2).
Upper torque bound of the planned stages (``tau_max_grip_share``, null = off): tau_wh,n <= max(tau_min,
min(tau_wh,driver, share mu_n F_z,driven,static R)) for n >= 1; stage 0 (the applied torque) keeps the
driver's demand, so pass-through and acceleration are unchanged. Without it, the driver's wound-up
demand (ISO 3888-2 approach: +2222 Nm while the NMPC brakes) is what cost (14) asks for at the far
stages; in the lane changes the inner driven wheel is nearly unloaded, that torque spins it through the
open differential, its (saturated, flat) force has no sensitivity and the predicted wheel speeds of
the last stages diverge (1e3-1e5 rad/s) until a QP fails (15-17 per run at 6-9 deg, 8 at 3 deg; none with share 0.1).
(A torque-rate term with an actuator state in the model was tried and did not remove them: ISO 6
deg, 19-20 failed ticks with W = 1.)
Solver failure: the last valid plan (shifted, re-simulated from the measured state) keeps being
applied for up to ``failure_hold_ticks`` failed solves in a row (SOLVER_FAILED), then SOLVER_FALLBACK
(driver's request, cold restart). A cold restart rolls out the last commanded torque, not the
driver's (a driver winding up against the braking would start the RTI far beyond the grip limit).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Literal, Optional

import numpy as np

from ..config.loader import ConfigError, load_dataclass
from ..config.vehicle import VehicleParams
from ..nmpc.ocp import SolverOptions
from ..nmpc.rti import RTISolver
from ..preview.friction import FrictionMap
from ..preview.speed_limit import speed_limit_mps
from .base import SOLVER_FAILED, SOLVER_FALLBACK, SOLVER_NOT_RUN, SOLVER_OK, ControlInput, ControlOutput
from .braking_model import (alpha_R_function, braking_ocp, max_friction_brake_torque_Nm,
                            regen_capacity_Nm, static_loads_N)

G = 9.81


@dataclass(frozen=True)
class BrakingNMPCConfig:
    """configs/controllers/dt_nmpc.yaml."""
    name: str = "dt_nmpc"
    horizon_steps: int = 17                    # N; H_P = N step_s = 3.4 s (paper, real time on ZEBRA)
    step_s: float = 0.2                        # T_s [s]
    weight_slack_V: float = 1.0e3              # W_eps,V per (m/s)^2
    weight_slack_alpha: float = 1.0e5          # W_eps,alphaR per rad^2
    weight_torque: float = 1.0                 # W_tau per (tau / torque_scale_Nm)^2
    torque_scale_Nm: float = 1000.0            # wheel-torque normalisation of the cost [Nm]
    safety_factor: float = 0.8                 # F_s of (16), <= 1
    alpha_R_max_deg: float = 6.0               # alpha_R,max of (15) [deg] (runtime-settable)
    mu_source: Literal["map", "constant"] = "map"   # mu in (16) and the tyres: FrictionMap(S_fut) or one value
    mu_constant: Optional[float] = None        # "constant": this value; null: the map at the current S
    steering: Literal["path", "measured", "tracking"] = "path"  # steer over the horizon (see module docstring)
    tau_min_Nm: Optional[float] = None         # [Nm] wheel torque lower bound; null: -(brakes at max pressure + regen)
    V_veh_max_mps: Optional[float] = None      # V_veh,max of (16) [m/s]; null: vehicle max_speed_mps
    curvature_floor_1pm: float = 1.0e-4        # |K| below this counts as straight [1/m]
    use_regen: bool = True                     # negative wheel torque: regen first, then friction brakes
    passthrough_margin_Nm: float = 1.0         # tau_wh within this of the driver demand -> driver request as is
    reroll_threshold_Nm: float = 50.0          # warm start clipped by more than this -> states re-simulated
    tyre_model: Literal["combined", "pure"] = "combined"
    tyre_speed_floor_mps: float = 1.0          # v0 of the tyre slip regularisation [m/s]
    saturate_slip: bool = True                 # MF flat beyond the peak slip (robust RTI, see braking_model)
    load_transfer: Literal["forces", "kinematic"] = "kinematic"   # a_x ~ tau/(m R) | from the forces (plant-like)
    integrator: Literal["rk4", "ros2", "irk_euler"] = "ros2"
    substeps: int = 2                          # per shooting interval
    qp_solver: str = "hpipm"
    qp_fallback: Optional[str] = None
    hessian_reg: float = 1.0e-6
    codegen: bool = True                       # C code + gcc (cached), else pure casadi
    call_period_s: float = 0.0                 # 0: the runtime's control period
    tau_min_grip_share: Optional[float] = None  # tau_min >= -share mu m g R (what the tyres transmit); null: off
    failure_hold_ticks: int = 20               # failed solves in a row that keep the last valid plan
    steering_preview_s: float = 0.0            # [s] "path" steer from K at S_n + V_n * this (driver preview)
    curvature_sampling: Literal["node", "interval"] = "interval"   # K of (16)/(17) at the nodes or over each stage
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
        if not 0.0 < self.alpha_R_max_deg < 30.0:
            return ("alpha_R_max_deg", "expected 0 to 30 deg")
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
        if self.tau_min_Nm is not None and self.tau_min_Nm >= 0:
            return ("tau_min_Nm", "expected a negative wheel torque [Nm]")
        if self.mu_constant is not None and not 0.0 < self.mu_constant <= 1.5:
            return ("mu_constant", "expected mu in (0, 1.5]")


def load_braking_config(path: str | Path, **overrides) -> BrakingNMPCConfig:
    cfg = load_dataclass(BrakingNMPCConfig, path)
    if overrides:
        try:
            cfg = replace(cfg, **overrides)
        except TypeError as exc:
            raise ConfigError(str(path), "controller_overrides", str(exc)) from None
        problem = cfg.validate()
        if problem:
            raise ConfigError(str(path), f"controller_overrides.{problem[0]}", problem[1])
    return cfg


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
        self.tau_min = cfg.tau_min_Nm if cfg.tau_min_Nm is not None else \
            -(max_friction_brake_torque_Nm(vehicle) + (regen_capacity_Nm(vehicle, 1.0) if cfg.use_regen else 0.0))
        self.v_veh_max = cfg.V_veh_max_mps or vehicle.max_speed_mps
        fzf, fzr = static_loads_N(vehicle)
        self._fz_driven_N = 2.0 * (fzf if vehicle.driveline.driven_axle == "front" else fzr)
        N, Ts = cfg.horizon_steps, cfg.step_s
        self._driver_model = (cfg.driver_kp_lateral_rad_per_m, cfg.driver_kp_heading, cfg.driver_schedule_speed_mps,
                              cfg.driver_sideslip_feedforward) if cfg.steering == "tracking" else None
        self.ocp = braking_ocp(vehicle, N, Ts, weight_slack_V=cfg.weight_slack_V,
                               weight_slack_alpha=cfg.weight_slack_alpha, weight_torque=cfg.weight_torque,
                               torque_scale_Nm=cfg.torque_scale_Nm, tau_min_Nm=self.tau_min,
                               tyre_model=cfg.tyre_model, tyre_v0_mps=cfg.tyre_speed_floor_mps,
                               saturate_slip=cfg.saturate_slip, load_transfer=cfg.load_transfer,
                               driver_model=self._driver_model)
        self.opts = SolverOptions(integrator=cfg.integrator, substeps=cfg.substeps, qp_solver=cfg.qp_solver,
                                  qp_fallback=cfg.qp_fallback, hessian_reg=cfg.hessian_reg, codegen=cfg.codegen)
        self.solver = RTISolver(self.ocp, self.opts)
        self._alpha = alpha_R_function(vehicle, cfg.tyre_model, cfg.tyre_speed_floor_mps,
                                       self._driver_model).map(N + 1)
        self.N, self.Ts = N, Ts
        self.t_fut = np.arange(N + 1) * Ts
        self._x0 = np.zeros(self.ocp.model.nx)
        self.set_alpha_R_max(math.radians(cfg.alpha_R_max_deg))
        self.reset()

    # ---- runtime parameters ---------------------------------------------------------------
    def set_alpha_R_max(self, alpha_rad: float) -> None:
        """alpha_R,max of (15) [rad], constant over the horizon, may change between calls."""
        if not 0.0 < alpha_rad < 0.6:
            raise ValueError(f"alpha_R_max {alpha_rad} rad: expected 0 to 0.6 rad")
        self.alpha_R_max = float(alpha_rad)
        self.solver.UH[1, :] = self.alpha_R_max
        self.solver.LH[2, :] = -self.alpha_R_max

    def reset(self) -> None:
        self._cold = True
        self._tau_last = None          # last commanded wheel torque while active [Nm]

    # ---- helpers --------------------------------------------------------------------------
    def driver_wheel_torque_Nm(self, motor_torque_Nm: float, brake_pedal_pct: float) -> float:
        """tau_wh,driver [Nm]: motor torque * i_g - pedal brake torque summed over the wheels."""
        p = max(brake_pedal_pct, 0.0) * self.veh.brakes.max_pressure_bar / 100.0
        return motor_torque_Nm * self._ig - p * self._nm_per_bar

    def split(self, tau_wh: float, speed_mps: float) -> tuple[float, float]:
        """(motor torque [Nm], brake pressure [bar]) for a total wheel torque [Nm]."""
        if tau_wh >= 0.0:
            return tau_wh / self._ig, 0.0
        regen = max(tau_wh, -regen_capacity_Nm(self.veh, speed_mps)) if self.cfg.use_regen else 0.0
        return regen / self._ig, min(-(tau_wh - regen) / self._nm_per_bar, self.veh.brakes.max_pressure_bar)

    _SUB = np.linspace(0.0, 1.0, 17)     # sample points per stage for curvature_sampling "interval"

    def _stage_curvature(self, s0, s1, how: str) -> np.ndarray:
        """Curvature per stage from s0[n] to s1[n] [1/m]: "max" signed K of largest |K|, "mean"."""
        s = s0[:, None] + (s1 - s0)[:, None] * self._SUB[None, :]
        k = np.asarray(self.path.curvature_at(s.ravel()), float).reshape(s.shape)
        if how == "mean":
            return k.mean(axis=1)
        return k[np.arange(len(s0)), np.argmax(np.abs(k), axis=1)]

    def _preview(self, S: float, V: float):
        S_fut = S + V * self.t_fut
        if self.path is None:
            K = np.zeros(self.N + 1)
        elif self.cfg.curvature_sampling == "interval":
            # the stretches on both sides of node n: braking into a curve the car is faster than
            # V_n before node n+1 (forward stretch), accelerating out of it faster than V_n after
            # node n-1 (backward stretch); V_n <= V_max over both keeps V(s) <= V_max(s) in between
            K = self._stage_curvature(S_fut - V * self.Ts, S_fut + V * self.Ts, "max")
        else:
            K = self.path.curvature_at(S_fut)
        if self.cfg.mu_source == "map":
            mu = self.friction.mu_at(S_fut)
        else:
            m0 = self.cfg.mu_constant if self.cfg.mu_constant is not None else float(self.friction.mu_at(S)[0])
            mu = np.full(self.N + 1, m0)
        vmax = speed_limit_mps(K, mu, self.cfg.safety_factor, self.v_veh_max, self.cfg.curvature_floor_1pm)
        return S_fut, np.asarray(K, float), np.asarray(mu, float), vmax

    # ---- the tick -------------------------------------------------------------------------
    def step(self, inp: ControlInput) -> ControlOutput:
        t0 = time.perf_counter()
        est, drv = inp.estimate, inp.driver
        tau_m_d, pedal = float(drv.motor_torque_Nm), float(drv.brake_pedal_pct)
        p_driver = max(pedal, 0.0) * self.veh.brakes.max_pressure_bar / 100.0
        if not est.is_valid("speed_mps", "wheel_speed_rad_s") or not (math.isfinite(tau_m_d) and math.isfinite(pedal)):
            self._cold = True
            return ControlOutput(motor_torque_Nm=tau_m_d if math.isfinite(tau_m_d) else 0.0,
                                 brake_pressure_bar=p_driver if math.isfinite(p_driver) else 0.0,
                                 solver_status=SOLVER_NOT_RUN, solve_time_s=time.perf_counter() - t0,
                                 info={"invalid_input": 1.0})
        V, S = float(est.speed_mps), float(est.distance_m)
        tau_d = self.driver_wheel_torque_Nm(tau_m_d, pedal)
        ub = max(tau_d, self.tau_min)
        x0 = self._x0
        x0[0], x0[1] = S, V
        x0[2] = est.sideslip_rad if est.is_valid("sideslip_rad") else 0.0
        x0[3] = est.yaw_rate_rad_s if est.is_valid("yaw_rate_rad_s") else 0.0
        x0[4:8] = est.wheel_speed_rad_s
        if self._driver_model is not None:
            x0[8], x0[9] = 0.0, -x0[2]     # on the line, moving along it (lateral offset not measured)
        S_fut, K, mu, vmax = self._preview(S, V)
        sol = self.solver
        tmin = self.tau_min
        if self.cfg.tau_min_grip_share is not None:
            c = self.veh.chassis
            tmin = max(tmin, -self.cfg.tau_min_grip_share * float(mu[0]) * c.mass_kg * G * self.veh.wheel.radius_m)
        ub = max(tau_d, tmin)
        P = sol.P
        P[0], P[1] = K, mu
        if self.path is not None and (self.cfg.steering_preview_s > 0 or self.cfg.curvature_sampling == "interval"
                                      or self._driver_model is not None):
            # steer curvature along the predicted positions (the last plan's, S_fut (10) when cold),
            # a preview time ahead as the driver model looks; K_car at the car for the heading error
            Sn, Vn = (sol.X[0], sol.X[1]) if not self._cold else (S_fut, np.full(self.N + 1, V))
            tp = self.cfg.steering_preview_s
            if self.cfg.curvature_sampling == "interval":
                S1 = np.append(Sn[1:], Sn[-1] + Vn[-1] * self.Ts)
                V1 = np.append(Vn[1:], Vn[-1])
                P[0] = self._stage_curvature(Sn + Vn * tp, S1 + V1 * tp, "mean")
                if self._driver_model is not None:
                    P[6] = self._stage_curvature(Sn, S1, "mean")
            else:
                P[0] = self.path.curvature_at(Sn + Vn * tp)
                if self._driver_model is not None:
                    P[6] = self.path.curvature_at(Sn)
        elif self._driver_model is not None:
            P[6] = K
        P[2] = est.road_wheel_angle_rad if est.is_valid("road_wheel_angle_rad") else 0.0
        P[3] = 0.0 if self.cfg.steering == "measured" else 1.0
        P[4] = tau_d
        P[5] = regen_capacity_Nm(self.veh, V) if self.cfg.use_regen else 0.0
        sol.UBU[0] = ub
        if self.cfg.tau_max_grip_share is not None:
            # no planned traction torque beyond what the driven axle transmits (stages n >= 1; stage 0
            # keeps the driver's demand): a wound-up driver demand spins the predicted driven wheels,
            # whose flat (saturated) force lets them diverge and the RTI linearisation with them
            cap = self.cfg.tau_max_grip_share * mu[1:self.N] * self._fz_driven_N * self.veh.wheel.radius_m
            sol.UBU[0, 1:] = np.maximum(np.minimum(ub, cap), tmin)
        sol.LBU[0] = tmin
        sol.UH[0] = vmax[:self.N]
        if self._cold:
            # cold (re)start from the last commanded torque, not the driver's (a driver winding up
            # against the braking would put the first linearisation far beyond the grip limit)
            u_start = ub if self._tau_last is None else min(ub, max(self._tau_last, tmin))
            sol.rollout(x0, np.array([u_start, 0.0, 0.0]))
            sol._fail_count = 0
            self._cold = False
        else:
            sol.shift(self.period_s)
            over = float(np.max(sol.U[0] - sol.UBU[0]))
            np.clip(sol.U[0], tmin, sol.UBU[0], out=sol.U[0])
            if over > self.cfg.reroll_threshold_Nm:
                # the driver's demand dropped below the planned torque: re-simulate the states with
                # the clipped inputs, so the RTI does not start from large shooting gaps
                sol.rollout(x0)
        try:
            status = sol.step(x0)
        except RuntimeError:        # casadi's QP interface raises on NaN bounds (diverged linearisation)
            sol._fail_count += 1
            status = SOLVER_FAILED if sol._fail_count == 1 else SOLVER_FALLBACK
            sol.last_info = {"qp_violation": float("nan"), "qp_solver": "exception", "qp_ok": 0.0,
                             "solve_time_s": time.perf_counter() - t0}
        finite = bool(np.all(np.isfinite(sol.X)) and np.all(np.isfinite(sol.U)))
        if status != SOLVER_OK:
            # keep the last valid (shifted) plan for up to failure_hold_ticks failed solves in a row,
            # re-simulated from the measured state so the next RTI starts without shooting gaps
            if finite and sol._fail_count <= self.cfg.failure_hold_ticks:
                status = SOLVER_FAILED
                sol.rollout(x0)
                finite = bool(np.all(np.isfinite(sol.X)))
            else:
                status = SOLVER_FALLBACK
            if not finite:
                self._cold = True
        if status == SOLVER_FALLBACK:
            self._cold = True
            tau_cmd = tau_d
            self._tau_last = None
        else:
            tau_cmd = float(min(max(sol.U[0, 0], tmin), ub))
            self._tau_last = tau_cmd
        if tau_cmd >= tau_d - self.cfg.passthrough_margin_Nm:
            motor, brake = tau_m_d, p_driver
        else:
            motor, brake = self.split(tau_cmd, V)
        X, U = sol.X, sol.U
        pred = {"t_s": inp.t_s + self.t_fut, "S_m": X[0].copy(), "S_fut_m": S_fut, "V_mps": X[1].copy(),
                "V_max_mps": vmax, "curvature_1pm": K, "mu_preview": mu,
                "alpha_R_rad": np.array(self._alpha(X)).ravel(), "beta_rad": X[2].copy(),
                "tau_wh_Nm": U[0].copy(), "eps_V": U[1].copy(), "eps_alphaR": U[2].copy()}
        info = dict(sol.last_info)
        info["qp_solver"] = 0.0 if info.get("qp_solver") == self.cfg.qp_solver else 1.0
        info.update(codegen=1.0 if sol.backend == "codegen" else 0.0, tau_wh_driver_Nm=tau_d, tau_wh_Nm=tau_cmd,
                    V_max_now_mps=float(vmax[0]), V_max_min_mps=float(vmax.min()),
                    alpha_R_max_rad=self.alpha_R_max, eps_V_max=float(U[1].max()), eps_alphaR_max=float(U[2].max()))
        return ControlOutput(motor_torque_Nm=float(motor), brake_pressure_bar=float(brake), solver_status=status,
                             solve_time_s=time.perf_counter() - t0, prediction=pred, info=info)


def make_braking_controller(vehicle: VehicleParams, friction: FrictionMap, path=None, *, period_s: float = 0.01,
                            overrides: dict | None = None, config_path: str | Path | None = None) -> BrakingNMPC:
    """Load configs/controllers/dt_nmpc.yaml (+ overrides, keys of BrakingNMPCConfig) and build."""
    if config_path is None:
        from ..paths import resolve_config
        config_path = resolve_config("dt_nmpc", "controllers")
    cfg = load_braking_config(config_path, **(overrides or {}))
    return BrakingNMPC(cfg, vehicle, friction, path, period_s)


__all__ = ["BrakingNMPCConfig", "BrakingNMPC", "load_braking_config", "make_braking_controller",
           "speed_limit_mps"]
