"""Scenario metrics from the traces (pure functions over numpy arrays)."""
from __future__ import annotations

import numpy as np

from ..safety.gate import MODE_ACTIVE


def _first(mask: np.ndarray) -> int | None:
    idx = np.flatnonzero(mask)
    return int(idx[0]) if idx.size else None


def traction_metrics(truth: dict, runtime: dict | None = None, slip_threshold: float = 0.1,
                     radius_m: float | None = None) -> dict:
    """Traction (mu-step) figures from the simulator's truth trace (and the runtime's trace).

    - t_low_mu_s: when the first front wheel reaches a lower friction than at the start;
    - peak_front_slip_after_drop: max front slip ratio (paper definition) from then on;
    - time_above_threshold_s: total time any front wheel's slip exceeds ``slip_threshold``;
    - mean_motor_torque_Nm: mean actual motor torque over the run;
    - distance_3s_m: distance travelled in the first 3 s;
    - t_torque_cut_s: start of the torque cut that meets the mu drop: the first tick after the
      last full-torque tick (request >= 90 % of the driver's demand) before t_low_mu_s, with
      the controller in charge (the pre-emptive controller cuts before t_low_mu_s; a cut during
      the launch that recovered before the drop does not count).
    """
    t = truth["t_s"]
    mu_f = np.minimum(truth["mu_FL"], truth["mu_FR"])
    i_drop = _first(mu_f < mu_f[0] - 1e-6)
    slip_f = np.maximum(truth["slip_ratio_FL"], truth["slip_ratio_FR"])
    dt = float(t[1] - t[0]) if t.size > 1 else 0.0
    out = {
        "t_low_mu_s": float(t[i_drop]) if i_drop is not None else float("nan"),
        "peak_front_slip": float(slip_f.max()),
        "peak_front_slip_after_drop": float(slip_f[i_drop:].max()) if i_drop is not None else float("nan"),
        "time_above_threshold_s": float((slip_f > slip_threshold).sum() * dt),
        "mean_motor_torque_Nm": float(truth["motor_torque_Nm"].mean()),
        "distance_3s_m": float(np.interp(min(3.0, t[-1]), t, truth["distance_m"]) - truth["distance_m"][0]),
        "distance_window_s": float(min(3.0, t[-1])),          # shorter than 3 s in a shorter run
        "final_speed_mps": float(truth["speed_mps"][-1]),
        "speed_at_drop_mps": float(truth["speed_mps"][i_drop]) if i_drop is not None else float("nan"),
    }
    if radius_m is not None:   # front wheels' tangential speed peak [m/s]
        w = np.maximum(truth["wheel_speed_FL_rad_s"], truth["wheel_speed_FR_rad_s"]) * radius_m
        out["peak_front_wheel_tangential_mps"] = float(w.max())
    if runtime is not None and "torque_request_Nm" in runtime:
        req, drv, mode = runtime["torque_request_Nm"], runtime["driver_torque_Nm"], runtime["mode"]
        t_rt = runtime["t_s"]
        reduced = (mode == MODE_ACTIVE) & (drv > 1.0) & (req < 0.9 * drv)   # the controller in charge
        cut = None
        if i_drop is not None:
            j_drop = int(np.searchsorted(t_rt, t[i_drop]))
            full = np.flatnonzero(~reduced[:j_drop] & (drv[:j_drop] > 1.0))
            start = int(full[-1]) + 1 if full.size else 0
            cut = _first(reduced[start:])
            cut = None if cut is None else start + cut
        out["t_torque_cut_s"] = float(t_rt[cut]) if cut is not None else float("nan")
    return out
