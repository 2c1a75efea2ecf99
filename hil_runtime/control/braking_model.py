"""Internal (prediction) model and OCP of the pre-emptive braking DT-NMPC (paper section 4.1).

State  x = [S, V, beta, psi_dot, omega_FL, omega_FR, omega_RL, omega_RR]   (12)
             (m, m/s, rad, rad/s, rad/s x4)
Input  u = [tau_wh, eps_V, eps_alphaR]                                     (13)  (Nm, m/s, rad)
Param  p = [K, mu, delta_meas, w_path, tau_wh_driver, regen_max]  per stage
             (1/m, -, rad, -, Nm, Nm): K = K_ref,fut,n (17), mu = mu along the horizon,
             w_path in [0, 1] blends the steering source (see below), regen_max >= 0 the
             regenerative wheel-torque capacity of the driven axle, held over the horizon.

Double-track model at the CoG, ISO 8855 axes:
  V' = (Fx cos b + Fy sin b)/m,  b' = (-Fx sin b + Fy cos b)/(m V) - r,  r' = Mz/I_z,  S' = V,
  front wheels steered by delta, body forces from the four tyre forces, aero drag on Fx.
Steering over the horizon: delta = w_path (atan(L K) + K_us V^2 K) + (1 - w_path) delta_meas,
  i.e. the kinematic + understeer steer a path-following driver needs at the predicted speed V
  (K_us from the linear cornering stiffnesses at static load), or the measured angle held.
  With ``driver_model`` (kp_lateral [rad/m], kp_heading [-], schedule_speed [m/s], beta_ff) the prediction
  contains the path-tracking driver of sim_ecu/driver.py (feed-forward + P on the lateral and
  heading errors, gains scaled by (V_s/V)^2 and V_s/V above V_s; no integral, no rate limit):
  two more states x[8] = e (lateral offset from the path, left +, m) and x[9] = e_psi (yaw minus
  path heading, rad), e' = V sin(e_psi + beta), e_psi' = r - K_car V cos(e_psi + beta), and one
  more parameter p[6] = K_car (curvature at the car; p[0] is the feed-forward curvature at the
  driver's preview point), delta = w_path (FF(p[0]) - kp_e e - kp_h e_psi) + (1 - w_path) delta_meas
  (sideslip feed-forward true: kp_h (e_psi + beta_ss), beta_ss = K_car (b - m a V^2/(L C_R)), as the driver).
  Feed-forward alone under-predicts the rear slip angle of a lane change (docs/braking-study.md).
Wheels: J_w w_j' = T_j - R F_x,j - R f_R F_z,j. Driven axle with an ideal open differential and
  rigid half-shafts: the reflected motor + carrier inertia J_c = J_m i_g^2 + J_diff acts on the
  axle's mean speed, so (w_L + w_R)' has inertia 2 J_w + J_c and (w_L - w_R)' has 2 J_w.
Torque split of tau_wh (the controller's actuation split, made differentiable almost everywhere):
  traction max(tau, 0) and regen max(min(tau, 0), -regen_max) on the driven axle (1/2 per wheel),
  the rest min(tau, 0) - regen on the friction brakes with the vehicle's front/rear torque-per-bar
  shares; the friction torque is multiplied by tanh(w R / v_b) (v_b = brake_v0_mps), so a locked
  wheel stays near 0 instead of spinning backwards (regen through the open differential can
  still drive an unloaded wheel backwards, as in the plant).
Tyres: MF 5.2 of hil_runtime.models.tyre WITHOUT the plant's transient slip (relaxation length,
  contact-patch damping) and with quasi-static loads: static + longitudinal transfer from
  a_x = (tau_wh/R - drag - f_R m g - F_y,F sin delta)/m (``load_transfer="forces"``, F_y,F from a
  first tyre pass; "kinematic": a_x ~ tau_wh/(m R)) + lateral transfer from a_y ~ V r (front roll
  share chi), so there is no algebraic loop; "combined" (default, friction-ellipse weighting G_xa, G_yk) or "pure" slip.
  kappa = (w R - v_x,w)/sqrt(v_x,w^2 + v0^2), alpha = -atan(v_y,w / sqrt(v_x,w^2 + v0^2)).
  With ``saturate_slip`` (default) both slips enter the MF through x / (1 + (x/x_peak)^4)^(1/4)
  (x_peak = slip at the force peak, static load, mu = 1): the curves are unchanged in the linear
  range (-1.5 % at half the peak slip) and flat instead of falling beyond the peak. This removes
  the unstable (negative-slope) wheel-slip mode that made RTI linearisations at T_s = 0.2 s
  explode when a predicted wheel locks or spins; the prediction then shows a spinning or
  locking wheel as a sliding one at peak force, which is what the cost and constraints need.
Left out relative to the sim_ecu plant: motor lag and pure delay, brake lag, half-shaft
  compliance, tyre relaxation, filtered load transfer, motor torque/power envelope (the regen
  capacity is a parameter), rolling-resistance smoothing near standstill.
Rear-axle slip angle of the constraint (15): alpha_R = -atan((V sin b - b_r r)/(V cos b)).
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import TYPE_CHECKING

import casadi as ca
import numpy as np

from ..config.vehicle import VehicleParams
from ..models.tyre import combined_forces, longitudinal_coefficients, pure_lateral_force, pure_longitudinal_force
from ..models.tyre import peak_slips
from ..models.constants import G_MPS2
from ..models.handling import rear_sideslip_gradient, understeer_gradient
from ..models.loads import drive_shares, mean_static_wheel_load_N
from ..models.loads import static_wheel_loads_N as static_loads_N   # one front and one rear wheel [N]
from ..nmpc.ocp import OCP, Model

if TYPE_CHECKING:
    from .braking import BrakingNMPCConfig

NX, NU, NP = 8, 3, 6
NX_DRIVER, NP_DRIVER = 10, 7          # with the path-tracking driver model (states e, e_psi; param K_car)
X_NAMES = ("S", "V", "beta", "psi_dot", "omega_FL", "omega_FR", "omega_RL", "omega_RR")
P_NAMES = ("K_ref", "mu", "delta_meas", "w_path", "tau_wh_driver", "regen_max")
H_NAMES = ("V_soft", "alpha_R_upper", "alpha_R_lower")   # V - eps_V, alpha_R - eps_aR, alpha_R + eps_aR


def brake_front_share(veh: VehicleParams) -> float:
    b = veh.brakes
    return b.front_torque_per_bar_Nm / (b.front_torque_per_bar_Nm + b.rear_torque_per_bar_Nm)


def longitudinal_slip_stiffness(tyre, fz):
    """C_x = dF_x/dkappa at kappa = 0 [N] (MF: B C D)."""
    b, c, d, _ = longitudinal_coefficients(tyre, fz, 1.0)
    return b * c * d


def _saturate(x, peak):
    """x / (1 + (x/peak)^4)^(1/4): ~x well below the peak, -> +-peak beyond (smooth, monotone)."""
    q = (x / peak) ** 2
    return x / (1.0 + q * q) ** 0.25


@dataclass(frozen=True)
class _DT:
    """Numeric constants of the double-track prediction model (floats, no casadi nodes)."""
    m: float
    Iz: float
    a: float
    b: float
    h: float
    L: float
    tF: float
    tR: float
    chi: float
    R: float
    Jw: float
    fR: float
    kus: float
    k_pk: float
    a_pk: float
    fzf0: float
    fzr0: float
    c_drag: float          # 1/2 rho c_d A [kg/m]
    phi_f: float           # front share of the friction brake torque
    drives: tuple          # per driven axle: ((left, right) wheel indices, share of the drive torque, J_c [kg m^2])

    @classmethod
    def of(cls, veh: VehicleParams) -> "_DT":
        c, wh, ae = veh.chassis, veh.wheel, veh.aero
        a, b = c.cog_to_front_axle_m, c.cog_to_rear_axle_m
        k_pk, a_pk = peak_slips(veh.tyre, mean_static_wheel_load_N(veh))   # mean static load, mu = 1
        fzf0, fzr0 = static_loads_N(veh)
        return cls(m=c.mass_kg, Iz=c.yaw_inertia_kgm2, a=a, b=b, h=c.cog_height_m, L=a + b,
                   tF=c.track_front_m, tR=c.track_rear_m, chi=c.roll_stiffness_front_share,
                   R=wh.radius_m, Jw=wh.inertia_kgm2, fR=wh.rolling_resistance_coeff,
                   kus=understeer_gradient(veh), k_pk=k_pk, a_pk=a_pk, fzf0=fzf0, fzr0=fzr0,
                   c_drag=0.5 * ae.air_density_kg_per_m3 * ae.drag_coefficient * ae.frontal_area_m2,
                   phi_f=brake_front_share(veh),
                   drives=tuple((d.wheels, share, d.motor.inertia_kgm2 * d.driveline.gear_ratio ** 2
                                 + d.driveline.differential_inertia_kgm2)
                                for d, share in zip(veh.drives, drive_shares(veh))))


def _steer_angle(veh: VehicleParams, k: _DT, x, p, driver_model: tuple | None):
    """delta over the horizon: w_path (path steer [- driver feedback]) + (1 - w_path) delta_meas."""
    V, K, d_meas, w_path = x[1], p[0], p[2], p[3]
    delta_path = ca.atan(k.L * K) + k.kus * V * V * K
    if driver_model is not None:
        kp_e, kp_h, v_s, beta_ff = driver_model
        e_lat, e_psi, K_car = x[8], x[9], p[6]
        sched = ca.fmin(1.0, v_s / ca.fmax(V, 0.1)) if v_s > 0 else 1.0
        e_head = e_psi + K_car * (k.b - rear_sideslip_gradient(veh) * V * V) if beta_ff else e_psi
        delta_path = delta_path - (kp_e * sched * sched * e_lat + kp_h * sched * e_head)
    return w_path * delta_path + (1 - w_path) * d_meas


def _torque_split(k: _DT, tau, regen_max):
    """(wheel torques T before the brake sign, friction-brake parts Tb) of the four wheels."""
    t_drive = ca.fmax(tau, 0) + ca.fmax(ca.fmin(tau, 0), -regen_max)
    t_fric = ca.fmin(tau, 0) - ca.fmax(ca.fmin(tau, 0), -regen_max)
    phi_f = k.phi_f
    T = [0.5 * phi_f * t_fric] * 2 + [0.5 * (1 - phi_f) * t_fric] * 2
    Tb = list(T)
    for wheels, share, _ in k.drives:     # one axle: share 1 (the whole drive torque)
        for j in wheels:
            T[j] = T[j] + 0.5 * t_drive if share == 1.0 else T[j] + (0.5 * share) * t_drive
    return T, Tb


def _wheel_slips(k: _DT, x, delta, tyre_v0_mps: float, saturate_slip: bool):
    """(v_x, v_y at the CoG, cos delta, sin delta, [(kappa, alpha)] per wheel)."""
    V, beta, r, w = x[1], x[2], x[3], x[4:8]
    vx, vy = V * ca.cos(beta), V * ca.sin(beta)
    pos = [(k.a, k.tF / 2), (k.a, -k.tF / 2), (-k.b, k.tR / 2), (-k.b, -k.tR / 2)]
    cd, sd = ca.cos(delta), ca.sin(delta)
    slips = []
    for j, (px, py) in enumerate(pos):
        vxc, vyc = vx - r * py, vy + r * px
        if j < 2:
            vxw, vyw = vxc * cd + vyc * sd, -vxc * sd + vyc * cd
        else:
            vxw, vyw = vxc, vyc
        den = ca.sqrt(vxw * vxw + tyre_v0_mps ** 2)
        kappa = (w[j] * k.R - vxw) / den
        alpha = -ca.atan(vyw / den)
        if saturate_slip:
            kappa, alpha = _saturate(kappa, k.k_pk), _saturate(alpha, k.a_pk)
        slips.append((kappa, alpha))
    return vx, vy, cd, sd, slips


def _tyre_forces(tyre, tyre_model: str, slips, fz, mu, rot):
    """(body-frame Fx, Fy per wheel, wheel-frame Fx, Fy per wheel) at the loads fz; rot = (cos, sin) delta."""
    cd, sd = rot
    fxb, fyb, fxw, fyw = [], [], [], []
    for j, (kappa, alpha) in enumerate(slips):
        if tyre_model == "combined":
            fx, fy = combined_forces(tyre, kappa, alpha, fz[j], mu)
        else:
            fx = pure_longitudinal_force(tyre, kappa, fz[j], mu)
            fy = pure_lateral_force(tyre, alpha, fz[j], mu)
        fxw.append(fx)
        fyw.append(fy)
        if j < 2:
            fxb.append(fx * cd - fy * sd)
            fyb.append(fx * sd + fy * cd)
        else:
            fxb.append(fx)
            fyb.append(fy)
    return fxb, fyb, fxw, fyw


def _transfer_loads(k: _DT, ax, ay) -> list:
    """Static + longitudinal (a_x) + lateral (a_y, front roll share chi) wheel loads, floored."""
    m, h, L, tF, tR, chi, fzf0, fzr0 = k.m, k.h, k.L, k.tF, k.tR, k.chi, k.fzf0, k.fzr0
    dlon = m * ax * h / (2 * L)
    dyf, dyr = m * ay * h / tF * chi, m * ay * h / tR * (1 - chi)
    fz = [fzf0 - dlon - dyf, fzf0 - dlon + dyf, fzr0 + dlon - dyr, fzr0 + dlon + dyr]
    return [ca.fmax(f, 0.05 * fzf0) for f in fz]


def _quasi_static_loads(k: _DT, x, tau, drag, sd, tyres, load_transfer: str) -> list:
    """Wheel loads of the prediction ("kinematic" or "forces", see the module docstring)."""
    V, r, m, R = x[1], x[3], k.m, k.R
    if load_transfer == "kinematic":
        # quasi-static loads from a_x ~ tau_wh/(m R), a_y ~ V r
        return _transfer_loads(k, tau / (m * R), V * r)
    # "forces": longitudinal transfer from the body-x acceleration the plant uses (sum F_x / m),
    # made of the non-stiff parts: tau/(m R), aero drag, rolling resistance and the cornering drag
    # -F_y,F sin(delta) of a first tyre pass at the kinematic loads (one fixed-point iteration, no
    # algebraic loop; the wheels' F_x itself follows the stiff wheel slips); a_y stays V r.
    # Why and by how much: docs/braking-study.md (load transfer).
    fyw0 = tyres(_transfer_loads(k, tau / (m * R), V * r))[3]
    ax0 = (tau / R - drag - k.fR * m * G_MPS2 - (fyw0[0] + fyw0[1]) * sd) / m
    return _transfer_loads(k, ax0, V * r)


def _body_rates(k: _DT, x, fxb, fyb, drag):
    """(V', beta', r') from the body-frame tyre forces and the aero drag."""
    V, beta, r = x[1], x[2], x[3]
    a, b, tF, tR, m = k.a, k.b, k.tF, k.tR, k.m
    Fx = sum(fxb) - drag
    Fy = sum(fyb)
    Mz = a * (fyb[0] + fyb[1]) - b * (fyb[2] + fyb[3]) + tF / 2 * (fxb[1] - fxb[0]) + tR / 2 * (fxb[3] - fxb[2])
    Vdot = (Fx * ca.cos(beta) + Fy * ca.sin(beta)) / m
    bdot = (-Fx * ca.sin(beta) + Fy * ca.cos(beta)) / (m * ca.fmax(V, 1.0)) - r
    rdot = Mz / k.Iz
    return Vdot, bdot, rdot


def _wheel_rest_torques(k: _DT, w, T, Tb, fxw, fz, brake_v0_mps: float) -> list:
    """T_j - R F_x,j - R f_R F_z,j with the friction torque opposing rotation."""
    R = k.R
    # friction brake torque opposes rotation (smooth sign: a locked wheel stays near 0, never reverses)
    T = [T[j] + Tb[j] * (ca.tanh(w[j] * R / brake_v0_mps) - 1.0) for j in range(4)]
    return [T[j] - R * fxw[j] - R * k.fR * fz[j] for j in range(4)]


def _wheel_rates(veh: VehicleParams, k: _DT, V, Vdot, rest, slip_lag_floor_s: float) -> list:
    """omega_j' of the four wheels (open differential on the driven axle, optional slip-lag floor)."""
    R, Jw = k.R, k.Jw
    # slip-lag floor: inertia J + J_extra, J_extra = tau_floor R^2 C_x / V, acting on the wheel's
    # acceleration RELATIVE to rolling with the car (V'/R): the quasi-static slip (w' = V'/R
    # <=> J w' = T - R F_x - ...) is unchanged, the slip time constant J V/(R^2 C_x) becomes
    # J V/(R^2 C_x) + tau_floor (0: the plain wheel equation).
    cxf, cxr = (float(longitudinal_slip_stiffness(veh.tyre, f)) for f in (k.fzf0, k.fzr0))
    vreg = ca.sqrt(V * V + 1.0)
    jx = [slip_lag_floor_s * R * R * c_ / vreg for c_ in (cxf, cxf, cxr, cxr)]
    roll = Vdot / R
    wdot = [roll + (rest[j] - Jw * roll) / (Jw + jx[j]) for j in range(4)]
    for (i, n), _, Jc in k.drives:
        jm = 2 * Jw + Jc                              # mean-speed mode of a driven axle (open diff)
        ssum = roll + (rest[i] + rest[n] - jm * roll) / (jm + jx[i] + jx[n])
        sdif = (rest[i] - rest[n]) / (2 * Jw + jx[i] + jx[n])
        wdot[i], wdot[n] = ssum + sdif, ssum - sdif
    return wdot


def _driver_rows(x, p):
    """(e', e_psi') of the path-tracking driver model's states."""
    V, beta, r, e_psi, K_car = x[1], x[2], x[3], x[9], p[6]
    course = e_psi + beta
    return V * ca.sin(course), r - K_car * V * ca.cos(course)


def _model_names(with_driver: bool) -> dict:
    """Names and units of x, u, p of the braking model."""
    x_names, x_units = X_NAMES, ("m", "m/s", "rad", "rad/s") + ("rad/s",) * 4
    p_names, p_units = P_NAMES, ("1/m", "-", "rad", "-", "Nm", "Nm")
    if with_driver:
        x_names, x_units = x_names + ("e_lat", "e_psi"), x_units + ("m", "rad")
        p_names, p_units = p_names + ("K_car",), p_units + ("1/m",)
    return dict(x_names=x_names, x_units=x_units, u_names=("tau_wh", "eps_V", "eps_alphaR"),
                u_units=("Nm", "m/s", "rad"), p_names=p_names, p_units=p_units)


def braking_model(veh: VehicleParams, tyre_model: str = "combined", tyre_v0_mps: float = 1.0,
                  brake_v0_mps: float = 0.5, saturate_slip: bool = True, slip_lag_floor_s: float = 0.0,
                  load_transfer: str = "forces", driver_model: tuple | None = None):
    """(Model, alpha_R expression) of the double-track prediction model; ``driver_model``:
    (kp_lateral [rad/m], kp_heading [-], schedule_speed [m/s], sideslip feed-forward [bool]) adds the
    path-tracking driver."""
    nx, n_p = (NX_DRIVER, NP_DRIVER) if driver_model is not None else (NX, NP)
    x, u, p = ca.SX.sym("x", nx), ca.SX.sym("u", NU), ca.SX.sym("p", n_p)
    V, r, w = x[1], x[3], x[4:8]
    tau, mu, regen_max = u[0], p[1], p[5]
    k = _DT.of(veh)
    delta = _steer_angle(veh, k, x, p, driver_model)
    T, Tb = _torque_split(k, tau, regen_max)
    vx, vy, cd, sd, slips = _wheel_slips(k, x, delta, tyre_v0_mps, saturate_slip)
    tyres = partial(_tyre_forces, veh.tyre, tyre_model, slips, mu=mu, rot=(cd, sd))
    drag = k.c_drag * V * V
    fz = _quasi_static_loads(k, x, tau, drag, sd, tyres, load_transfer)
    fxb, fyb, fxw, _ = tyres(fz)
    Vdot, bdot, rdot = _body_rates(k, x, fxb, fyb, drag)
    rest = _wheel_rest_torques(k, w, T, Tb, fxw, fz, brake_v0_mps)
    wdot = _wheel_rates(veh, k, V, Vdot, rest, slip_lag_floor_s)
    f = ca.vertcat(V, Vdot, bdot, rdot, *wdot)
    if driver_model is not None:
        f = ca.vertcat(f, *_driver_rows(x, p))
    alpha_R = -ca.atan((vy - k.b * r) / ca.sqrt(vx * vx + tyre_v0_mps ** 2))
    model = Model(x=x, u=u, p=p, f=f, name=f"dt_{veh.name}_{tyre_model}" + ("_drv" if driver_model is not None else ""),
                  **_model_names(driver_model is not None))
    return model, alpha_R


def braking_ocp(veh: VehicleParams, cfg: BrakingNMPCConfig, tau_min_Nm: float,
                driver_model: tuple | None = None) -> OCP:
    """OCP (4), (14), (15) with horizon, weights and model options of ``cfg`` and the wheel-torque
    lower bound ``tau_min_Nm`` [Nm]. Cost 1/2 sum W_epsV eps_V^2 + W_epsA eps_aR^2 + W_tau ((tau_d - tau)/scale)^2.
    h = [V - eps_V, alpha_R - eps_aR, alpha_R + eps_aR] with per-stage bounds set each tick:
    h_0 <= V_max,fut,n;  h_1 <= alpha_R,max;  h_2 >= -alpha_R,max  (|alpha_R| - eps <= max)."""
    model, alpha_R = braking_model(veh, cfg.tyre_model, cfg.tyre_speed_floor_mps, saturate_slip=cfg.saturate_slip,
                                   load_transfer=cfg.load_transfer, driver_model=driver_model)
    x, u, p = model.x, model.u, model.p
    torque_scale_Nm = cfg.torque_scale_Nm
    residual = ca.vertcat(u[1], u[2], (p[4] - u[0]) / torque_scale_Nm)
    h = ca.vertcat(x[1] - u[1], alpha_R - u[2], alpha_R + u[2])
    big = 100.0   # finite "infinity" (hpipm dislikes 1e8)
    v_veh = veh.max_speed_mps
    w0 = v_veh / veh.wheel.radius_m
    return OCP(model=model, N=cfg.horizon_steps, Ts=cfg.step_s, residual=residual,
               weights=np.array([cfg.weight_slack_V, cfg.weight_slack_alpha, cfg.weight_torque], float),
               lbu=np.array([tau_min_Nm, 0.0, 0.0]), ubu=np.array([0.0, big, 10.0]),
               h=h, lh=np.array([-big, -big, -0.1]), uh=np.array([v_veh, 0.1, big]), h_names=H_NAMES,
               x_scale=np.array([10.0, 5.0, 0.05, 0.3] + [0.2 * w0] * 4
                                + ([0.2, 0.05] if driver_model is not None else [])),
               u_scale=np.array([torque_scale_Nm, 0.5, 0.02]), h_scale=np.array([1.0, 0.02, 0.02]))


def alpha_R_function(veh: VehicleParams, tyre_model: str = "combined", tyre_v0_mps: float = 1.0,
                     driver_model: tuple | None = None) -> ca.Function:
    """alpha_R(x) [rad] as a casadi Function (for the prediction output)."""
    model, alpha_R = braking_model(veh, tyre_model, tyre_v0_mps, driver_model=driver_model)
    return ca.Function("alpha_R", [model.x], [alpha_R])


def regen_capacity_Nm(veh: VehicleParams, speed_mps: float) -> float:
    """Regenerative wheel torque available [Nm, >= 0] at vehicle speed: i_g min(|T_min|, P_max/w_m),
    summed over the motors."""
    total = 0.0
    for d in veh.drives:
        ig = d.driveline.gear_ratio
        w_m = max(abs(speed_mps), 0.1) / veh.wheel.radius_m * ig
        total += ig * min(abs(d.motor.min_torque_Nm), d.motor.max_power_W / w_m)
    return total


def max_friction_brake_torque_Nm(veh: VehicleParams, pressure_bar: float | None = None) -> float:
    b = veh.brakes
    p = b.max_pressure_bar if pressure_bar is None else pressure_bar
    return 2.0 * (b.front_torque_per_bar_Nm + b.rear_torque_per_bar_Nm) * p


__all__ = ["braking_model", "braking_ocp", "alpha_R_function", "understeer_gradient", "static_loads_N",
           "regen_capacity_Nm", "rear_sideslip_gradient", "max_friction_brake_torque_Nm",
           "brake_front_share", "NX", "NU", "NP", "NX_DRIVER", "NP_DRIVER",
           "X_NAMES", "P_NAMES", "H_NAMES"]
