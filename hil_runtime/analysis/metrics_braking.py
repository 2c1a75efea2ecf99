"""Braking-scenario metrics (U-turn, ISO 3888-2) from the simulator truth and the runtime trace.

The "course" is the arc of the U-turn (markers arc_start..arc_end) or the ISO course
(course_start..course_end, X = 0..61 m). Speeds in m/s (and km/h), angles in deg, distances s
along the track path [m] (truth path_s_m). The speed limit V_max(16) is evaluated on the truth
trajectory with the curvature of the path at the car's s, the scenario's road friction and F_s of
the dt_nmpc config (+ scenario overrides), so passive and dt_nmpc runs are judged alike.
"""
from __future__ import annotations

import math

import numpy as np

from ..paths import resolve_config
from ..preview.friction import FrictionMap
from ..safety.gate import MODE_ACTIVE
from ..track.judge import judge


def course_range(track) -> tuple[float, float]:
    """(start, end) s of the part that matters: the U-turn arc or the ISO course [m]."""
    mk = track.markers
    if "arc_start" in mk:
        return float(mk["arc_start"]), float(mk["arc_end"])
    if "course_start" in mk:
        return float(mk["course_start"]), float(mk["course_end"])
    return 0.0, float(track.path.length_m)


def _dt_nmpc_speed_limit(track, s, sc):
    """(dt_nmpc config, V_max(V_veh_max) along s); a bad dt_nmpc config or override raises (it names the file)."""
    from ..control.braking import load_braking_config, speed_limit_mps  # deferred: the braking NMPC (~110 ms)
    over = {k: v for k, v in (sc.controller_overrides or {}).items()
            if k in ("safety_factor", "V_veh_max_mps", "curvature_floor_1pm")}
    cfg = load_braking_config(resolve_config("dt_nmpc", "controllers"), **over)
    mu = FrictionMap(list(sc.friction.segments)).mu_at(s)
    return cfg, (lambda vmax_veh: speed_limit_mps(track.path.curvature_at(s), mu, cfg.safety_factor, vmax_veh,
                                                 cfg.curvature_floor_1pm))


def intervention_mask(rt: dict, brake_bar_per_pct: float, margin_Nm: float = 1.0) -> np.ndarray:
    """Ticks where the runtime (in ACTIVE mode) requests less torque than the driver or more brake."""
    drv_p = rt["driver_brake_pedal_pct"] * brake_bar_per_pct
    active = rt["mode"] == MODE_ACTIVE
    less_torque = rt["torque_request_Nm"] < rt["driver_torque_Nm"] - margin_Nm
    return active & ((rt["brake_request_bar"] > drv_p + 0.05) | less_torque)


def braking_metrics(truth: dict, rt: dict, track, vehicle, sc, margin_Nm: float = 1.0) -> dict:
    s = np.asarray(truth["path_s_m"], float)
    V = np.asarray(truth["speed_mps"], float)
    s0, s1 = course_range(track)
    in_course = (s >= s0) & (s <= s1)
    i_entry = int(np.argmax(s >= s0)) if np.any(s >= s0) else None
    ch = vehicle.chassis
    length = ch.length_m
    jr = judge(track, truth["x_m"], truth["y_m"], truth["yaw_rad"], length, ch.width_m,
               ref_to_front_m=None)   # mid-length, as the ISO reference line (track builder) assumes
    out = {
        "course_start_s_m": s0, "course_end_s_m": s1,
        "entry_speed_mps": float(V[i_entry]) if i_entry is not None else float("nan"),
        "max_abs_beta_deg": float(np.degrees(np.abs(truth["sideslip_rad"]).max())),
        "max_abs_alpha_R_deg": float(np.degrees(np.abs(truth["rear_axle_slip_angle_rad"]).max())),
        "max_abs_beta_course_deg": (float(np.degrees(np.abs(truth["sideslip_rad"][in_course]).max()))
                                    if in_course.any() else float("nan")),
        "cones_hit": int(jr.cones_hit),
        "left_lane": bool(jr.left_lane),
        "max_outside_lane_m": float(jr.max_outside_m),
        "max_lateral_deviation_m": float(jr.max_lateral_deviation_m),
        "max_lateral_deviation_s_m": float(jr.max_lateral_deviation_s_m),
        "max_speed_course_mps": float(V[in_course].max()) if in_course.any() else float("nan"),
        "min_speed_course_mps": float(V[in_course].min()) if in_course.any() else float("nan"),
        "final_s_m": float(s[-1]),
    }
    out["entry_speed_kph"] = out["entry_speed_mps"] * 3.6
    out["max_speed_course_kph"] = out["max_speed_course_mps"] * 3.6
    # intervention onset / release, on the truth s of the same tick
    onset = release = float("nan")
    if rt is not None and "torque_request_Nm" in rt and len(rt["t_s"]):
        mask = intervention_mask(rt, vehicle.brakes.max_pressure_bar / 100.0, margin_Nm)
        ticks = np.asarray(rt["tick"], int)
        s_of_tick = np.interp(ticks, np.asarray(truth["tick"], float), s)
        if mask.any():
            idx = np.flatnonzero(mask)
            onset, release = float(s_of_tick[idx[0]]), float(s_of_tick[idx[-1]])
        out["max_brake_request_bar"] = float(np.nanmax(rt["brake_request_bar"]))
        out["intervention_time_s"] = float(mask.sum() * sc.tick_s)
    out["intervention_onset_s_m"], out["intervention_release_s_m"] = onset, release
    # V vs V_max (16) over the course
    cfg, vmax_fn = _dt_nmpc_speed_limit(track, s, sc)
    if in_course.any():
        vmax = vmax_fn(cfg.V_veh_max_mps or vehicle.max_speed_mps)
        out["max_V_minus_Vmax_course_mps"] = float((V - vmax)[in_course].max())
        out["min_Vmax_course_mps"] = float(vmax[in_course].min())
    else:
        out["max_V_minus_Vmax_course_mps"] = out["min_Vmax_course_mps"] = float("nan")
    return {k: (v if not (isinstance(v, float) and math.isnan(v)) else float("nan")) for k, v in out.items()}


__all__ = ["braking_metrics", "course_range", "intervention_mask"]
