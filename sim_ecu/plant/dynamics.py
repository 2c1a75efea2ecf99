"""Continuous-time double-track vehicle model as casadi SX, and its fixed-step integrator.

Pure functions of :class:`VehicleParams`; :mod:`sim_ecu.plant.vehicle_plant` wraps them.

State x (NX = 26), SI units, wheel order FL, FR, RL, RR, ISO 8855 axes:
    0-2   X, Y [m], psi [rad]           global position and yaw
    3-5   vx, vy [m/s], r [rad/s]       body-frame CoG velocity and yaw rate
    6-9   omega_w [rad/s]               wheel speeds
    10-13 kappa' [-]                    relaxed longitudinal slip (transient tyre)
    14-17 tan(alpha') [-]               relaxed lateral slip (transient tyre)
    18    tau_lag [Nm]                  motor torque, first-order lag state (before the envelope)
    19    omega_c [rad/s]               differential carrier speed (motor speed = i_g omega_c)
    20-21 phi_L, phi_R [rad]            half-shaft twists, driven axle
    22    p_brake [bar]                 actual brake pressure (first-order lag)
    23-24 ax_f, ay_f [m/s^2]            filtered body accelerations for the quasi-static load transfer
    25    s [m]                         path length travelled
Input u (NU = 7), held over one step:
    0 tau_req [Nm] (already delayed), 1 p_req [bar], 2 delta [rad] (both front wheels), 3-6 mu[4]
That is the layout of a vehicle with one driven axle (fwd: 18-21 the front drive, rwd: the rear). A dual-motor
awd vehicle (``VehicleParams.drives``: front, then rear) appends its rear drive (NX_AWD = 30, NU_AWD = 8):
    26 tau_lag_rear [Nm], 27 omega_c_rear [rad/s], 28-29 phi_RL, phi_RR [rad];  u[7] tau_req_rear [Nm] (delayed)
(``nx(p)``, ``nu(p)``, ``output_names(p)``; 18-21 and u[0] are then the front drive's).

Model (see reference/vehicle-models.md, section 2):
* Body: m (vx' - r vy) = sum Fx_body - F_aero, m (vy' + r vx) = sum Fy_body, Iz r' = sum Mz.
* Loads: static + longitudinal (m ax h / L) + lateral (m ay h / t, front share k_roll) from
  accelerations filtered with ``load_transfer_time_constant_s`` (breaks the algebraic loop,
  stands in for pitch/roll dynamics).
* Tyres: MF 5.2 combined slip (``hil_runtime.models.tyre.combined_forces``), mu_scale per wheel.
  Transient slip: sigma kappa'' = V_s - (|v_x| + v_decay) kappa' (same for lateral with -v_y),
  which is finite at standstill. The slip fed to the Magic Formula is kappa' + tau_d w(v) kappa''
  (a contact-patch damping term with tau_d = 1/omega_n of the wheel/tyre mode, faded out with
  speed) so the low-speed tyre/wheel oscillation has damping ratio ~0.5; it is zero in steady state.
* Powertrain, per driven axle: envelope |tau| <= min(T_max, P_max/omega_m), drive torque ramps to 0 over
  the last 2 % below max_speed_rpm; tau_lag' = (clip(tau_req) - tau_lag)/T_m; actual = clip(tau_lag).
  Single-speed gear i_g, open differential with J_c = J_m i_g^2 + J_diff at the carrier, compliant
  half-shafts with massless side gears (equal side torques), vehicle-models.md 2.4.
* Brakes: p' = (clip(p_req, 0, p_max) - p)/T_b, torque per bar per wheel front/rear, opposing
  rotation. Inside one step the sign is frozen at the step start (exact for a constant sign);
  a wheel that crosses zero under brake torque is set to exactly 0 (it stopped inside the step).
  A wheel at exactly 0 with brake torque is held (its speed derivative is 0 in all RK4 stages) and
  only breaks away if the other torques at the step start exceed the brake torque (impulse clamp).
  So brakes never spin a wheel backwards, and a held wheel stays at 0 without creep.
* Sliding limit of the relaxed slips: after each step |kappa'| <= max(kappa_peak, |kappa_ss|)
  (and the same for tan alpha'), kappa_ss = V_s/(|v_x| + v_decay): the carcass deflection cannot
  exceed the one at the force peak, so a car that stops on locked wheels springs back by
  centimetres instead of being pushed by a stored full-sliding "slip".
* Rolling resistance: R f_R Fz tanh(omega R / v_roll) at each wheel; aero 0.5 rho cd A vx|vx|.
Integration: classical RK4 at fixed dt, then the brake clamp and the sliding limit.
Forward driving is the design case (reverse works through |v_x| but is not tested).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca

from hil_runtime.config.vehicle import AxleDrive, Motor, VehicleParams
from hil_runtime.models.constants import G_MPS2
from hil_runtime.models.loads import mean_static_wheel_load_N
from hil_runtime.models.tyre import combined_forces, peak_slips

NX = 26
NU = 7
IX, IY, IPSI, IVX, IVY, IR = range(6)
IW = 6      # 4 wheel speeds
IK = 10     # 4 relaxed kappa
IA = 14     # 4 relaxed tan(alpha)
ITAU, IWC, IPHL, IPHR, IP, IAXF, IAYF, IS = range(18, 26)
NX_AWD, NU_AWD = 30, 8                   # awd: the rear drive's states appended, its request u[7]
ITAU_R, IWC_R, IPHL_R, IPHR_R = range(26, 30)
IU_TAU_R = 7
# per drive (front first): its state indices (tau_lag, omega_c, phi_L, phi_R) and its request's input index
DRIVE_STATES = ((ITAU, IWC, IPHL, IPHR), (ITAU_R, IWC_R, IPHL_R, IPHR_R))
DRIVE_INPUT = (0, IU_TAU_R)

# names of the rows of the output function (see output_function)
OUTPUT_NAMES = (
    ["fz_FL", "fz_FR", "fz_RL", "fz_RR", "ax", "ay"]
    + [f"fx_{w}" for w in ("FL", "FR", "RL", "RR")]
    + [f"fy_{w}" for w in ("FL", "FR", "RL", "RR")]
    + [f"kappa_in_{w}" for w in ("FL", "FR", "RL", "RR")]
    + [f"alpha_in_{w}" for w in ("FL", "FR", "RL", "RR")]
    + ["tau_motor", "T_hs_L", "T_hs_R", "tau_cmd"]
)
OUTPUT_NAMES_REAR = ("tau_motor_rear", "T_hs_RL", "T_hs_RR", "tau_cmd_rear")   # awd: appended


def nx(p: VehicleParams) -> int:
    """Length of the state vector of ``p``'s plant: NX, or NX_AWD for two driven axles."""
    return NX_AWD if len(p.drives) == 2 else NX


def nu(p: VehicleParams) -> int:
    """Length of the input vector: NU, or NU_AWD (the rear motor's request) for two driven axles."""
    return NU_AWD if len(p.drives) == 2 else NU


def output_names(p: VehicleParams) -> tuple:
    """The rows of ``output_function(p)``: OUTPUT_NAMES, plus OUTPUT_NAMES_REAR for two driven axles."""
    return tuple(OUTPUT_NAMES) + (OUTPUT_NAMES_REAR if len(p.drives) == 2 else ())


@dataclass(frozen=True)
class Numerics:
    """Regularisation constants of the plant (numerical choices, not vehicle data)."""
    v_decay_mps: float = 0.1                 # floor of the relaxation decay speed
    v_roll_mps: float = 0.05                 # tanh width of rolling resistance [m/s at the rim]
    load_transfer_time_constant_s: float = 0.03
    min_wheel_load_N: float = 50.0
    motor_speed_ramp_fraction: float = 0.02  # drive torque -> 0 over this fraction below max speed
    long_damping_fade_speed_mps: float = 10.0
    lat_damping_fade_speed_mps: float = 2.0


def wheel_positions(p: VehicleParams):
    """Body-frame (x, y) [m] of the wheel centres, FL, FR, RL, RR."""
    c = p.chassis
    a, b = c.cog_to_front_axle_m, c.cog_to_rear_axle_m
    tf, tr = c.track_front_m / 2.0, c.track_rear_m / 2.0
    return ((a, tf), (a, -tf), (-b, tr), (-b, -tr))


def carrier_inertia(p: VehicleParams, drive: AxleDrive | None = None) -> float:
    """J_c = J_m i_g^2 + J_diff [kg m^2] at the differential carrier of ``drive`` (default: the first)."""
    m, dl = (p.motor, p.driveline) if drive is None else (drive.motor, drive.driveline)
    return m.inertia_kgm2 * dl.gear_ratio ** 2 + dl.differential_inertia_kgm2


def _tyre_damping_times(p: VehicleParams):
    """tau_d [s] for the longitudinal (wheel/tyre) and lateral (body/tyre) low-speed modes."""
    t, c, w = p.tyre, p.chassis, p.wheel
    fz = mean_static_wheel_load_N(p)
    dfz = (fz - t.nominal_load_N) / t.nominal_load_N
    c_kappa = fz * (t.pkx1 + t.pkx2 * dfz) * math.exp(t.pkx3 * dfz)
    c_alpha = abs(t.pky1) * t.nominal_load_N * math.sin(2.0 * math.atan(fz / (t.pky2 * t.nominal_load_N)))
    sigma = t.relaxation_length_m
    wn_x = math.sqrt(w.radius_m ** 2 * c_kappa / (w.inertia_kgm2 * sigma))
    wn_y = math.sqrt(4.0 * c_alpha / (sigma * c.mass_kg))
    return 1.0 / wn_x, 1.0 / wn_y


def motor_envelope(m: Motor, omega_m, ramp_fraction: float):
    """(lower, upper) torque limits [Nm] of motor ``m`` at its speed ``omega_m`` [rad/s] (floats or SX)."""
    w_max = m.max_speed_rpm * math.pi / 30.0
    w_abs = ca.fabs(omega_m)
    p_lim = m.max_power_W / ca.fmax(w_abs, 1e-3)
    ramp = ca.fmin(ca.fmax((w_max - omega_m) / (ramp_fraction * w_max), 0.0), 1.0)
    upper = ca.fmin(m.max_torque_Nm, p_lim) * ramp
    lower = ca.fmax(m.min_torque_Nm, -p_lim)
    return lower, upper


@dataclass(frozen=True)
class _Inputs:
    """The state and input entries ``_parts`` uses (SX), unpacked once."""
    psi: object
    vx: object
    vy: object
    r: object
    om: list
    kap: list
    tal: list
    drives: list                 # per driven axle: (tau_lag, omega_c, phi_L, phi_R, tau_req)
    pb: object
    axf: object
    ayf: object
    p_req: object
    delta: object
    mu: list


def _unpack(p: VehicleParams, x, u) -> _Inputs:
    psi, vx, vy, r = x[IPSI], x[IVX], x[IVY], x[IR]
    om = [x[IW + i] for i in range(4)]
    kap = [x[IK + i] for i in range(4)]
    tal = [x[IA + i] for i in range(4)]
    drives = [(*(x[i] for i in DRIVE_STATES[j]), u[DRIVE_INPUT[j]]) for j in range(len(p.drives))]
    pb, axf, ayf = (x[i] for i in (IP, IAXF, IAYF))
    p_req, delta = u[1], u[2]
    mu = [u[3 + i] for i in range(4)]
    return _Inputs(psi, vx, vy, r, om, kap, tal, drives, pb, axf, ayf, p_req, delta, mu)


def _wheel_loads(p: VehicleParams, s: _Inputs, num: Numerics) -> list:
    """Quasi-static wheel loads [N] from the filtered accelerations, floored at ``min_wheel_load_N``."""
    c = p.chassis
    m, L, h = c.mass_kg, c.wheelbase_m, c.cog_height_m
    fzf = m * G_MPS2 * c.cog_to_rear_axle_m / L - m * s.axf * h / L
    fzr = m * G_MPS2 * c.cog_to_front_axle_m / L + m * s.axf * h / L
    dff = m * s.ayf * h * c.roll_stiffness_front_share / c.track_front_m
    dfr = m * s.ayf * h * (1.0 - c.roll_stiffness_front_share) / c.track_rear_m
    return [ca.fmax(v, num.min_wheel_load_N) for v in (fzf / 2 - dff, fzf / 2 + dff, fzr / 2 - dfr, fzr / 2 + dfr)]


@dataclass
class _Tyres:
    """Per-wheel tyre quantities (lists of 4): forces in the body (fxb, fyb) and wheel (fxw, fyw) frames,
    the slips fed to the Magic Formula, the relaxed-slip derivatives; ``speed2`` = vx^2 + vy^2."""
    fxb: list
    fyb: list
    fxw: list
    fyw: list
    kin: list
    ain: list
    dkap: list
    dtal: list
    speed2: object


def _tyre_forces(p: VehicleParams, s: _Inputs, fz: list, num: Numerics) -> _Tyres:
    """Wheel-centre velocities in the wheel frames, transient slips and the MF combined forces."""
    ty, R = p.tyre, p.wheel.radius_m
    vx, vy, r = s.vx, s.vy, s.r
    pos = wheel_positions(p)
    cd, sd = ca.cos(s.delta), ca.sin(s.delta)
    tau_dx, tau_dy = _tyre_damping_times(p)
    sigma = ty.relaxation_length_m
    speed2 = vx * vx + vy * vy
    wx = num.long_damping_fade_speed_mps ** 2 / (num.long_damping_fade_speed_mps ** 2 + speed2)
    wy = num.lat_damping_fade_speed_mps ** 2 / (num.lat_damping_fade_speed_mps ** 2 + speed2)
    t = _Tyres([], [], [], [], [], [], [], [], speed2)
    for i in range(4):
        xi, yi = pos[i]
        vxi, vyi = vx - r * yi, vy + r * xi
        if i < 2:
            vxw, vyw = cd * vxi + sd * vyi, -sd * vxi + cd * vyi
        else:
            vxw, vyw = vxi, vyi
        vdec = ca.fabs(vxw) + num.v_decay_mps
        dk = (s.om[i] * R - vxw - vdec * s.kap[i]) / sigma
        da = (-vyw - vdec * s.tal[i]) / sigma
        k_in = s.kap[i] + tau_dx * wx * dk
        a_in = ca.atan(s.tal[i] + tau_dy * wy * da)
        fx, fy = combined_forces(ty, k_in, a_in, fz[i], s.mu[i])
        if i < 2:
            t.fxb.append(cd * fx - sd * fy)
            t.fyb.append(sd * fx + cd * fy)
        else:
            t.fxb.append(fx)
            t.fyb.append(fy)
        t.fxw.append(fx)
        t.fyw.append(fy)
        t.kin.append(k_in)
        t.ain.append(a_in)
        t.dkap.append(dk)
        t.dtal.append(da)
    return t


@dataclass(frozen=True)
class _Powertrain:
    """Motor torques (commanded and actual, clipped to the envelope), the lag's derivative, the driven
    wheels (iL, iR), side-gear speeds, half-shaft torques and the carrier's acceleration."""
    tau_cmd: object
    tau_act: object
    dtau: object
    iL: int
    iR: int
    om_sL: object
    om_sR: object
    t_hsL: object
    t_hsR: object
    dom_c: object


def _powertrain(p: VehicleParams, s: _Inputs, num: Numerics) -> list[_Powertrain]:
    """Per driven axle (front first): motor, open differential, compliant half-shafts (massless side gears)."""
    return [_axle_powertrain(p, d, s.drives[j], s.om, num) for j, d in enumerate(p.drives)]


def _axle_powertrain(p: VehicleParams, drive: AxleDrive, xs: tuple, om: list, num: Numerics) -> _Powertrain:
    """One axle's drive; ``xs`` = (tau_lag, omega_c, phi_L, phi_R, tau_req) of it."""
    tau_lag, om_c, phl, phr, tau_req = xs
    mo, dl = drive.motor, drive.driveline
    om_m = dl.gear_ratio * om_c
    lo, hi = motor_envelope(mo, om_m, num.motor_speed_ramp_fraction)
    tau_cmd = ca.fmin(ca.fmax(tau_req, lo), hi)
    tau_act = ca.fmin(ca.fmax(tau_lag, lo), hi)
    dtau = (tau_cmd - tau_lag) / mo.time_constant_s
    iL, iR = drive.wheels
    k_hs, c_hs = dl.halfshaft_stiffness_Nm_per_rad, dl.halfshaft_damping_Nms_per_rad
    d_s = (k_hs * (phr - phl) + c_hs * (om[iL] - om[iR])) / c_hs
    om_sL, om_sR = om_c + d_s / 2, om_c - d_s / 2
    t_hsL = k_hs * phl + c_hs * (om_sL - om[iL])
    t_hsR = k_hs * phr + c_hs * (om_sR - om[iR])
    dom_c = (dl.gear_ratio * tau_act - t_hsL - t_hsR) / carrier_inertia(p, drive)
    return _Powertrain(tau_cmd, tau_act, dtau, iL, iR, om_sL, om_sR, t_hsL, t_hsR, dom_c)


def _wheel_dynamics(p: VehicleParams, s: _Inputs, fz: list, fxw: list, pts: list, brake: tuple,
                    num: Numerics):
    """(wheel speed derivatives, non-brake wheel torques); ``brake`` = (sgn, frz) as in ``_parts``."""
    wh, br, R = p.wheel, p.brakes, p.wheel.radius_m
    sgn, frz = brake
    tpb = (br.front_torque_per_bar_Nm, br.front_torque_per_bar_Nm, br.rear_torque_per_bar_Nm, br.rear_torque_per_bar_Nm)
    dom, t_other = [], []
    for i in range(4):
        pt = next((q for q in pts if i in (q.iL, q.iR)), None)
        t_drive = 0.0 if pt is None else pt.t_hsL if i == pt.iL else pt.t_hsR
        t_roll = R * wh.rolling_resistance_coeff * fz[i] * ca.tanh(s.om[i] * R / num.v_roll_mps)
        t_brk = tpb[i] * ca.fmax(s.pb, 0.0) * sgn[i]
        t_other.append(t_drive - R * fxw[i] - t_roll)
        dom.append((1.0 - frz[i]) * (t_other[i] - t_brk) / wh.inertia_kgm2)
    return dom, t_other


def _body_rhs(p: VehicleParams, s: _Inputs, t: _Tyres, pts: list, dom: list, num: Numerics):
    """(RHS dx, ax, ay): the body's equations of motion and the rest of the state derivative."""
    c, br, ae = p.chassis, p.brakes, p.aero
    m, vx, vy, r, psi = c.mass_kg, s.vx, s.vy, s.r, s.psi
    fxb, fyb, pos = t.fxb, t.fyb, wheel_positions(p)
    f_aero = 0.5 * ae.air_density_kg_per_m3 * ae.drag_coefficient * ae.frontal_area_m2 * vx * ca.fabs(vx)
    sfx = fxb[0] + fxb[1] + fxb[2] + fxb[3] - f_aero
    sfy = fyb[0] + fyb[1] + fyb[2] + fyb[3]
    mz = sum(pos[i][0] * fyb[i] - pos[i][1] * fxb[i] for i in range(4))
    ax, ay = sfx / m, sfy / m
    rear = [e for q in pts[1:] for e in _drive_rhs(q, s.om)]   # awd: the rear drive's, appended
    dx = ca.vertcat(
        vx * ca.cos(psi) - vy * ca.sin(psi),
        vx * ca.sin(psi) + vy * ca.cos(psi),
        r,
        ax + r * vy,
        ay - r * vx,
        mz / c.yaw_inertia_kgm2,
        *dom, *t.dkap, *t.dtal,
        *_drive_rhs(pts[0], s.om),
        (ca.fmin(ca.fmax(s.p_req, 0.0), br.max_pressure_bar) - s.pb) / br.time_constant_s,
        (ax - s.axf) / num.load_transfer_time_constant_s,
        (ay - s.ayf) / num.load_transfer_time_constant_s,
        ca.sqrt(t.speed2),
        *rear,
    )
    return dx, ax, ay


def _drive_rhs(pt: _Powertrain, om: list) -> list:
    """One drive's state derivatives: motor lag, carrier speed, the two half-shaft twists."""
    return [pt.dtau, pt.dom_c, pt.om_sL - om[pt.iL], pt.om_sR - om[pt.iR]]


def _parts(p: VehicleParams, x, u, sgn, frz, num: Numerics):
    """(RHS, outputs, non-brake wheel torques). ``sgn``: wheel-speed signs frozen for the brake
    torque (4); ``frz``: 1 for a wheel held at standstill by its brake (its speed derivative is 0)."""
    s = _unpack(p, x, u)
    fz = _wheel_loads(p, s, num)
    t = _tyre_forces(p, s, fz, num)
    pts = _powertrain(p, s, num)
    dom, t_other = _wheel_dynamics(p, s, fz, t.fxw, pts, (sgn, frz), num)
    dx, ax, ay = _body_rhs(p, s, t, pts, dom, num)
    drives = [e for pt in pts for e in (pt.tau_act, pt.t_hsL, pt.t_hsR, pt.tau_cmd)]
    out = ca.vertcat(*fz, ax, ay, *t.fxw, *t.fyw, *t.kin, *t.ain, *drives)
    return dx, out, ca.vertcat(*t_other)


def _steady_slips(p: VehicleParams, x, delta, num: Numerics):
    """Regularised steady-state slips (kappa, tan alpha) per wheel from the state."""
    vx, vy, r, R = x[IVX], x[IVY], x[IR], p.wheel.radius_m
    cd, sd = ca.cos(delta), ca.sin(delta)
    ks, ts = [], []
    for i, (xi, yi) in enumerate(wheel_positions(p)):
        vxi, vyi = vx - r * yi, vy + r * xi
        if i < 2:
            vxi, vyi = cd * vxi + sd * vyi, -sd * vxi + cd * vyi
        vdec = ca.fabs(vxi) + num.v_decay_mps
        ks.append((x[IW + i] * R - vxi) / vdec)
        ts.append(-vyi / vdec)
    return ks, ts


def step_function(p: VehicleParams, dt_s: float, num: Numerics = Numerics()) -> ca.Function:
    """casadi Function (x[NX], u[NU]) -> x_next: one RK4 step of ``dt_s`` plus brake clamp and
    the sliding limit of the relaxed slips (see module docstring)."""
    x = ca.SX.sym("x", nx(p))
    u = ca.SX.sym("u", nu(p))
    sg = ca.SX.sym("sgn", 4)
    fr = ca.SX.sym("frz", 4)
    dx, _, t_o = _parts(p, x, u, sg, fr, num)
    f = ca.Function("rhs", [x, u, sg, fr], [dx, t_o])
    br = p.brakes
    pb = ca.fmax(x[IP], 0.0)
    tpb = (br.front_torque_per_bar_Nm, br.front_torque_per_bar_Nm, br.rear_torque_per_bar_Nm, br.rear_torque_per_bar_Nm)
    tb = [tpb[i] * pb for i in range(4)]
    w0 = [x[IW + i] for i in range(4)]
    sgn = ca.vertcat(*[ca.sign(w) for w in w0])
    frz = ca.vertcat(*[ca.logic_and(w0[i] == 0, tb[i] > 0) for i in range(4)])
    k1, t_other = f(x, u, sgn, frz)
    k2 = f(x + dt_s / 2 * k1, u, sgn, frz)[0]
    k3 = f(x + dt_s / 2 * k2, u, sgn, frz)[0]
    k4 = f(x + dt_s * k3, u, sgn, frz)[0]
    xn = x + dt_s / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    J = p.wheel.inertia_kgm2
    rows = []
    for i in range(4):
        w1 = xn[IW + i]
        # moving wheel: crossing zero under brake torque means it stopped inside the step
        moving = ca.if_else(ca.logic_and(tb[i] > 0, w1 * sgn[i] <= 0), 0.0, w1)
        # held wheel: breaks away only if the other torques exceed the brake torque
        to = t_other[i]
        held = ca.sign(to) * ca.fmax(ca.fabs(to) - tb[i], 0.0) * dt_s / J
        rows.append(ca.if_else(frz[i], held, moving))
    xn = ca.vertcat(xn[:IW], *rows, xn[IW + 4:])
    # sliding limit: a relaxed slip cannot exceed max(peak slip, |steady-state slip|) (deflection saturates)
    k_pk, a_pk = peak_slips(p.tyre, mean_static_wheel_load_N(p))
    t_pk = math.tan(a_pk)
    ks, ts = _steady_slips(p, xn, u[2], num)
    kap_lim = [ca.fmax(k_pk, ca.fabs(ks[i])) for i in range(4)]
    tal_lim = [ca.fmax(t_pk, ca.fabs(ts[i])) for i in range(4)]
    kap = [ca.fmin(ca.fmax(xn[IK + i], -kap_lim[i]), kap_lim[i]) for i in range(4)]
    tal = [ca.fmin(ca.fmax(xn[IA + i], -tal_lim[i]), tal_lim[i]) for i in range(4)]
    xn = ca.vertcat(xn[:IK], *kap, *tal, xn[IA + 4:])
    return ca.Function("plant_step", [x, u], [xn], ["x", "u"], ["x_next"])


def output_function(p: VehicleParams, num: Numerics = Numerics()) -> ca.Function:
    """casadi Function (x, u) -> outputs (rows named in ``output_names(p)``)."""
    x = ca.SX.sym("x", nx(p))
    u = ca.SX.sym("u", nu(p))
    sgn = ca.sign(x[IW:IW + 4])
    return ca.Function("plant_out", [x, u], [_parts(p, x, u, sgn, ca.DM.zeros(4), num)[1]], ["x", "u"], ["y"])
