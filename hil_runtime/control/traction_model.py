"""Internal (prediction) model and OCP of the traction NMPC (paper section 3.1).

State  x = [tau_m, s_FL, s_FR, omega_FL, omega_FR]  (Nm, m/s, m/s, rad/s, rad/s), s = omega R - V
Input  u = [tau_m_mod, eps_FL, eps_FR]              (Nm, -, -)
Param  p = [mu, Fz_FL, Fz_FR, tau_m_driver]         per stage (-, N, N, Nm)

What the model contains (and leaves out, relative to the sim_ecu plant):
- motor: first-order lag tau_m' = (tau_m_mod - tau_m)/tau_pt; NO pure delay (the delay is
  compensated by shifting the friction preview, eq. 11), no torque/power envelope;
- driveline: single-speed gear i_g and an ideal open differential with RIGID half-shafts
  (no compliance); the motor + carrier inertia J_c = J_m i_g^2 + J_diff is reflected to the
  carrier, giving one common side-shaft torque
  T = [i_g tau_m + J_c/(2 J_w) R (F_x,FL + F_x,FR)] / (2 + J_c/J_w);
- wheels: J_w omega_j' = T - R F_x,j - R f_R F_z,j;
- tyres: pure longitudinal Magic Formula of hil_runtime.models.tyre (no combined slip, no
  relaxation length) with mu_scale = mu of the stage (the preview) and the stage's load;
  tyre slip kappa = s / sqrt(V^2 + v0^2) (smooth, never divides by zero);
- vehicle: lumped into the slip-speed equations: V = mean_j(omega_j R - s_j),
  m_eq V' = F_x,FL + F_x,FR - f_R F_z,rear - 1/2 rho c_d A V|V|, m_eq = m + 2 J_w / R^2
  (free-rolling rear wheels), s_j' = R omega_j' - V';
- loads: F_z,Fj quasi-static parameters: static front share + longitudinal transfer
  -m a_x h / (2 L), with a_x measured (or from the driver's torque), held over the horizon;
- constraint (7): e_j = sigma_ref(mu, F_z,j) - sigma_j with the smoothed slip ratio
  sigma_j = s_j omega_j R / ((omega_j R)^2 + e0).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from ..config.vehicle import VehicleParams
from ..models.constants import G_MPS2
from ..models.loads import axle_loads_N
from ..models.tyre import pure_longitudinal_force
from ..nmpc.ocp import OCP, Model
from .slip_reference import SlipReferenceTable

if TYPE_CHECKING:
    from .traction import TractionNMPCConfig


def _config_default(key: str):
    from .traction import TractionNMPCConfig   # here, not at the top: control.traction imports this module
    return TractionNMPCConfig.__dataclass_fields__[key].default


def traction_model(veh: VehicleParams, slip_eps_m2ps2: float | None = None, tyre_v0_mps: float | None = None):
    """(Model, sigma expressions (2,)) for the TELL-like front axle; e0 [m^2/s^2] and v0 [m/s]
    default to TractionNMPCConfig's slip_smoothing_m2ps2 and tyre_speed_floor_mps."""
    if slip_eps_m2ps2 is None:
        slip_eps_m2ps2 = _config_default("slip_smoothing_m2ps2")
    if tyre_v0_mps is None:
        tyre_v0_mps = _config_default("tyre_speed_floor_mps")
    x = ca.SX.sym("x", 5)
    u = ca.SX.sym("u", 3)
    p = ca.SX.sym("p", 4)
    tau_m, s, w = x[0], x[1:3], x[3:5]
    mu, fz, tau_d = p[0], p[1:3], p[3]
    R, Jw = veh.wheel.radius_m, veh.wheel.inertia_kgm2
    ig = veh.driveline.gear_ratio
    Jc = veh.motor.inertia_kgm2 * ig ** 2 + veh.driveline.differential_inertia_kgm2
    fR = veh.wheel.rolling_resistance_coeff
    m = veh.chassis.mass_kg
    m_eq = m + 2.0 * Jw / R ** 2
    V = 0.5 * ((w[0] * R - s[0]) + (w[1] * R - s[1]))
    kappa = s / ca.sqrt(V ** 2 + tyre_v0_mps ** 2)
    fx = ca.vertcat(*[pure_longitudinal_force(veh.tyre, kappa[j], fz[j], mu) for j in range(2)])
    T = (ig * tau_m + Jc / (2.0 * Jw) * R * (fx[0] + fx[1])) / (2.0 + Jc / Jw)
    wdot = (T - R * fx - R * fR * fz) / Jw
    fz_rear = m * G_MPS2 - fz[0] - fz[1]
    aero = 0.5 * veh.aero.air_density_kg_per_m3 * veh.aero.drag_coefficient * veh.aero.frontal_area_m2
    Vdot = (fx[0] + fx[1] - fR * fz_rear - aero * V * ca.fabs(V)) / m_eq
    sdot = R * wdot - Vdot
    taudot = (u[0] - tau_m) / veh.motor.time_constant_s
    f = ca.vertcat(taudot, sdot, wdot)
    sigma = s * w * R / ((w * R) ** 2 + slip_eps_m2ps2)
    model = Model(x=x, u=u, p=p, f=f, name="traction",
                  x_names=("tau_m", "s_FL", "s_FR", "omega_FL", "omega_FR"),
                  x_units=("Nm", "m/s", "m/s", "rad/s", "rad/s"),
                  u_names=("tau_m_mod", "eps_FL", "eps_FR"), u_units=("Nm", "-", "-"),
                  p_names=("mu", "Fz_FL", "Fz_FR", "tau_m_driver"), p_units=("-", "N", "N", "Nm"))
    _ = tau_d
    return model, sigma


def traction_ocp(veh: VehicleParams, table: SlipReferenceTable, cfg: TractionNMPCConfig) -> OCP:
    """The OCP (4)-(7) with horizon, weights and model options of ``cfg``: cost (5),
    0 <= tau_mod <= tau_driver (bounds set per tick), e_j + eps_j >= 0, eps_j >= 0; optionally
    (addition, weight_torque_rate > 0) a motor-torque rate term
    W_rate ((tau_mod - tau_m) / tmax)^2 = W_rate (T_pt dtau_m/dt / tmax)^2 on every stage."""
    weight_slack, weight_torque, weight_torque_rate = cfg.weight_slack, cfg.weight_torque, cfg.weight_torque_rate
    model, sigma = traction_model(veh, cfg.slip_smoothing_m2ps2, cfg.tyre_speed_floor_mps)
    x, u, p = model.x, model.u, model.p
    tmax = veh.motor.max_torque_Nm
    sref = ca.vertcat(table.casadi_expr(p[0], p[1]), table.casadi_expr(p[0], p[2]))
    h = sref - sigma + u[1:3]
    residual = ca.vertcat(u[1], u[2], (p[3] - u[0]) / tmax)
    weights = [weight_slack, weight_slack, weight_torque]
    if weight_torque_rate > 0:   # addition to (5): (tau_mod - tau_m) / tmax = T_pt (dtau_m/dt) / tmax
        residual = ca.vertcat(residual, (u[0] - x[0]) / tmax)
        weights.append(weight_torque_rate)
    return OCP(model=model, N=cfg.horizon_steps, Ts=cfg.step_s, residual=residual,
               weights=np.array(weights),
               # slack and h upper bounds: finite for hpipm (1e8 "infinity" hurts it) but loose, so the
               # QP stays feasible when a cold-start linearisation extrapolates the slip ratio far
               # (see docs/code-notes.md)
               lbu=np.array([0.0, 0.0, 0.0]), ubu=np.array([tmax, 10.0, 10.0]),
               h=h, lh=np.zeros(2), uh=np.full(2, 30.0),
               x_scale=np.array([tmax, 1.0, 1.0, 10.0, 10.0]),
               u_scale=np.array([tmax, 0.05, 0.05]), h_scale=np.array([0.05, 0.05]))


def stiffest_rate_table(model, veh: VehicleParams, speeds_mps, fz_N: float) -> np.ndarray:
    """Largest |eigenvalue| [1/s] of the model Jacobian d f / d x at zero slip (where the tyre
    slope, hence the slip-mode stiffness, is largest), mu = 1, load fz_N on both front wheels,
    for each speed: the rate that bounds an explicit integrator's step (RK4: |h lambda| < 2.78)."""
    jac = ca.Function("jac_x", [model.x, model.u, model.p], [ca.jacobian(model.f, model.x)])
    R = veh.wheel.radius_m
    out = []
    for V in speeds_mps:
        x = [0.0, 0.0, 0.0, V / R, V / R]
        A = np.array(jac(x, [0.0, 0.0, 0.0], [1.0, fz_N, fz_N, 0.0]))
        out.append(float(np.max(np.abs(np.linalg.eigvals(A)))))
    return np.array(out)


def front_loads_N(veh: VehicleParams, ax_mps2: float) -> tuple[float, float]:
    """Quasi-static front wheel loads [N]: static share + longitudinal transfer (clipped)."""
    static = 0.5 * axle_loads_N(veh, 0.0)[0]
    fz = min(max(0.5 * axle_loads_N(veh, ax_mps2)[0], 0.3 * static), 1.7 * static)
    return fz, fz


def smoothed_slip(s, w, R, e0):
    """sigma = s w R / ((w R)^2 + e0) on numpy arrays."""
    wr = w * R
    return s * wr / (wr * wr + e0)


__all__ = ["traction_model", "traction_ocp", "front_loads_N", "smoothed_slip", "stiffest_rate_table"]
