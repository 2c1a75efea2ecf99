"""Wire a run into Rerun: what the runtime and the simulator log each tick, by the entity
naming convention of ``blueprint.py``. One recording (same recording id) holds both: the
runtime under ``runtime/``, the simulator's ground truth under ``truth/`` and ``world/``."""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import rerun as rr

from ..config.scenario import GPS_ORIGIN_DEG
from ..models.geo import local_to_latlon
from ..preview.friction import FrictionMap
from ..runtime.record import RecorderStatic, RecorderTick
from . import RecorderNaming, RerunSink, make_recorder, new_recording_id
from .blueprint import make_blueprint
from .horizon import curves_of, draw_axes, horizon_plots

WHEELS = ("FL", "FR", "RL", "RR")
DEG = 180.0 / math.pi


def alpha_R_rad(speed_mps: float, beta_rad: float, yaw_rate_rad_s: float, b_m: float) -> float:
    """Rear-axle slip angle [rad] from V, beta, yaw rate and CoG-to-rear-axle b (the plant's formula)."""
    vx, vy = speed_mps * math.cos(beta_rad), speed_mps * math.sin(beta_rad)
    return -math.atan2(vy - b_m * yaw_rate_rad_s, max(abs(vx), 0.1))


class RuntimeView:
    """Adapter the RuntimeNode calls: ``runtime_tick`` (with a ``RecorderTick``), ``text``, ``state``.

    static: what it needs of the interface (``RecorderStatic``; None: nothing, no status messages);
    kind: "traction" | "braking" (which prediction plots); vehicle: for the wheel radius, alpha_R (b) and
    the plot scales; track: maps the predicted positions S_n onto the top view (braking).
    The overview signals go out every tick; the diagnostic tabs (rx, tx, monitor, faults, solver
    info) every ``diag_every`` ticks, flags and counters also on any change; the predictions every
    ``pred_every`` ticks (the file stays small enough for a web viewer to load quickly)."""

    DISCRETE = ("runtime/monitor/", "runtime/est/valid/", "runtime/faults/")   # + the status messages (per run)

    def __init__(self, rec, static: RecorderStatic | None = None, *, wall_time: bool = False,
                 kind: str = "traction", vehicle=None, track=None, diag_every: int = 5, pred_every: int = 2):
        self.rec = rec
        self.static = static = static or RecorderStatic()
        self.radius_m = vehicle.wheel.radius_m if vehicle is not None else 1.0
        self.wall_time = wall_time      # real-time runs: samples also carry the wall clock
        self.kind = kind
        self.b_m = vehicle.chassis.cog_to_rear_axle_m if vehicle is not None else 1.0
        self.a_m = vehicle.chassis.cog_to_front_axle_m if vehicle is not None else 1.0
        self.rear_driven = vehicle is not None and "rear" in (d.axle for d in vehicle.drives)
        self.path = getattr(track, "path", None)
        self._plots = {p.key: p for p in horizon_plots(kind, vehicle)}
        self._axes_drawn = False
        self._t_prev: float | None = None
        self.diag_every, self.pred_every = max(1, int(diag_every)), max(1, int(pred_every))
        self._k = 0
        self._last_diag: dict[str, float] = {}
        # the status messages' flags are discrete too
        self._discrete = self.DISCRETE + tuple(f"runtime/tx/{n}/" for n in static.status_messages)

    def text(self, t_s, path, message, level="INFO"):
        self.rec.text(t_s, "runtime/log", message, level=level)

    def state(self, t_s, path, state):
        self.rec.state(t_s, "runtime/mode", state)

    def runtime_tick(self, tick: RecorderTick) -> None:
        """Log one tick: the estimates and requests from ``tick.row`` (the trace's record,
        ``runtime.record.COLUMNS``), timing, monitor and controller diagnostics from the rest of ``tick``."""
        R = self.radius_m
        t, row = tick.t_s, tick.row
        wall = time.time_ns() if self.wall_time else None
        v = {f"runtime/est/slip/{w}": row[f"slip_ratio_{w}"] for w in WHEELS}
        v["runtime/est/speed/V_mps"] = row["speed_mps"]
        for w in WHEELS:
            v[f"runtime/est/speed/wheel_{w}_mps"] = row[f"wheel_speed_{w}_rad_s"] * R
        v.update({"runtime/est/beta_deg": row["sideslip_rad"] * DEG,
                  "runtime/est/alpha_R_deg": DEG * alpha_R_rad(row["speed_mps"], row["sideslip_rad"],
                                                               row["yaw_rate_rad_s"], self.b_m),
                  "runtime/est/steer_deg": row["road_wheel_angle_rad"] * DEG,
                  "runtime/est/yaw_rate_rad_s": row["yaw_rate_rad_s"],
                  "runtime/est/S_m": row["distance_m"], "runtime/est/ax_mps2": row["ax_mps2"],
                  "runtime/est/ay_mps2": row["ay_mps2"],
                  "runtime/act/torque_driver_Nm": row["driver_torque_Nm"],
                  "runtime/act/torque_request_Nm": row["torque_request_Nm"],
                  "runtime/act/torque_actual_Nm": row["motor_torque_actual_Nm"],
                  "runtime/act/brake_request_bar": row["brake_request_bar"],
                  "runtime/act/brake_actual_bar": row["brake_pressure_actual_bar"],
                  "runtime/timing/solver_ms": 1e3 * tick.solver_time_s,      # wall clock: not in the trace
                  "runtime/nmpc/solver_status": row["solver_status"]})
        if math.isfinite(tick.slack_s):
            v["runtime/timing/slack_ms"] = 1e3 * tick.slack_s
        v["runtime/est/mu_onboard"] = row["mu_onboard"]       # the on-board estimate (estimation.friction)
        v["runtime/est/mu_current"] = row["mu_current"]       # what the controllers use (the truth in paper conditions)
        if tick.friction is not None:     # what the runtime's map says under its front axle (V2X / a priori)
            v["runtime/v2x/mu_front"] = tick.friction.mu_at1(row["distance_m"] + self.a_m)
            if self.rear_driven:          # ... and under its rear axle (a rear-driven car)
                v["runtime/v2x/mu_rear"] = tick.friction.mu_at1(row["distance_m"] - self.b_m)
        if "torque_request_rear_Nm" in row:   # awd: the rear motor
            v.update({"runtime/act/torque_driver_rear_Nm": row["driver_torque_rear_Nm"],
                      "runtime/act/torque_request_rear_Nm": row["torque_request_rear_Nm"],
                      "runtime/act/torque_actual_rear_Nm": row["motor_torque_rear_actual_Nm"]})
        d = self._diagnostics(tick)
        k, self._k = self._k, self._k + 1
        if k % self.diag_every == 0:
            v.update(d)
            self._last_diag = d
        else:
            last = self._last_diag
            changed = {key: val for key, val in d.items() if key.startswith(self._discrete) and last.get(key) != val}
            v.update(changed)
            last.update(changed)
        p = tick.prediction
        if p and "t_s" in p:
            self._prediction(t, p, tick.info, tick.driver_torque_Nm, v, wall, curves=k % self.pred_every == 0)
        self.rec.scalars(t, v, wall_time_ns=wall)
        if tick.prev_tick_exec_s is not None and self._t_prev is not None:   # the previous tick's execution time
            self.rec.scalars(self._t_prev, {"runtime/timing/tick_exec_ms": 1e3 * tick.prev_tick_exec_s},
                             wall_time_ns=wall)
        self._t_prev = t

    def _diagnostics(self, tick: RecorderTick) -> dict[str, float]:
        fr = tick.friction
        v = {"runtime/monitor/mode": float(tick.row["mode"]), "runtime/monitor/overruns": float(tick.overruns),
             "runtime/monitor/all_valid": float(tick.monitor_all_valid),
             "runtime/monitor/rejected": float(tick.monitor_rejected),
             "runtime/v2x/patches_known": float(len(fr.patches)) if fr is not None else 0.0}
        for name, h in tick.health.items():
            v[f"runtime/monitor/valid/{name}"] = float(h.valid)
        for name, count in tick.monitor_totals.items():
            v[f"runtime/monitor/count/{name}"] = float(count)
        for name, ok in tick.est_valid.items():
            v[f"runtime/est/valid/{name}"] = float(ok)
        ack = self.static.ack
        for msg, values in tick.last_tx.items():
            if msg != ack:
                for sig, val in values.items():
                    v[f"runtime/tx/{msg}/{sig}"] = float(val)
        for f, on in tick.faults.items():
            v[f"runtime/faults/{f}"] = float(on)
        for key, val in tick.info.items():
            if isinstance(val, (int, float)) and math.isfinite(val):
                v[f"runtime/nmpc/info/{key}"] = float(val)
        own = self.static.protection_signals
        for h in tick.health.values():
            skip = own.get(h.name, ())
            for sig, val in h.values.items():
                if sig not in skip:
                    v[f"runtime/rx/{h.name}/{sig}"] = float(val)
        return v

    def _prediction(self, t, p, info, driver_torque_Nm, v, wall, curves: bool = True) -> None:
        """Constraints now (scalars into ``v``), the curves over the horizon, the predicted path."""
        if "sigma_ref" in p:
            v["runtime/nmpc/sigma_ref"] = float(np.asarray(p["sigma_ref"]).ravel()[0])
        if "V_max_mps" in p:
            v["runtime/preview/v_max_mps"] = float(np.asarray(p["V_max_mps"]).ravel()[0])
        amax = info.get("alpha_R_max_rad")
        if isinstance(amax, (int, float)) and math.isfinite(amax):
            v["runtime/nmpc/limits/alpha_R_max_deg"] = amax * DEG
            v["runtime/nmpc/limits/alpha_R_min_deg"] = -amax * DEG
        if not curves:
            return
        curves = curves_of(self.kind, p, t, info, driver_torque_Nm)
        if not self._axes_drawn:
            self._draw_axes(float(np.asarray(p["t_s"]).ravel()[-1] - t))
        for key, cs in curves.items():
            if key in self._plots and cs:
                self.rec.curves(t, f"{self._plots[key].origin}/plot", cs, wall_time_ns=wall)
        if self.kind == "braking" and self.path is not None and "S_m" in p:
            S = np.clip(np.asarray(p["S_m"], dtype=float).ravel(), 0.0, self.path.length_m)
            x, y, _ = self.path.pose_at(S)
            self.rec.strip(t, "world/nmpc/path", np.column_stack([x, y, np.full(len(S), 0.3)]), wall_time_ns=wall)

    def _draw_axes(self, horizon_s: float) -> None:
        self._axes_drawn = True
        for plot in self._plots.values():
            draw_axes(self.rec, plot, horizon_s)
            for c in plot.curves:
                self.rec.static(f"{plot.origin}/plot/{c.name}",
                                rr.LineStrips2D.from_fields(colors=[c.color], radii=[rr.Radius.ui_points(c.width)],
                                                            draw_order=c.draw_order))
        self.rec.static("world/nmpc/path", rr.LineStrips3D.from_fields(colors=[(40, 110, 230)], radii=[0.25]))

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

    def truth_tick(self, t, row) -> None:
        """Log tick ``t`` [s] of the simulator from its trace row (the columns of truth_trace.arrows)."""
        R = self.radius_m
        v = {f"truth/slip/{w}": row[f"slip_ratio_{w}"] for w in WHEELS}
        v["truth/speed/V_mps"] = row["speed_mps"]
        for w in WHEELS:
            v[f"truth/speed/wheel_{w}_mps"] = row[f"wheel_speed_{w}_rad_s"] * R
            v[f"truth/mu/{w}"] = row[f"mu_{w}"]
        v.update({"truth/beta_deg": row["sideslip_rad"] * DEG,
                  "truth/alpha_R_deg": row["rear_axle_slip_angle_rad"] * DEG,
                  "truth/steer_deg": row.get("road_wheel_angle_rad", math.nan) * DEG,
                  "truth/yaw_rate_rad_s": row["yaw_rate_rad_s"], "truth/S_m": row["distance_m"],
                  "truth/act/torque_actual_Nm": row["motor_torque_Nm"],
                  "truth/act/brake_pressure_bar": row["brake_pressure_bar"],
                  "truth/act/torque_applied_request_Nm": row["torque_applied_request_Nm"],
                  "truth/lateral_error_m": row["lateral_error_m"]})
        self.rec.scalars(t, v)
        x, y = row["x_m"], row["y_m"]
        self.rec.pose(t, "world/car", x, y, row["yaw_rad"], self.length_m, self.width_m)
        if self._k % 10 == 0:
            lat, lon = local_to_latlon(x, y, self.lat0, self.lon0)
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
    ss = np.arange(0.0, path.length_m, 0.5)
    x, y, _ = path.pose_at(ss)
    rec.geometry_static("world/friction", strips=[np.column_stack([x, y])],
                        mu=FrictionMap(list(friction_segments)).mu_at(ss), width_m=1.0)


@dataclass(frozen=True)
class RecordingOptions:
    """How ``make_recorders`` records a run (see there): role, recording id, real time, GPS origin."""
    role: str = "both"
    recording_id: str | None = None
    realtime: bool = False
    gps_origin_deg: tuple[float, float] | None = None


def make_recorders(rerun: str, out_dir: Path, sc, vehicle, track, controller: str, *,
                   interface=None, options: RecordingOptions | None = None):
    """(runtime adapter, truth adapter, .rrd path or None) for the sink spec ``rerun``.

    ``interface``: the runtime's interface (what its view shows of it, ``RecorderStatic``; for the roles
    with a runtime). ``options`` (``RecordingOptions``): ``role``: "both" (one process: one recorder
    shared), "runtime" (``hil run``) or "truth" (``hil sim``); two processes join one recording by
    passing the same ``recording_id`` (and the sim connecting to the runtime's served URL, or saving
    its own file to merge with ``rerun rrd merge``).  "save" and "serve" (unless "serve ... nosave") write
    ``out_dir/recording.rrd`` (``truth.rrd`` for role "truth"), optimised when the recorder closes.
    Samples carry ``sim_time``; real-time runs also ``wall_time``. ``gps_origin_deg``: (lat, lon) of the
    local frame the truth's map positions are drawn in (the simulated GPS's; the caller knows it).
    """
    opt = options or RecordingOptions()
    role, realtime = opt.role, opt.realtime
    spec = rerun.strip()
    default_path = Path(out_dir) / ("recording.rrd" if role != "truth" else "truth.rrd")
    if spec == "save":
        spec = f"save {default_path}"
    sink = RerunSink.parse(spec)
    if sink.kind == "serve" and not sink.path and not sink.no_save:
        sink = replace(sink, path=str(default_path))
    rid = opt.recording_id or new_recording_id()
    kind = sc.kind if sc.kind in ("traction", "braking") else "traction"
    blueprint = None
    if role != "truth":
        blueprint = make_blueprint(kind, controller=controller, realtime=realtime, vehicle=vehicle,
                                   course_eye=_course_eye(track))
    naming = RecorderNaming(recording_name=f"{sc.name} {controller}", wall_timeline="wall_time" if realtime else None)
    rec = make_recorder(sink, recording_id=rid, naming=naming, blueprint=blueprint)
    rt = truth = None
    if role in ("both", "truth"):
        draw_track(rec, track, list(sc.friction.segments))
        lat0, lon0 = opt.gps_origin_deg or GPS_ORIGIN_DEG
        ch = vehicle.chassis
        truth = TruthView(_Shared(rec) if role == "both" else rec, vehicle.wheel.radius_m,
                          ch.length_m, ch.width_m, lat0, lon0)
    if role in ("both", "runtime"):
        style_series(rec)
        static = RecorderStatic.of(interface) if interface is not None else None
        rt = RuntimeView(rec, static, wall_time=realtime, kind=kind, vehicle=vehicle, track=track)
    return rt, truth, getattr(rec, "file_path", None)


# (entity, legend name, colour, width [ui points]): estimates strong, truth light and thin
_EST_A, _EST_B, _TRUTH_A, _TRUTH_B = (40, 110, 230), (240, 140, 20), (130, 175, 245), (250, 195, 120)
_LIMIT, _DRIVER, _REQ = (220, 40, 40), (120, 120, 120), (40, 160, 70)
SERIES_STYLES = [
    ("runtime/est/slip/FL", "FL estimate", _EST_A, 2.0), ("runtime/est/slip/FR", "FR estimate", _EST_B, 2.0),
    ("truth/slip/FL", "FL truth", _TRUTH_A, 1.0), ("truth/slip/FR", "FR truth", _TRUTH_B, 1.0),
    ("runtime/nmpc/sigma_ref", "sigma_ref (NMPC)", _LIMIT, 1.5),
    ("runtime/est/speed/V_mps", "V estimate", _EST_A, 2.0), ("truth/speed/V_mps", "V truth", _TRUTH_A, 1.0),
    ("runtime/est/speed/wheel_FL_mps", "wheel FL", _EST_B, 1.5),
    ("runtime/est/speed/wheel_FR_mps", "wheel FR", (150, 90, 200), 1.5),
    ("runtime/preview/v_max_mps", "V_max", _LIMIT, 1.5),
    ("runtime/est/alpha_R_deg", "alpha_R estimate", _EST_A, 2.0), ("truth/alpha_R_deg", "alpha_R truth", _TRUTH_A, 1.0),
    ("runtime/nmpc/limits/alpha_R_max_deg", "+alpha_R,max", _LIMIT, 1.5),
    ("runtime/nmpc/limits/alpha_R_min_deg", "-alpha_R,max", _LIMIT, 1.5),
    ("runtime/est/beta_deg", "beta estimate", _EST_A, 2.0), ("truth/beta_deg", "beta truth", _TRUTH_A, 1.0),
    ("runtime/est/steer_deg", "steering estimate", _EST_B, 2.0), ("truth/steer_deg", "steering truth", _TRUTH_B, 1.0),
    ("runtime/act/torque_driver_Nm", "driver", _DRIVER, 1.5), ("runtime/act/torque_request_Nm", "request", _REQ, 2.0),
    ("runtime/act/torque_actual_Nm", "actual (measured)", _EST_A, 2.0),
    ("truth/act/torque_actual_Nm", "actual (truth)", _TRUTH_A, 1.0),
    ("runtime/act/brake_request_bar", "request", _REQ, 2.0),
    ("runtime/act/brake_actual_bar", "actual (measured)", _EST_A, 2.0),
    ("truth/act/brake_pressure_bar", "actual (truth)", _TRUTH_A, 1.0),
    ("runtime/timing/solver_ms", "solver", _EST_A, 1.5), ("runtime/timing/tick_exec_ms", "tick execution", _EST_B, 1.0),
    ("runtime/timing/slack_ms", "slack", _REQ, 1.0),
    ("runtime/v2x/mu_front", "V2X map at the front axle (runtime)", _EST_A, 2.0),
    ("runtime/est/mu_onboard", "on-board estimate, driven wheels (runtime)", _EST_B, 2.0),
    ("runtime/est/mu_current", "current mu the controller uses (runtime)", _REQ, 1.5),
    ("truth/mu/FL", "road FL (truth)", _TRUTH_A, 1.0), ("truth/mu/FR", "road FR (truth)", _TRUTH_B, 1.0),
    # the rear wheels and the rear motor (rear-driven and awd cars)
    ("runtime/est/slip/RL", "RL estimate", (20, 150, 120), 2.0),
    ("runtime/est/slip/RR", "RR estimate", (200, 60, 140), 2.0),
    ("truth/slip/RL", "RL truth", (120, 210, 180), 1.0), ("truth/slip/RR", "RR truth", (235, 150, 200), 1.0),
    ("runtime/est/speed/wheel_RL_mps", "wheel RL", (20, 150, 120), 1.5),
    ("runtime/est/speed/wheel_RR_mps", "wheel RR", (200, 60, 140), 1.5),
    ("runtime/v2x/mu_rear", "V2X map at the rear axle (runtime)", (20, 150, 120), 2.0),
    ("truth/mu/RL", "road RL (truth)", (120, 210, 180), 1.0), ("truth/mu/RR", "road RR (truth)", (235, 150, 200), 1.0),
    ("runtime/act/torque_driver_rear_Nm", "driver rear", (170, 170, 170), 1.5),
    ("runtime/act/torque_request_rear_Nm", "request rear", (120, 200, 60), 2.0),
    ("runtime/act/torque_actual_rear_Nm", "actual rear (measured)", (20, 150, 120), 2.0),
]


def style_series(rec) -> None:
    """Static names, colours and widths of the time series the blueprints show."""
    for path, name, color, width in SERIES_STYLES:
        rec.series_style(path, name=name, color=color, width=width)


def _course_eye(track) -> tuple[list[float], list[float]] | None:
    """(eye position, look target) [m] over the middle of the track, high enough to see all of it."""
    path = getattr(track, "path", None)
    if path is None:
        return None
    x, y, _ = path.pose_at(np.linspace(0.0, path.length_m, 200))
    cx, cy = float(x.min() + x.max()) / 2, float(y.min() + y.max()) / 2
    span = max(float(x.max() - x.min()), 1.6 * float(y.max() - y.min()), 20.0)
    return [cx - 0.01 * span, cy, 1.05 * span], [cx, cy, 0.0]


class _Shared:
    """The same recorder used by two adapters: only the runtime's adapter closes it."""

    def __init__(self, rec):
        self._rec = rec

    def __getattr__(self, name):
        return getattr(self._rec, name)

    def close(self):
        pass
