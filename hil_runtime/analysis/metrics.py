"""Scenario metrics from the traces (pure functions over numpy arrays)."""
from __future__ import annotations

import numpy as np

from ..safety.gate import MODE_ACTIVE


def _first(mask: np.ndarray) -> int | None:
    idx = np.flatnonzero(mask)
    return int(idx[0]) if idx.size else None


_AXLE_WHEELS = {"front": ("FL", "FR"), "rear": ("RL", "RR")}


def traction_metrics(truth: dict, runtime: dict | None = None, slip_threshold: float = 0.1,
                     radius_m: float | None = None, driven_axles: tuple[str, ...] = ("front",)) -> dict:
    """Traction (mu-step) figures from the simulator's truth trace (and the runtime's trace).
    ``driven_axles``: "front" and/or "rear" (the vehicle's ``drives``).

    - t_low_mu_s: when the first driven wheel reaches a lower friction than at the start;
    - peak_driven_slip_after_drop: max slip ratio (paper definition) of the driven wheels from then on
      (the worst of them); peak_front_ / peak_rear_slip_after_drop: the front and the rear wheels' (an
      undriven axle's too, for comparison); peak_front_slip: the front wheels' over the whole run;
    - time_above_threshold_s: total time any driven wheel's slip exceeds ``slip_threshold``;
    - mean_motor_torque_Nm: mean actual torque of the (front or only) motor over the run;
    - distance_3s_m: distance travelled in the first 3 s;
    - t_torque_cut_s: start of the torque cut that meets the mu drop: the first tick after the
      last full-torque tick (request >= 90 % of the driver's demand) before t_low_mu_s, with
      the controller in charge (the pre-emptive controller cuts before t_low_mu_s; a cut during
      the launch that recovered before the drop does not count).
    """
    t = truth["t_s"]
    driven = [w for a in driven_axles for w in _AXLE_WHEELS[a]]
    mu_d = np.min([truth[f"mu_{w}"] for w in driven], axis=0)
    i_drop = _first(mu_d < mu_d[0] - 1e-6)
    slip_f = np.maximum(truth["slip_ratio_FL"], truth["slip_ratio_FR"])
    slip_r = np.maximum(truth["slip_ratio_RL"], truth["slip_ratio_RR"])
    slip_d = np.max([truth[f"slip_ratio_{w}"] for w in driven], axis=0)
    dt = float(t[1] - t[0]) if t.size > 1 else 0.0

    def after_drop(x):
        return float(x[i_drop:].max()) if i_drop is not None else float("nan")
    out = {
        "t_low_mu_s": float(t[i_drop]) if i_drop is not None else float("nan"),
        "peak_driven_slip_after_drop": after_drop(slip_d),
        "peak_front_slip": float(slip_f.max()),
        "peak_front_slip_after_drop": after_drop(slip_f),
        "peak_rear_slip_after_drop": after_drop(slip_r),
        "time_above_threshold_s": float((slip_d > slip_threshold).sum() * dt),
        "mean_motor_torque_Nm": float(truth["motor_torque_Nm"].mean()),
        "distance_3s_m": float(np.interp(min(3.0, t[-1]), t, truth["distance_m"]) - truth["distance_m"][0]),
        "distance_window_s": float(min(3.0, t[-1])),          # shorter than 3 s in a shorter run
        "final_speed_mps": float(truth["speed_mps"][-1]),
        "speed_at_drop_mps": float(truth["speed_mps"][i_drop]) if i_drop is not None else float("nan"),
    }
    if radius_m is not None:   # driven wheels' tangential speed peak [m/s]
        w = np.max([truth[f"wheel_speed_{n}_rad_s"] for n in driven], axis=0) * radius_m
        out["peak_driven_wheel_tangential_mps"] = float(w.max())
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
