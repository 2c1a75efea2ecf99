"""Benchmark of the traction NMPC step() in a closed-loop-like run.

The plant of the bench loop is the controller's own internal model (fine RK4 at the call
period, plus a pure delay FIFO on the torque request), accelerating at full driver torque
from 3 m/s towards a mu drop 1.0 -> 0.3, so the solver sees realistic warm-started problems.

    python -m hil_runtime.benchmarks.traction_nmpc           # table for N = 10 and 50, codegen on/off
"""
from __future__ import annotations

import gc
import time
from collections import deque
from pathlib import Path

import numpy as np

from ..config.vehicle import load_vehicle
from ..control.base import ControlInput
from ..control.traction import TractionNMPC, horizon_overrides, load_traction_config
from ..control.traction_model import traction_model
from ..estimation.estimate import DriverDemand, Estimate
from ..models.loads import static_wheel_loads_N
from ..nmpc.ocp import SolverOptions, discretize
from ..paths import resolve_config
from ..preview.friction import FrictionMap

VALID = {"speed_mps": True, "distance_m": True, "wheel_speed_rad_s": True, "motor_torque_Nm": True}


class ModelPlant:
    """The prediction model used as a plant: its state (per motor a torque, per driven wheel a slip
    speed and a wheel speed; ``traction_model``), S, and a pure-delay FIFO per motor."""

    def __init__(self, veh, friction: FrictionMap, dt: float, delay_s: float, v0_mps: float = 3.0):
        self.veh, self.friction, self.dt = veh, friction, dt
        m, _ = traction_model(veh)
        self.model = m
        self.phi = discretize(m, dt, SolverOptions(integrator="rk4", substeps=max(8, int(dt / 5e-4))))
        R = veh.wheel.radius_m
        self.R = R
        self.x = np.array([v0_mps / R if n.startswith("omega") else 0.0 for n in m.x_names])
        self.S = 0.0
        self.n_motors = len(veh.drives)
        self.fifos = [deque([0.0] * max(0, int(round(delay_s / dt)))) for _ in range(self.n_motors)]
        names = list(m.x_names)
        self._w = [names.index(n) for n in names if n.startswith("omega")]
        self._s = [names.index(n) for n in names if n.startswith("s_")]
        self._wheels = [("FL", "FR", "RL", "RR").index(names[i][6:]) for i in self._w]
        self._tau = list(range(self.n_motors))
        static = static_wheel_loads_N(veh)
        self._p = [(n, static[0] if n[3] == "F" else static[1]) if n.startswith("Fz") else (n, None)
                   for n in m.p_names]
        self.ax = 0.0                   # the last period's mean acceleration [m/s^2] (what an IMU measures)

    @property
    def V(self) -> float:
        x = self.x
        return float(np.mean([x[w] * self.R - x[s] for w, s in zip(self._w, self._s)]))

    def estimate(self, t: float, imu: bool = False) -> Estimate:
        """The estimate at ``t`` [s]; ``imu``: with the measured acceleration (``ax``), as the runtime has it."""
        x = self.x
        w = [self.V / self.R] * 4                # undriven wheels roll free
        for i, j in zip(self._w, self._wheels):
            w[j] = x[i]
        rear = x[self._tau[1]] if self.n_motors > 1 else 0.0
        return Estimate(t_s=t, speed_mps=self.V, distance_m=self.S, wheel_speed_rad_s=tuple(w),
                        motor_torque_Nm=x[self._tau[0]], motor_torque_rear_Nm=rear, ax_mps2=self.ax if imu else 0.0,
                        valid=dict(VALID, motor_torque_rear_Nm=True, ax_mps2=imu))

    def max_slip(self) -> float:
        """Largest slip ratio s / (omega R) of the modelled wheels [-]."""
        x = self.x
        return max(x[s] / max(x[w] * self.R, 1e-3) for w, s in zip(self._w, self._s))

    def advance(self, taus):
        delayed = []
        for fifo, tau in zip(self.fifos, taus):
            fifo.append(tau)
            delayed.append(fifo.popleft())
        wheelbase = self.veh.chassis.wheelbase_m
        p = []
        for n, fz in self._p:
            if fz is not None:
                p.append(fz)
            elif n.startswith("mu"):
                p.append(float(self.friction.mu_at(self.S - (wheelbase if n == "mu_R" else 0.0))[0]))
            else:       # the driver's demand parameters: what the motors get
                p.append(delayed[0 if n in ("tau_m_driver", "tau_F_driver") else 1])
        u = np.zeros(self.model.nu)
        u[:self.n_motors] = delayed
        V0 = self.V
        self.x = np.array(self.phi(self.x, u, p)).ravel()
        self.S += 0.5 * (V0 + self.V) * self.dt
        self.ax = (self.V - V0) / self.dt


def closed_loop(ctrl: TractionNMPC, steps: int, drop_at_m: float = 10.0, delay_s: float = 0.1,
                period_s: float = 0.01, v0_mps: float = 3.0, tau_driver: float | None = None, after_step=None,
                runtime_inputs: bool = False):
    """Run ctrl against ModelPlant; returns (times_us array, log dict of arrays). ``after_step(ctrl)``
    runs after each timed step (e.g. to record the QP). ``tau_driver``: the (front or only) motor's
    demand [Nm] (default its maximum; awd's rear motor: its maximum). ``runtime_inputs``: the controller gets
    what the runtime gives it besides the estimate: the measured acceleration and the requests sent last tick
    (so its delay estimator runs); without, neither (the loop the recorded-QP comparisons were made on)."""
    fmap = ctrl.friction
    plant = ModelPlant(ctrl.veh, fmap, period_s, delay_s, v0_mps)
    tau_d = ctrl.veh.motor.max_torque_Nm if tau_driver is None else tau_driver
    rear = ctrl.veh.rear_motor
    drv = DriverDemand(motor_torque_Nm=tau_d, motor_torque_rear_Nm=rear.max_torque_Nm if rear else 0.0, valid=True)
    ctrl.reset()
    times = np.zeros(steps)
    log = {k: np.zeros(steps) for k in ("t", "S", "V", "tau_req", "sigma_max", "status")}
    gc_was = gc.isenabled()
    gc.disable()
    try:
        sent = (None, None)
        for k in range(steps):
            t = k * period_s
            inp = ControlInput(t_s=t, estimate=plant.estimate(t, imu=runtime_inputs), driver=drv,
                               last_request_Nm=sent[0], last_request_rear_Nm=sent[1])
            t0 = time.perf_counter()
            out = ctrl.step(inp)
            times[k] = (time.perf_counter() - t0) * 1e6
            if after_step is not None:
                after_step(ctrl)
            log["t"][k], log["S"][k], log["V"][k] = t, plant.S, plant.V
            log["tau_req"][k], log["status"][k] = out.motor_torque_Nm, out.solver_status
            log["sigma_max"][k] = plant.max_slip()
            plant.advance((out.motor_torque_Nm, out.motor_torque_rear_Nm))
            if runtime_inputs:
                sent = (out.motor_torque_Nm, out.motor_torque_rear_Nm)
            if plant.S > drop_at_m + 30.0:   # restart the approach so the run stays realistic
                plant = ModelPlant(ctrl.veh, fmap, period_s, delay_s, v0_mps)
                ctrl.reset()
                sent = (None, None)
    finally:
        if gc_was:
            gc.enable()
    return times, log


def make_controller(N: int, codegen: bool = True, preview: bool = True, vehicle: str = "tell_ev",
                    qp_interface: str = "auto", **overrides) -> TractionNMPC:
    """The traction NMPC with horizon N (H_P = 250 ms at the configured integration steps) and a
    mu drop 1.0 -> 0.3 at 10 m in its map."""
    veh = load_vehicle(resolve_config(Path(vehicle).stem, "vehicles"))
    cfg = load_traction_config(resolve_config("pre_nmpc" if preview else "nmpc", "controllers"))
    fmap = FrictionMap([(0.0, 1.0), (10.0, 0.3)])
    ov = horizon_overrides(cfg, N, 0.25 / N)
    return TractionNMPC(cfg, veh, fmap, 0.01, codegen=codegen, qp_interface=qp_interface, **{**ov, **overrides})


def bench_traction(N: int, codegen: bool, steps: int = 2000, preview: bool = True,
                   vehicle: str = "tell_ev", qp_interface: str = "auto", **overrides) -> dict:
    """step() time per call [us] of the traction NMPC with horizon N (H_P = 250 ms)."""
    ctrl = make_controller(N, codegen, preview, vehicle, qp_interface, **overrides)
    closed_loop(ctrl, 50)  # warm-up (allocations, caches)
    times, log = closed_loop(ctrl, steps)
    return {"N": N, "codegen": codegen, "backend": ctrl.solver.backend, "qp": ctrl.solver.qp_interface,
            "condensing": ctrl.solver.condensing, "steps": steps,
            "median_us": float(np.median(times)), "p99_us": float(np.percentile(times, 99)),
            "max_us": float(times.max()), "mean_us": float(times.mean()),
            "n_not_ok": int(np.sum(log["status"] != 0)),
            "max_slip": float(np.max(log["sigma_max"])),
            "by_speed": {band: float(np.median(times[sel])) if np.any(sel) else float("nan")
                         for band, sel in _speed_bands(log["V"]).items()}}


def _speed_bands(V) -> dict:
    """Masks of the steps by vehicle speed [m/s]: the integration step schedule depends on it."""
    return {"V < 4 m/s": V < 4.0, "4-8 m/s": (V >= 4.0) & (V < 8.0), "V >= 8 m/s": V >= 8.0}


def main() -> None:
    """Table per (N, codegen, QP interface); then the direct HPIPM binding vs casadi's conic on
    the same closed loop, as ratios of medians and p99 measured in this run."""
    print(f"{'N':>4} {'codegen':>8} {'qp':>7} {'median_us':>10} {'p99_us':>9} {'max_us':>9} {'not_ok':>7} "
          f"{'max_slip':>9}")
    rows = {}
    for N in (10, 50):
        for cg, qp in ((True, "direct"), (True, "conic"), (False, "conic")):
            r = bench_traction(N, cg, qp_interface=qp)
            rows[N, cg, qp] = r
            print(f"{N:>4} {str(cg):>8} {r['qp']:>7} {r['median_us']:>10.1f} {r['p99_us']:>9.1f} {r['max_us']:>9.1f} "
                  f"{r['n_not_ok']:>7d} {r['max_slip']:>9.3f}", flush=True)
    for N in (10, 50):
        d, c = rows[N, True, "direct"], rows[N, True, "conic"]
        print(f"N = {N}: direct / conic  median {d['median_us'] / c['median_us']:.2f}  "
              f"p99 {d['p99_us'] / c['p99_us']:.2f}")
    d = rows[10, True, "direct"]
    print("N = 10 direct, median by speed (RK4 substeps scheduled by speed): "
          + ", ".join(f"{band} {us:.0f} us" for band, us in d["by_speed"].items()))


if __name__ == "__main__":
    main()
