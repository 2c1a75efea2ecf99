"""Wire a run into Rerun: what the runtime and the simulator log each tick, by the entity
naming convention of ``blueprint.py``. One recording (same recording id) holds both: the
runtime under ``runtime/``, the simulator's ground truth under ``truth/`` and ``world/``."""
from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from . import RerunSink, make_recorder, new_recording_id

WHEELS = ("FL", "FR", "RL", "RR")


class RuntimeView:
    """Adapter the RuntimeNode calls: ``runtime_tick``, ``text``, ``state``."""

    def __init__(self, rec, radius_m: float, wall_time: bool = False):
        self.rec = rec
        self.radius_m = radius_m
        self.wall_time = wall_time      # real-time runs: samples also carry the wall clock

    def text(self, t_s, path, message, level="INFO"):
        self.rec.text(t_s, "runtime/log", message, level=level)

    def state(self, t_s, path, state):
        self.rec.state(t_s, "runtime/mode", state)

    def runtime_tick(self, node, t, est, driver, out, res, row) -> None:
        R = self.radius_m
        v = {f"runtime/est/slip/{w}": est.slip_ratio[i] for i, w in enumerate(WHEELS)}
        v["runtime/est/speed/V_mps"] = est.speed_mps
        for i, w in enumerate(WHEELS):
            v[f"runtime/est/speed/wheel_{w}_mps"] = est.wheel_speed_rad_s[i] * R
        v.update({"runtime/est/beta_rad": est.sideslip_rad, "runtime/est/yaw_rate_rad_s": est.yaw_rate_rad_s,
                  "runtime/est/S_m": est.distance_m, "runtime/est/ax_mps2": est.ax_mps2,
                  "runtime/est/ay_mps2": est.ay_mps2,
                  "runtime/act/torque_driver_Nm": driver.motor_torque_Nm,
                  "runtime/act/torque_request_Nm": res.motor_torque_Nm,
                  "runtime/act/torque_actual_Nm": est.motor_torque_Nm,
                  "runtime/act/brake_pressure_bar": res.brake_pressure_bar,
                  "runtime/timing/solver_ms": 1e3 * node.solver_time_s,
                  "runtime/nmpc/solver_status": out.solver_status,
                  "runtime/monitor/all_valid": float(node.monitor.all_valid),
                  "runtime/monitor/rejected": float(node.monitor.rejected)})
        for name, h in node.monitor.health.items():
            v[f"runtime/monitor/valid/{name}"] = float(h.valid)
        for name, count in node.monitor.totals().items():
            v[f"runtime/monitor/count/{name}"] = float(count)
        for name, ok in est.valid.items():
            v[f"runtime/est/valid/{name}"] = float(ok)
        for msg, values in node.last_tx.items():
            if msg != "RUNTIME_ACK":
                for sig, val in values.items():
                    v[f"runtime/tx/{msg}/{sig}"] = float(val)
        v["runtime/timing/overruns"] = float(node.overrun_count)
        v["runtime/timing/mode"] = float(res.mode)
        if node.tick_exec:
            v["runtime/timing/tick_exec_ms"] = 1e3 * node.tick_exec[-1]
        if math.isfinite(node.last_slack_s):
            v["runtime/timing/slack_ms"] = 1e3 * node.last_slack_s
        for f, on in res.faults.items():
            v[f"runtime/faults/{f}"] = float(on)
        for key, val in out.info.items():
            if isinstance(val, (int, float)) and math.isfinite(val):
                v[f"runtime/nmpc/info/{key}"] = float(val)
        if node.monitor.health["WHEEL_SPEEDS_FRONT"].values:
            for h in node.monitor.health.values():
                for sig, val in h.values.items():
                    if sig not in ("CRC", "Counter"):
                        v[f"runtime/rx/{h.name}/{sig}"] = float(val)
        wall = time.time_ns() if self.wall_time else None
        self.rec.scalars(t, v, wall_time_ns=wall)
        p = out.prediction
        if p and "t_s" in p:
            x = np.asarray(p["t_s"], dtype=float)
            for key, arr in p.items():
                arr = np.asarray(arr, dtype=float)
                if key == "t_s" or arr.ndim != 1 or arr.size == 0:
                    continue
                if key in ("mu_preview", "V_max_mps", "curvature_1pm"):
                    target = {"mu_preview": "runtime/preview/mu", "V_max_mps": "runtime/preview/v_max_mps",
                              "curvature_1pm": "runtime/preview/curvature_1pm"}[key]
                    self.rec.series(t, target, x[:arr.size], {"ahead": arr})
                else:
                    self.rec.series(t, f"runtime/nmpc/pred/{key}", x[:arr.size], {"pred": arr})

    def close(self):
        self.rec.close()


class TruthView:
    """Adapter the SimEcu calls: ``truth_tick``."""

    def __init__(self, rec, radius_m: float, length_m: float, width_m: float, lat0: float, lon0: float):
        self.rec, self.radius_m, self.length_m, self.width_m = rec, radius_m, length_m, width_m
        self.lat0, self.lon0 = lat0, lon0
        self._k = 0

    def text(self, t_s, path, message, level="WARN"):
        self.rec.text(t_s, "truth/log", message, level=level)

    def truth_tick(self, t, tr, row) -> None:
        R = self.radius_m
        v = {f"truth/slip/{w}": tr.slip_ratio[i] for i, w in enumerate(WHEELS)}
        v["truth/speed/V_mps"] = tr.speed_mps
        for i, w in enumerate(WHEELS):
            v[f"truth/speed/wheel_{w}_mps"] = tr.wheel_speed_rad_s[i] * R
            v[f"truth/mu/{w}"] = tr.mu[i]
        v.update({"truth/beta_rad": tr.sideslip_rad, "truth/alpha_R_rad": row["rear_axle_slip_angle_rad"],
                  "truth/yaw_rate_rad_s": tr.yaw_rate_rad_s, "truth/S_m": tr.distance_m,
                  "truth/act/torque_actual_Nm": tr.motor_torque_Nm,
                  "truth/act/brake_pressure_bar": tr.brake_pressure_bar,
                  "truth/act/torque_applied_request_Nm": row["torque_applied_request_Nm"],
                  "truth/lateral_error_m": row["lateral_error_m"]})
        self.rec.scalars(t, v)
        self.rec.pose(t, "world/car", tr.x_m, tr.y_m, tr.yaw_rad, self.length_m, self.width_m)
        if self._k % 10 == 0:
            from ..estimation.estimator import local_to_latlon
            lat, lon = local_to_latlon(tr.x_m, tr.y_m, self.lat0, self.lon0)
            self.rec.gps(t, "gps/car", lat, lon)
        self._k += 1

    def close(self):
        self.rec.close()


def draw_track(rec, track, friction_segments) -> None:
    left, right = track.lane_limit_polylines()
    strips = [np.asarray(s) for s in left + right]
    if strips:
        rec.geometry_static("world/track/lanes", strips=strips, color=(200, 200, 200), width_m=0.05)
    path = track.path
    centre = np.column_stack([path.x_m, path.y_m])
    rec.geometry_static("world/track/path", strips=[centre], color=(80, 160, 80), width_m=0.04)
    if track.cones_xy.size:
        rec.geometry_static("world/cones", points=track.cones_xy, color=(255, 140, 0), radius_m=0.15)
    from ..preview.friction import FrictionMap
    ss = np.arange(0.0, path.length_m, 0.5)
    x, y, _ = path.pose_at(ss)
    rec.geometry_static("world/friction", strips=[np.column_stack([x, y])],
                        mu=FrictionMap(list(friction_segments)).mu_at(ss), width_m=1.0)


def make_recorders(rerun: str, out_dir: Path, sc, vehicle, track, controller: str, *,
                   role: str = "both", recording_id: str | None = None, realtime: bool = False):
    """(runtime adapter, truth adapter, .rrd path or None) for the sink spec ``rerun``.

    ``role``: "both" (one process: one recorder shared), "runtime" (``hil run``) or "truth"
    (``hil sim``); two processes join one recording by passing the same ``recording_id``
    (and the sim connecting to the runtime's served URL, or saving its own file to merge with
    ``rerun rrd merge``).
    """
    spec = rerun.strip()
    if spec == "save":
        spec = f"save {Path(out_dir) / ('recording.rrd' if role != 'truth' else 'truth.rrd')}"
    sink = RerunSink.parse(spec)
    rid = recording_id or new_recording_id()
    kind = sc.kind if sc.kind in ("traction", "braking") else "traction"
    rec = make_recorder(sink, recording_id=rid, blueprint=kind if role != "truth" else None,
                        recording_name=f"{sc.name} {controller}")
    rt = truth = None
    if role in ("both", "truth"):
        draw_track(rec, track, list(sc.friction.segments))
        lat0, lon0 = 51.2426, -0.5895
        if sc.sensors:
            from ..config.loader import from_dict
            from sim_ecu.sensors import SensorConfig
            c = from_dict(SensorConfig, sc.sensors, source=sc.source, path="sensors")
            lat0, lon0 = c.gps_origin_lat_deg, c.gps_origin_lon_deg
        ch = vehicle.chassis
        truth = TruthView(_Shared(rec) if role == "both" else rec, vehicle.wheel.radius_m,
                          ch.wheelbase_m + 1.2, ch.width_m, lat0, lon0)
    if role in ("both", "runtime"):
        rt = RuntimeView(rec, vehicle.wheel.radius_m, wall_time=realtime)
    path = getattr(sink, "path", None)
    return rt, truth, Path(path) if sink.kind == "save" and path else None


class _Shared:
    """The same recorder used by two adapters: only the runtime's adapter closes it."""

    def __init__(self, rec):
        self._rec = rec

    def __getattr__(self, name):
        return getattr(self._rec, name)

    def close(self):
        pass
