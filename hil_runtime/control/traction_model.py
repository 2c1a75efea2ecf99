"""Internal (prediction) model and OCP of the traction NMPC (paper section 3.1).

One driven axle (fwd, rwd: the paper's formulation; the rear axle's names end RL, RR) below;
two (awd): ``_two_axle_model`` / ``_two_axle_ocp``.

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
from ..models.loads import AxleLoads
from ..models.tyre import pure_longitudinal_force
from ..nmpc.ocp import OCP, Model
from .slip_reference import SlipReferenceTable

if TYPE_CHECKING:
    from .traction import TractionNMPCConfig


def _config_default(key: str):
    from .traction import TractionNMPCConfig   # here, not at the top: control.traction imports this module
    return TractionNMPCConfig.__dataclass_fields__[key].default


WHEEL_NAMES = ("FL", "FR", "RL", "RR")


def traction_model(veh: VehicleParams, slip_eps_m2ps2: float | None = None, tyre_v0_mps: float | None = None):
    """(Model, sigma expressions (2 or 4,)) of the driven axle(s) of ``veh``: the one-axle model
    (fwd, rwd; the paper's) or the two-axle model (awd). e0 [m^2/s^2] and v0 [m/s] default to
    TractionNMPCConfig's slip_smoothing_m2ps2 and tyre_speed_floor_mps."""
    if slip_eps_m2ps2 is None:
        slip_eps_m2ps2 = _config_default("slip_smoothing_m2ps2")
    if tyre_v0_mps is None:
        tyre_v0_mps = _config_default("tyre_speed_floor_mps")
    if len(veh.drives) == 1:
        return _one_axle_model(veh, veh.drives[0], slip_eps_m2ps2, tyre_v0_mps)
    return _two_axle_model(veh, slip_eps_m2ps2, tyre_v0_mps)


def _side_shaft_torque(drive, tau_m, fx_pair, R: float, Jw: float):
    """Common side-shaft torque [Nm] of an ideal open differential with rigid half-shafts."""
    ig = drive.driveline.gear_ratio
    Jc = drive.motor.inertia_kgm2 * ig ** 2 + drive.driveline.differential_inertia_kgm2
    return (ig * tau_m + Jc / (2.0 * Jw) * R * (fx_pair[0] + fx_pair[1])) / (2.0 + Jc / Jw)


def _aero_coefficient(veh: VehicleParams) -> float:
    return 0.5 * veh.aero.air_density_kg_per_m3 * veh.aero.drag_coefficient * veh.aero.frontal_area_m2


def _one_axle_model(veh: VehicleParams, drive, slip_eps_m2ps2: float, tyre_v0_mps: float):
    """The paper's model of one driven axle (front: the TELL EV; rear: rwd); the other axle's
    wheels roll free (their inertia in m_eq, their rolling resistance on the body)."""
    x = ca.SX.sym("x", 5)
    u = ca.SX.sym("u", 3)
    p = ca.SX.sym("p", 4)
    tau_m, s, w = x[0], x[1:3], x[3:5]
    mu, fz = p[0], p[1:3]
    R, Jw = veh.wheel.radius_m, veh.wheel.inertia_kgm2
    fR = veh.wheel.rolling_resistance_coeff
    m = veh.chassis.mass_kg
    m_eq = m + 2.0 * Jw / R ** 2
    V = 0.5 * ((w[0] * R - s[0]) + (w[1] * R - s[1]))
    kappa = s / ca.sqrt(V ** 2 + tyre_v0_mps ** 2)
    fx = ca.vertcat(*[pure_longitudinal_force(veh.tyre, kappa[j], fz[j], mu) for j in range(2)])
    T = _side_shaft_torque(drive, tau_m, fx, R, Jw)
    wdot = (T - R * fx - R * fR * fz) / Jw
    fz_free = m * G_MPS2 - fz[0] - fz[1]
    Vdot = (fx[0] + fx[1] - fR * fz_free - _aero_coefficient(veh) * V * ca.fabs(V)) / m_eq
    sdot = R * wdot - Vdot
    taudot = (u[0] - tau_m) / drive.motor.time_constant_s
    f = ca.vertcat(taudot, sdot, wdot)
    sigma = s * w * R / ((w * R) ** 2 + slip_eps_m2ps2)
    wl, wr = (WHEEL_NAMES[i] for i in drive.wheels)
    model = Model(x=x, u=u, p=p, f=f, name="traction" if drive.axle == "front" else "traction_rear",
                  x_names=("tau_m", f"s_{wl}", f"s_{wr}", f"omega_{wl}", f"omega_{wr}"),
                  x_units=("Nm", "m/s", "m/s", "rad/s", "rad/s"),
                  u_names=("tau_m_mod", f"eps_{wl}", f"eps_{wr}"), u_units=("Nm", "-", "-"),
                  p_names=("mu", f"Fz_{wl}", f"Fz_{wr}", "tau_m_driver"), p_units=("-", "N", "N", "Nm"))
    return model, sigma


def _two_axle_model(veh: VehicleParams, slip_eps_m2ps2: float, tyre_v0_mps: float):
    """Two driven axles (awd), a motor and an open differential each, all four wheels modelled:
    x = [tau_F, tau_R, s_FL..s_RR, omega_FL..omega_RR], u = [tau_F_mod, tau_R_mod, eps_FL..eps_RR],
    p = [mu_F, mu_R, Fz_FL..Fz_RR, tau_F_driver, tau_R_driver]; m V' = sum F_x - aero."""
    x = ca.SX.sym("x", 10)
    u = ca.SX.sym("u", 6)
    p = ca.SX.sym("p", 8)
    tau, s, w = x[0:2], x[2:6], x[6:10]
    mu, fz = p[0:2], p[2:6]
    R, Jw = veh.wheel.radius_m, veh.wheel.inertia_kgm2
    fR = veh.wheel.rolling_resistance_coeff
    m = veh.chassis.mass_kg
    V = 0.25 * sum(w[j] * R - s[j] for j in range(4))
    kappa = s / ca.sqrt(V ** 2 + tyre_v0_mps ** 2)
    fx = ca.vertcat(*[pure_longitudinal_force(veh.tyre, kappa[j], fz[j], mu[j // 2]) for j in range(4)])
    T = ca.vertcat(*[_side_shaft_torque(d, tau[k], fx[2 * k:2 * k + 2], R, Jw)
                     for k, d in enumerate(veh.drives) for _ in range(2)])
    wdot = (T - R * fx - R * fR * fz) / Jw
    Vdot = (fx[0] + fx[1] + fx[2] + fx[3] - _aero_coefficient(veh) * V * ca.fabs(V)) / m
    sdot = R * wdot - Vdot
    taudot = ca.vertcat(*[(u[k] - tau[k]) / d.motor.time_constant_s for k, d in enumerate(veh.drives)])
    f = ca.vertcat(taudot, sdot, wdot)
    sigma = s * w * R / ((w * R) ** 2 + slip_eps_m2ps2)
    W = WHEEL_NAMES
    model = Model(x=x, u=u, p=p, f=f, name="traction_awd",
                  x_names=("tau_F", "tau_R", *[f"s_{n}" for n in W], *[f"omega_{n}" for n in W]),
                  x_units=("Nm", "Nm", *["m/s"] * 4, *["rad/s"] * 4),
                  u_names=("tau_F_mod", "tau_R_mod", *[f"eps_{n}" for n in W]), u_units=("Nm", "Nm", *["-"] * 4),
                  p_names=("mu_F", "mu_R", *[f"Fz_{n}" for n in W], "tau_F_driver", "tau_R_driver"),
                  p_units=("-", "-", "N", "N", "N", "N", "Nm", "Nm"))
    return model, sigma


def traction_ocp(veh: VehicleParams, table: SlipReferenceTable, cfg: TractionNMPCConfig) -> OCP:
    """The OCP (4)-(7) with horizon, weights and model options of ``cfg``: cost (5),
    0 <= tau_mod <= tau_driver (bounds set per tick), e_j + eps_j >= 0, eps_j >= 0; optionally
    (addition, weight_torque_rate > 0) a motor-torque rate term
    W_rate ((tau_mod - tau_m) / tmax)^2 = W_rate (T_pt dtau_m/dt / tmax)^2 on every stage.
    Two driven axles: see ``_two_axle_ocp``."""
    if len(veh.drives) == 2:
        return _two_axle_ocp(veh, table, cfg)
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


def total_wheel_torque_max_Nm(veh: VehicleParams) -> float:
    """Sum over the driven axles of gear ratio x motor max torque [Nm at the wheels]."""
    return sum(d.driveline.gear_ratio * d.motor.max_torque_Nm for d in veh.drives)


def _two_axle_ocp(veh: VehicleParams, table: SlipReferenceTable, cfg: TractionNMPCConfig) -> OCP:
    """AWD: cost (5) with the torque term on the total wheel torque
    W_tau ((T_driver - i_F tau_F,mod - i_R tau_R,mod) / T_max)^2, so the split between the axles is
    the OCP's decision; a small ``weight_split`` term pulls each motor towards the vehicle's own
    split (tau_k,driver) where the slip constraints leave the split free (a unique optimum);
    i_F tau_F,mod + i_R tau_R,mod <= T_driver (hard, the driver's total), 0 <= tau_k,mod <= tau_k,max,
    and (7) on all four wheels with their axle's mu."""
    model, sigma = traction_model(veh, cfg.slip_smoothing_m2ps2, cfg.tyre_speed_floor_mps)
    x, u, p = model.x, model.u, model.p
    drives = veh.drives
    ig = [d.driveline.gear_ratio for d in drives]
    tmax = [d.motor.max_torque_Nm for d in drives]
    t_total = total_wheel_torque_max_Nm(veh)
    demand = ig[0] * p[6] + ig[1] * p[7]
    delivered = ig[0] * u[0] + ig[1] * u[1]
    sref = ca.vertcat(*[table.casadi_expr(p[j // 2], p[2 + j]) for j in range(4)])
    h = ca.vertcat(sref - sigma + u[2:6], demand - delivered)
    residual = [u[2], u[3], u[4], u[5], (demand - delivered) / t_total,
                (p[6] - u[0]) / tmax[0], (p[7] - u[1]) / tmax[1]]
    weights = [cfg.weight_slack] * 4 + [cfg.weight_torque] + [cfg.weight_split] * 2
    if cfg.weight_torque_rate > 0:
        residual += [(u[0] - x[0]) / tmax[0], (u[1] - x[1]) / tmax[1]]
        weights += [cfg.weight_torque_rate] * 2
    return OCP(model=model, N=cfg.horizon_steps, Ts=cfg.step_s, residual=ca.vertcat(*residual),
               weights=np.array(weights),
               lbu=np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0]), ubu=np.array([tmax[0], tmax[1], 10.0, 10.0, 10.0, 10.0]),
               h=h, lh=np.zeros(5), uh=np.array([30.0, 30.0, 30.0, 30.0, 2.0 * t_total]),
               x_scale=np.array([tmax[0], tmax[1], 1.0, 1.0, 1.0, 1.0, 10.0, 10.0, 10.0, 10.0]),
               u_scale=np.array([tmax[0], tmax[1], 0.05, 0.05, 0.05, 0.05]),
               h_scale=np.array([0.05, 0.05, 0.05, 0.05, t_total]))


def stiffest_rate_table(model, veh: VehicleParams, speeds_mps, fz_N: float) -> np.ndarray:
    """Largest |eigenvalue| [1/s] of the model Jacobian d f / d x at zero slip (where the tyre
    slope, hence the slip-mode stiffness, is largest), mu = 1, load fz_N on every driven wheel,
    for each speed: the rate that bounds an explicit integrator's step (RK4: |h lambda| < 2.78)."""
    jac = ca.Function("jac_x", [model.x, model.u, model.p], [ca.jacobian(model.f, model.x)])
    R = veh.wheel.radius_m
    u = np.zeros(model.nu)
    p = np.array([1.0 if n.startswith("mu") else fz_N if n.startswith("Fz") else 0.0 for n in model.p_names])
    out = []
    for V in speeds_mps:
        x = np.array([V / R if n.startswith("omega") else 0.0 for n in model.x_names])
        A = np.array(jac(x, u, p))
        out.append(float(np.max(np.abs(np.linalg.eigvals(A)))))
    return np.array(out)


class WheelLoads:
    """Quasi-static loads [N] of the wheels ``wheels`` (0-3: FL, FR, RL, RR) at a longitudinal acceleration:
    static share + transfer (``AxleLoads``), each axle clipped to 0.3-1.7 x its static load (the step
    schedule's table range); the static clip bounds taken once, for the control tick."""

    def __init__(self, veh: VehicleParams, wheels=(0, 1, 2, 3)):
        self._axles = AxleLoads(veh)
        statics = [0.5 * a for a in self._axles(0.0)]                       # one wheel per axle [N]
        self._wheels = [(i // 2, 0.3 * statics[i // 2], 1.7 * statics[i // 2]) for i in wheels]   # (axle, lo, hi)

    def __call__(self, ax_mps2: float, lower=max, upper=min) -> list:
        """Loads [N] of the wheels at longitudinal acceleration ``ax_mps2`` [m/s^2] (``lower`` / ``upper``: as
        ``AxleLoads``)."""
        axles = self._axles(ax_mps2, lower, upper)
        return [upper(lower(0.5 * axles[a], lo), hi) for a, lo, hi in self._wheels]


def wheel_loads_N(veh: VehicleParams, ax_mps2: float) -> tuple[float, float, float, float]:
    """``WheelLoads`` of the four wheels [N] (FL, FR, RL, RR)."""
    return tuple(WheelLoads(veh)(ax_mps2))


def wheel_torque_Nm(taus, gear_ratios, lower=max):
    """The total wheel torque [Nm] of the motor torques ``taus`` [Nm] through ``gear_ratios``, each clipped at 0 by
    ``lower`` (max; casadi's fmax for symbols; None: not clipped), summed from 0 as ``sum`` does."""
    total = 0
    for t, ig in zip(taus, gear_ratios):
        total += (t if lower is None else lower(t, 0.0)) * ig
    return total


def smoothed_slip(s, w, R, e0):
    """sigma = s w R / ((w R)^2 + e0) on numpy arrays."""
    wr = w * R
    return s * wr / (wr * wr + e0)


__all__ = ["traction_model", "traction_ocp", "WheelLoads", "wheel_loads_N", "smoothed_slip", "stiffest_rate_table",
           "total_wheel_torque_max_Nm", "wheel_torque_Nm", "WHEEL_NAMES"]
