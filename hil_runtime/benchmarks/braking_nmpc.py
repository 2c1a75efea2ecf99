"""Benchmark of the DT-NMPC (`dt_nmpc`) step() on realistic warm-started inputs.

The bench loop's plant is the controller's own internal model (RK4, 40 substeps per 10 ms call
period) on the U-turn track with the Twizy: the car accelerates from 20 km/h with the full
driver torque towards the 10 m radius arc and the controller cuts torque / brakes, so every
call is a warm-started RTI on a moving preview (the same path the closed-loop tests drive).
H_P = 3.4 s is kept: step_s = 3.4 / N.

    python -m hil_runtime.benchmarks.braking_nmpc          # N = 17 and 34, codegen on and off
"""
from __future__ import annotations

import gc
import time
from dataclasses import dataclass

import numpy as np

from ..config.vehicle import load_vehicle
from ..control.base import ControlInput
from ..control.braking import make_braking_controller
from ..estimation.estimate import DriverDemand, Estimate
from ..nmpc.ocp import SolverOptions, discretize
from ..paths import resolve_config
from ..preview.friction import FrictionMap
from ..track.trackfile import load_track

VALID = dict.fromkeys(("speed_mps", "distance_m", "wheel_speed_rad_s", "sideslip_rad", "yaw_rate_rad_s",
                       "road_wheel_angle_rad"), True)


@dataclass(frozen=True)
class BenchSetup:
    """The bench loop's controller and car: codegen on/off, call period ``dt`` [s], vehicle config name,
    controller overrides (on top of horizon_steps, step_s, codegen)."""
    codegen: bool = True
    dt: float = 0.01
    vehicle: str = "zebra_twizy"
    overrides: dict | None = None


def closed_loop(N: int = 17, steps: int = 600, warmup: int = 20, setup: BenchSetup = BenchSetup(),
                after_step=None, on_controller=None):
    """The dt_nmpc against its own model on the U-turn for ``steps`` calls after ``warmup``; returns
    (controller, step() wall times [s], solver statuses). ``after_step(ctrl)`` runs after each timed
    step past the warm-up (e.g. to record the QP); ``on_controller(ctrl)`` once before the loop."""
    codegen, dt, vehicle, overrides = setup.codegen, setup.dt, setup.vehicle, setup.overrides
    veh = load_vehicle(resolve_config(vehicle, "vehicles"))
    track = load_track(resolve_config("u_turn", "tracks"), vehicle_width_m=veh.chassis.width_m)
    ctrl = make_braking_controller(veh, FrictionMap([(0.0, 1.0)]), track.path, period_s=dt,
                                   overrides={"horizon_steps": N, "step_s": 3.4 / N, "codegen": codegen,
                                              **(overrides or {})})
    if on_controller is not None:
        on_controller(ctrl)
    model = ctrl.ocp.model
    phi = discretize(model, dt, SolverOptions(integrator="rk4", substeps=40))
    R, ig = veh.wheel.radius_m, veh.driveline.gear_ratio
    V0 = 5.56
    x = np.array([0.0, V0, 0.0, 0.0] + [V0 / R] * 4)
    drv = DriverDemand(motor_torque_Nm=veh.motor.max_torque_Nm, valid=True)
    times, status = [], []
    gc.disable()
    try:
        for k in range(steps + warmup):
            S = float(x[0])
            K = float(track.path.curvature_at(S))
            est = Estimate(t_s=k * dt, speed_mps=float(x[1]), distance_m=S, wheel_speed_rad_s=tuple(x[4:8]),
                           sideslip_rad=float(x[2]), yaw_rate_rad_s=float(x[3]),
                           road_wheel_angle_rad=float(np.arctan(veh.chassis.wheelbase_m * K)), valid=dict(VALID))
            t0 = time.perf_counter()
            out = ctrl.step(ControlInput(t_s=k * dt, estimate=est, driver=drv))
            t1 = time.perf_counter()
            if k >= warmup:
                times.append(t1 - t0)
                status.append(out.solver_status)
                if after_step is not None:
                    after_step(ctrl)
            tau = float(out.info.get("tau_wh_Nm", drv.motor_torque_Nm * ig))
            p = np.array([K, 1.0, 0.0, 1.0, tau, 0.0])
            x = np.array(phi(x, np.array([tau, 0.0, 0.0]), p)).ravel()
            if x[0] > track.path.length_m - 5.0:
                x[0] = 0.0   # start the lap again (the preview jumps back: a cold-ish problem)
    finally:
        gc.enable()
    return ctrl, np.array(times), np.array(status)


def bench_dt_nmpc(N: int = 17, codegen: bool = True, steps: int = 600, dt: float = 0.01,
                  vehicle: str = "zebra_twizy", warmup: int = 20, overrides: dict | None = None) -> dict:
    """Median / p99 of BrakingNMPC.step() wall time [us] over ``steps`` closed-loop calls."""
    ctrl, times, status = closed_loop(N, steps, warmup, BenchSetup(codegen, dt, vehicle, overrides))
    us = times * 1e6
    sol = ctrl.solver
    return {"N": N, "codegen": sol.backend == "codegen", "median_us": float(np.median(us)),
            "p99_us": float(np.percentile(us, 99)), "max_us": float(us.max()),
            "ok_share": float(np.mean(status == 0)), "steps": len(us), "qp": sol.qp_interface,
            "condensing": sol.condensing}


def main() -> None:
    print(f"{'N':>4} {'backend':>8} {'median_us':>10} {'p99_us':>9} {'max_us':>9} {'ok':>5}")
    for N in (17, 34):
        for cg in (True, False):
            r = bench_dt_nmpc(N, codegen=cg, steps=600 if cg else 200)
            print(f"{N:4d} {'codegen' if r['codegen'] else 'casadi':>8} {r['median_us']:10.0f} {r['p99_us']:9.0f} "
                  f"{r['max_us']:9.0f} {r['ok_share']:5.2f}")


if __name__ == "__main__":
    main()
