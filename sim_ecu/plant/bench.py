"""Benchmark: wall time of the plant per simulated second (10 ms ticks, truth read every tick).

Run: ``python -m sim_ecu.plant.bench [configs/vehicles/tell_ev.yaml] [seconds]``. For the compiled
and the virtual-machine plant it prints the
median and p99 of one 10 ms ``advance`` and of one ``truth`` read, and the total per simulated s.
"""
from __future__ import annotations

import sys
import time

import numpy as np

from hil_runtime.config.vehicle import load_vehicle

from .vehicle_plant import PlantStart, VehiclePlant


def bench(path: str = "configs/vehicles/tell_ev.yaml", seconds: float = 10.0, compile: bool = True) -> dict:
    p = load_vehicle(path)
    t0 = time.perf_counter()
    plant = VehiclePlant(p, start=PlantStart(speed_mps=15.0), compile=compile,
                         friction=lambda xy: np.where(xy[:, 0] > 60.0, 0.3, 1.0))
    build_s = time.perf_counter() - t0
    adv, tru = [], []
    t_start, c_start = time.perf_counter(), time.process_time()
    for k in range(round(seconds / 0.01)):
        tq = 150.0 if (k // 100) % 2 == 0 else 0.0
        a = time.perf_counter()
        plant.advance(0.01, tq, 0.0, 0.03)
        b = time.perf_counter()
        _ = plant.truth
        c = time.perf_counter()
        adv.append(b - a)
        tru.append(c - b)
    total, cpu = time.perf_counter() - t_start, time.process_time() - c_start
    adv_ms, tru_ms = np.array(adv) * 1e3, np.array(tru) * 1e3
    return {
        "vehicle": p.name, "compiled": compile, "build_s": build_s,
        "advance_10ms_median_ms": float(np.median(adv_ms)), "advance_10ms_p99_ms": float(np.percentile(adv_ms, 99)),
        "truth_median_ms": float(np.median(tru_ms)), "truth_p99_ms": float(np.percentile(tru_ms, 99)),
        "wall_ms_per_sim_s": 1e3 * total / seconds, "cpu_ms_per_sim_s": 1e3 * cpu / seconds,
    }


if __name__ == "__main__":
    args = sys.argv[1:]
    paths = ([a for a in args if a.endswith(".yaml")]
             or ["configs/vehicles/tell_ev.yaml", "configs/vehicles/zebra_twizy.yaml"])
    secs = next((float(a) for a in args if not a.endswith(".yaml")), 10.0)
    for path in paths:
        for comp in (True, False):
            r = bench(path, secs, comp)
            print("  ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in r.items()))
