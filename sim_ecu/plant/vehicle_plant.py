"""VehiclePlant: the simulated car (double-track body, MF tyres, EV powertrain with pure delay, brakes).

Usage::

    plant = VehiclePlant(load_vehicle("configs/vehicles/tell_ev.yaml"), start=PlantStart(speed_mps=1.4),
                         friction=lambda wheel_xy: np.full(4, 0.3))
    plant.advance(0.01, motor_torque_request_Nm=280.0, brake_pressure_request_bar=0.0,
                  road_wheel_angle_rad=0.0)
    t = plant.truth          # PlantTruth, ground truth at plant.t_s

Interface
* ``VehiclePlant(params, *, dt_s=0.001, start=PlantStart(speed_mps=0.0, x_m=0.0, y_m=0.0, yaw_rad=0.0),
  friction=None, pure_delay_s=None, chunk_steps=10, compile=None)``. ``friction(wheel_xy (4, 2) [m]) -> (4,)``
  road mu per wheel (global wheel-centre positions, FL, FR, RL, RR); None = mu 1 everywhere.
  It is sampled at the start of every chunk of ``chunk_steps`` plant steps (10 ms by default) and
  held over the chunk. ``pure_delay_s`` overrides ``params.motor.pure_delay_s``. ``compile``:
  True/None (auto) builds the step and output functions as C with gcc (cached on disk, see
  :mod:`.compile`; ~2x faster), False or no gcc uses the casadi SX virtual machine (same results).
  A dual-motor awd vehicle has a motor per axle, each with its own delay (``pure_delay_s`` sets both).
* ``advance(duration_s, motor_torque_request_Nm, brake_pressure_request_bar, road_wheel_angle_rad,
  rear_motor_torque_request_Nm=0.0)`` holds the requests over ``duration_s`` (a multiple of ``dt_s``).
  ``motor_torque_request_Nm`` is the front motor's for fwd and awd, the rear one's for rwd;
  ``rear_motor_torque_request_Nm`` is awd's rear motor's (must be 0 otherwise). Each torque request goes
  through a FIFO of ``round(pure_delay_s / dt_s)`` plant steps of its motor: the request issued for
  step k is applied (as the lag's input) in step k + n_delay, exactly.
* ``truth`` -> :class:`PlantTruth` (computed lazily, cached until the next advance).
* ``applied_torque_request_Nm`` (``applied_rear_torque_request_Nm``): the delayed request the (rear) motor's
  lag saw in the last step; ``delay_steps`` (the first motor's), ``drive_delay_steps`` (per motor);
  ``state`` (copy of the state vector, layout in :mod:`.dynamics`).
Deterministic: the same calls give bit-identical states (casadi SX virtual machine, fixed step).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import casadi as ca
import numpy as np

from hil_runtime.codegen import compiled_or_interpreted
from hil_runtime.config.vehicle import VehicleParams

from . import dynamics as dyn


@dataclass(frozen=True)
class PlantTruth:
    """Ground truth at ``t_s``. Body frame: x forward, y left; wheel tuples FL, FR, RL, RR."""
    t_s: float
    x_m: float
    y_m: float
    yaw_rad: float
    vx_mps: float
    vy_mps: float
    speed_mps: float
    sideslip_rad: float
    yaw_rate_rad_s: float
    ax_mps2: float                 # body-frame, incl. centripetal (what an IMU measures, no gravity)
    ay_mps2: float
    distance_m: float              # path length travelled
    wheel_speed_rad_s: tuple
    slip_ratio: tuple              # (omega R - v_xw) omega R / ((omega R)^2 + eps), paper definition
    long_slip_kappa: tuple         # slip fed to the Magic Formula (relaxed, MF sign: + traction)
    slip_angle_rad: tuple          # slip angle fed to the Magic Formula (+ gives +Fy)
    wheel_load_N: tuple
    mu: tuple
    fx_N: tuple                    # tyre forces in the wheel frames
    fy_N: tuple
    motor_torque_Nm: float         # actual, at the motor
    motor_speed_rpm: float
    motor_torque_request_applied_Nm: float  # the delayed request the motor lag saw last step
    brake_pressure_bar: float      # actual
    halfshaft_torque_Nm: tuple     # (L, R) of the driven axle (awd: the front axle)
    wheel_xy_m: np.ndarray         # (4, 2) global wheel-centre positions
    # awd only (0 otherwise): the rear motor, at its shaft, and the rear half-shafts
    motor_torque_rear_Nm: float = 0.0
    motor_speed_rear_rpm: float = 0.0
    motor_torque_request_applied_rear_Nm: float = 0.0
    halfshaft_torque_rear_Nm: tuple = (0.0, 0.0)


SLIP_RATIO_EPS_M2PS2 = 0.01
WHEELS = ("FL", "FR", "RL", "RR")
# rows of the output function that make a PlantTruth (indices into dyn.output_names(p); awd appends its rows)
_OUT = {name: i for i, name in enumerate(dyn.OUTPUT_NAMES + list(dyn.OUTPUT_NAMES_REAR))}
_ROWS = {q: tuple(_OUT[f"{q}_{w}"] for w in WHEELS) for q in ("kappa_in", "alpha_in", "fz", "fx", "fy")}


class _Buffered:
    """One casadi Function (x [NX], U [NU x n]) -> (x_n, y) evaluated in place on numpy buffers
    (casadi's buffer API): no numpy <-> DM conversion per call, the same arithmetic as ``f(x, U)``.
    ``u`` is the (n, NU) C-ordered view of U (column-major in casadi: row j is step j's input)."""

    def __init__(self, f: ca.Function, n: int, nx: int, nu: int, ny: int):
        if not all(f.sparsity_in(i).is_dense() for i in range(2)) or \
                not all(f.sparsity_out(i).is_dense() for i in range(2)):
            raise ValueError(f"{f.name()}: buffered evaluation needs dense inputs and outputs")
        self.x, self.u = np.empty(nx), np.empty((n, nu))
        self.x_next, self.y = np.empty(nx), np.empty(ny)
        self._buf, self._eval = f.buffer()
        for i, a in enumerate((self.x, self.u)):
            self._buf.set_arg(i, memoryview(a))
        for i, a in enumerate((self.x_next, self.y)):
            self._buf.set_res(i, memoryview(a))

    def __call__(self) -> None:
        """Evaluate: ``x_next``, ``y`` from the current ``x``, ``u``."""
        self._eval()


@dataclass(frozen=True)
class PlantStart:
    """The initial state of a ``VehiclePlant``: speed (body x, every wheel rolling at it) and pose."""
    speed_mps: float = 0.0
    x_m: float = 0.0
    y_m: float = 0.0
    yaw_rad: float = 0.0


class VehiclePlant:
    def __init__(self, params: VehicleParams, *, dt_s: float = 0.001, start: PlantStart = PlantStart(),
                 friction: Callable[[np.ndarray], np.ndarray] | None = None,
                 pure_delay_s: float | None = None, chunk_steps: int = 10, compile: bool | None = None,
                 numerics: dyn.Numerics = dyn.Numerics()):
        if dt_s <= 0 or dt_s > 0.001 + 1e-12:
            raise ValueError(f"dt_s must be in (0, 0.001] s, got {dt_s}")
        self.params = params
        self.dt_s = float(dt_s)
        self._friction = friction
        self._nx, self._nu = dyn.nx(params), dyn.nu(params)
        self._awd = len(params.drives) == 2
        steps = []
        for d in params.drives:
            delay = d.motor.pure_delay_s if pure_delay_s is None else float(pure_delay_s)
            n_d = round(delay / self.dt_s)
            if abs(n_d * self.dt_s - delay) > 1e-9:
                raise ValueError(f"pure delay {delay} s is not a multiple of dt_s {self.dt_s} s")
            steps.append(int(n_d))
        self.drive_delay_steps = tuple(steps)
        self.delay_steps = steps[0]
        self._fifo = np.zeros(self.delay_steps)
        self._fifo_rear = np.zeros(steps[1]) if self._awd else None
        self._chunk = int(chunk_steps)
        step = dyn.step_function(params, self.dt_s, numerics)
        out = dyn.output_function(params, numerics)
        if compile is None or compile:
            step, out = compiled_or_interpreted(step), compiled_or_interpreted(out)
        self._step, self._out = step, out
        self._funcs: dict[int, ca.Function] = {}
        self._buffers: dict[int, _Buffered] = {}
        self._pos = np.array(dyn.wheel_positions(params))
        self._pos_l = self._pos.tolist()
        self._wheel_xy: np.ndarray | None = None     # wheel_xy() of the current state (cleared on a step)
        self._R = params.wheel.radius_m
        x = np.zeros(self._nx)
        speed0_mps = start.speed_mps
        x[dyn.IX], x[dyn.IY], x[dyn.IPSI], x[dyn.IVX] = start.x_m, start.y_m, start.yaw_rad, speed0_mps
        x[dyn.IW:dyn.IW + 4] = speed0_mps / self._R
        x[dyn.IWC] = speed0_mps / self._R
        if self._awd:
            x[dyn.IWC_R] = speed0_mps / self._R
        self._x = x
        self._k = 0
        self._last_u = np.zeros(self._nu)
        self._last_u[3:7] = self._mu_now()
        self._y = np.asarray(self._out(x, self._last_u)).reshape(-1)
        self._truth: PlantTruth | None = None

    # ---- helpers -------------------------------------------------------------------------
    def _fn(self, n: int) -> ca.Function:
        """(x0, U[NU x n]) -> (x_n, outputs at x_n): n plant steps in one call."""
        f = self._funcs.get(n)
        if f is None:
            x0, us = ca.MX.sym("x0", self._nx), ca.MX.sym("U", self._nu, n)
            xs = self._step.mapaccum(f"plant_acc{n}", n)(x0, us) if n > 1 else self._step(x0, us)
            xn = xs[:, -1]
            f = ca.Function(f"plant_{n}", [x0, us], [xn, self._out(xn, us[:, -1])])
            self._funcs[n] = f
        return f

    def _buffered(self, n: int) -> _Buffered:
        """``_fn(n)`` on its own in-place buffers, built on first use."""
        b = self._buffers.get(n)
        if b is None:
            b = self._buffers[n] = _Buffered(self._fn(n), n, self._nx, self._nu, self._y.size)
        return b

    def wheel_xy(self) -> np.ndarray:
        """(4, 2) global wheel-centre positions [m] (read-only; computed once per state)."""
        w = self._wheel_xy
        if w is None:
            x, y, psi = self._x[dyn.IX], self._x[dyn.IY], self._x[dyn.IPSI]
            c, s = math.cos(psi), math.sin(psi)
            w = self._wheel_xy = self._pos @ np.array(((c, s), (-s, c))) + np.array((x, y))
            w.setflags(write=False)
        return w

    def _mu_now(self) -> list:
        """The four road mu [-] at the wheels now, as floats (1 without a friction callable)."""
        if self._friction is None:
            return [1.0] * 4
        mu = np.asarray(self._friction(self.wheel_xy()), dtype=float).reshape(4).tolist()
        for v in mu:
            if not 0.0 <= v < math.inf:          # also false for NaN: non-finite or negative
                raise ValueError(f"friction callable returned invalid mu {np.array(mu)}")
        return mu

    # ---- public --------------------------------------------------------------------------
    @property
    def t_s(self) -> float:
        return self._k * self.dt_s

    @property
    def state(self) -> np.ndarray:
        return self._x.copy()

    @property
    def applied_torque_request_Nm(self) -> float:
        return float(self._last_u[0])

    @property
    def applied_rear_torque_request_Nm(self) -> float:
        """awd: the delayed request the rear motor's lag saw in the last step (0 otherwise)."""
        return float(self._last_u[dyn.IU_TAU_R]) if self._awd else 0.0

    def advance(self, duration_s: float, motor_torque_request_Nm: float,
                brake_pressure_request_bar: float, road_wheel_angle_rad: float,
                rear_motor_torque_request_Nm: float = 0.0) -> None:
        """Advance by ``duration_s`` (a multiple of dt_s), holding the requests (awd: four)."""
        n = round(duration_s / self.dt_s)
        if n < 0 or abs(n * self.dt_s - duration_s) > 1e-9 * max(1.0, duration_s):
            raise ValueError(f"duration {duration_s} s is not a non-negative multiple of dt_s {self.dt_s} s")
        req = (float(motor_torque_request_Nm), float(brake_pressure_request_bar), float(road_wheel_angle_rad))
        rear = float(rear_motor_torque_request_Nm)
        if not (math.isfinite(req[0]) and math.isfinite(req[1]) and math.isfinite(req[2]) and math.isfinite(rear)):
            raise ValueError(f"non-finite request {req + (rear,)}")
        if rear != 0.0 and not self._awd:
            raise ValueError(f"a rear motor torque request ({rear} Nm) for {self.params.name}, "
                             f"which is {self.params.drivetrain} (one motor)")
        done = 0
        while done < n:
            m = min(self._chunk, n - done)
            b = self._buffered(m)
            u = b.u                                  # (m, NU): row j is the input of step j
            # pure delay: FIFO in plant steps
            seq = np.concatenate((self._fifo, np.full(m, req[0])))
            u[:, 0], self._fifo = seq[:m], seq[m:]
            u[:, 1] = req[1]
            u[:, 2] = req[2]
            u[:, 3:7] = self._mu_now()
            if self._awd:
                seq = np.concatenate((self._fifo_rear, np.full(m, rear)))
                u[:, dyn.IU_TAU_R], self._fifo_rear = seq[:m], seq[m:]
            b.x[:] = self._x
            b()
            self._x = b.x_next.copy()
            self._y = b.y.copy()
            self._wheel_xy = None
            self._last_u = u[-1].copy()
            self._k += m
            done += m
        self._truth = None

    @property
    def truth(self) -> PlantTruth:
        if self._truth is None:
            self._truth = self._make_truth()
        return self._truth

    def _make_truth(self) -> PlantTruth:
        """PlantTruth of the current state, in Python floats (the same IEEE operations as numpy's)."""
        x, o, R = self._x.tolist(), self._y.tolist(), self._R
        vx, vy, r = x[dyn.IVX], x[dyn.IVY], x[dyn.IR]
        om = x[dyn.IW:dyn.IW + 4]
        last_u = self._last_u.tolist()
        delta = last_u[2]
        cd, sd = math.cos(delta), math.sin(delta)
        sigma = []
        for i, (px, py) in enumerate(self._pos_l):
            vxi = vx - r * py
            vxw = cd * vxi + sd * (vy + r * px) if i < 2 else vxi
            wr = om[i] * R
            sigma.append((wr - vxw) * wr / (wr * wr + SLIP_RATIO_EPS_M2PS2))
        rows = _ROWS
        return PlantTruth(
            t_s=self.t_s, x_m=x[dyn.IX], y_m=x[dyn.IY], yaw_rad=x[dyn.IPSI],
            vx_mps=vx, vy_mps=vy, speed_mps=math.hypot(vx, vy),
            sideslip_rad=math.atan2(vy, vx) if abs(vx) > 1e-9 or abs(vy) > 1e-9 else 0.0,
            yaw_rate_rad_s=r, ax_mps2=o[_OUT["ax"]], ay_mps2=o[_OUT["ay"]],
            distance_m=x[dyn.IS],
            wheel_speed_rad_s=tuple(om),
            slip_ratio=tuple(sigma),
            long_slip_kappa=tuple(o[i] for i in rows["kappa_in"]),
            slip_angle_rad=tuple(o[i] for i in rows["alpha_in"]),
            wheel_load_N=tuple(o[i] for i in rows["fz"]),
            mu=tuple(last_u[3:7]),
            fx_N=tuple(o[i] for i in rows["fx"]),
            fy_N=tuple(o[i] for i in rows["fy"]),
            motor_torque_Nm=o[_OUT["tau_motor"]],
            motor_speed_rpm=x[dyn.IWC] * self.params.driveline.gear_ratio * 30.0 / math.pi,
            motor_torque_request_applied_Nm=last_u[0],
            brake_pressure_bar=max(x[dyn.IP], 0.0),
            halfshaft_torque_Nm=(o[_OUT["T_hs_L"]], o[_OUT["T_hs_R"]]),
            wheel_xy_m=self.wheel_xy(),
            **(self._rear_truth(x, o, last_u) if self._awd else {}),
        )

    def _rear_truth(self, x: list, o: list, last_u: list) -> dict:
        """awd: the rear motor's and rear half-shafts' PlantTruth fields."""
        ratio = self.params.rear_driveline.gear_ratio
        return dict(motor_torque_rear_Nm=o[_OUT["tau_motor_rear"]],
                    motor_speed_rear_rpm=x[dyn.IWC_R] * ratio * 30.0 / math.pi,
                    motor_torque_request_applied_rear_Nm=last_u[dyn.IU_TAU_R],
                    halfshaft_torque_rear_Nm=(o[_OUT["T_hs_RL"]], o[_OUT["T_hs_RR"]]))
