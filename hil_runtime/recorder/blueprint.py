"""Default Rerun blueprints (rerun.blueprint, sdk 0.46): "traction" and "braking" layouts.

They open on the ``sim_time`` timeline (seconds of the run). Every view lists the entities
``session.py`` logs (tested against recordings of both scenario kinds); pass
``contents={view_key: [filter, ...]}`` to make_blueprint to change a view's entity filters
("+ /a/b/**" includes a subtree).  The NMPC views exist only for NMPC controllers.

Entity naming convention (what the runtime and the sim log):
  runtime/rx/<MESSAGE>/<Signal>     every decoded rx signal        (scalars)
  runtime/tx/<MESSAGE>/<Signal>     every tx request               (scalars)
  runtime/est/slip/{FL,FR,RL,RR}    slip ratio estimate [-]
  runtime/est/speed/{V_mps,wheel_FL_mps,...}  vehicle and wheel tangential speed [m/s]
  runtime/est/{beta_deg,alpha_R_deg,steer_deg}  sideslip, rear-axle slip angle, road-wheel angle [deg]
  runtime/act/{torque_driver_Nm,torque_request_Nm,torque_actual_Nm,brake_request_bar,brake_actual_bar}
  runtime/preview/v_max_mps         V_max at the car (dt_nmpc)       [m/s]
  runtime/nmpc/{sigma_ref, limits/alpha_R_max_deg, limits/alpha_R_min_deg}  constraints now
  runtime/nmpc/pred/<plot>/...      predicted curves over the horizon (see horizon.py)
  runtime/timing/{solver_ms,tick_exec_ms,slack_ms}  (slack: real time only)
  runtime/v2x/{mu_front,patches_known}  the runtime's map at its front axle [-], V2X patches it holds
  runtime/est/{mu_onboard,mu_current}   on-board friction estimate; the mu the controllers use [-]
  runtime/mode                      controller / safety mode        (state)
  runtime/log, truth/log            fault and safety events         (text)
  truth/...                         the sim's ground truth, same sub-names as runtime/est
  world/...                         top view, x forward y left (ISO 8855), z up: world/track/*,
                                    world/cones, world/friction, world/car (+ body, heading),
                                    world/car_trail, world/nmpc/path (predicted positions)
  gps/...                           GeoPoints (lat/lon) for the map view
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import rerun.blueprint as rrb

from .horizon import HorizonPlot, horizon_plots, view_bounds

BLUEPRINT_KINDS = ("traction", "braking")
TIMELINE = "sim_time"

_E, _T = "/runtime/est", "/truth"
_TIMING = ["+ /runtime/timing/solver_ms", "+ /runtime/timing/tick_exec_ms"]

TRACTION_CONTENTS: dict[str, list[str]] = {
    "slip": [f"+ {_E}/slip/FL", f"+ {_E}/slip/FR", f"+ {_T}/slip/FL", f"+ {_T}/slip/FR"],
    "speeds": [f"+ {_E}/speed/V_mps", f"+ {_E}/speed/wheel_FL_mps", f"+ {_E}/speed/wheel_FR_mps",
               f"+ {_T}/speed/V_mps"],
    "torque": ["+ /runtime/act/torque_driver_Nm", "+ /runtime/act/torque_request_Nm",
               "+ /runtime/act/torque_actual_Nm", f"+ {_T}/act/torque_actual_Nm"],
    "timing": list(_TIMING),
    "friction": ["+ /runtime/v2x/mu_front", f"+ {_E}/mu_onboard", f"+ {_E}/mu_current", f"+ {_T}/mu/FL",
                 f"+ {_T}/mu/FR"],
}

BRAKING_CONTENTS: dict[str, list[str]] = {
    "top_view": ["+ /world/**"],
    "speed": [f"+ {_E}/speed/V_mps", f"+ {_T}/speed/V_mps"],
    "alpha_R": [f"+ {_E}/alpha_R_deg", f"+ {_T}/alpha_R_deg"],
    "beta": [f"+ {_E}/beta_deg", f"+ {_T}/beta_deg", f"+ {_E}/steer_deg", f"+ {_T}/steer_deg"],
    "torque": ["+ /runtime/act/torque_driver_Nm", "+ /runtime/act/torque_request_Nm",
               "+ /runtime/act/torque_actual_Nm"],
    "brake": ["+ /runtime/act/brake_request_bar", "+ /runtime/act/brake_actual_bar", f"+ {_T}/act/brake_pressure_bar"],
    "timing": list(_TIMING),
    "map": ["+ /gps/**"],
    "friction": ["+ /runtime/v2x/mu_front", f"+ {_E}/mu_onboard", f"+ {_E}/mu_current", f"+ {_T}/mu/FL",
                 f"+ {_T}/mu/FR"],
}

_NMPC_EXTRA: dict[str, dict[str, list[str]]] = {
    "traction": {"slip": ["+ /runtime/nmpc/sigma_ref"]},
    "braking": {"speed": ["+ /runtime/preview/v_max_mps"],
                "alpha_R": ["+ /runtime/nmpc/limits/alpha_R_max_deg", "+ /runtime/nmpc/limits/alpha_R_min_deg"]},
}

_COMMON_CONTENTS: dict[str, list[str]] = {
    "log": ["+ /**"],                  # every text log (runtime and truth)
    "mode": ["+ /runtime/mode"],
    "rx": ["+ /runtime/rx/**"],
    "tx": ["+ /runtime/tx/**"],
    "est": [f"+ {_E}/**", f"+ {_T}/**"],
    "monitor": ["+ /runtime/monitor/**", "+ /runtime/faults/**"],
}


def _ts(name: str, contents: list[str], y_range: tuple[float, float] | None = None,
        legend: str = "LeftTop") -> rrb.TimeSeriesView:
    axis = rrb.ScalarAxis(range=y_range, zoom_lock=False) if y_range else None
    return rrb.TimeSeriesView(name=name, origin="/", contents=contents, axis_y=axis,
                              plot_legend=rrb.PlotLegend(corner=legend))


def _plot(p: HorizonPlot) -> rrb.Spatial2DView:
    x, y = view_bounds(p)
    return rrb.Spatial2DView(name=p.title, origin=f"/{p.origin}", contents="$origin/**",
                             visual_bounds=rrb.VisualBounds2D(x_range=x, y_range=y))


def _common_tabs(c: Mapping[str, list[str]]) -> list:
    return [_ts("rx signals", c["rx"]), _ts("tx requests", c["tx"]), _ts("estimate vs truth", c["est"]),
            _ts("receive monitor and faults", c["monitor"])]


def _events(c: Mapping[str, list[str]], timing_title: str) -> rrb.Vertical:
    return rrb.Vertical(
        _ts(timing_title, c["timing"]),
        rrb.StateTimelineView(name="mode", origin="/", contents=c["mode"]),
        rrb.TextLogView(name="events", origin="/", contents=c["log"], columns=rrb.archetypes.TextLogColumns(
            text_log_columns=[rrb.encodings.TextLogColumn(k) for k in ("LogLevel", "Body", "EntityPath")])),
        row_shares=[2, 1.5, 2],
    )


def _timing_title(realtime: bool) -> str:
    return "solver, tick, slack [ms]" if realtime else "solver + tick time [ms]"


def driven_wheel_names(vehicle) -> tuple[str, ...]:
    """The driven wheels' names (FL FR, RL RR or all four); no vehicle: the front pair."""
    wheels = vehicle.driven_wheels if vehicle is not None else (0, 1)
    return tuple(("FL", "FR", "RL", "RR")[i] for i in wheels)


def _driven_contents(wheels: tuple[str, ...], rear_motor: bool) -> dict[str, list[str]]:
    """The traction views' contents for the driven wheels (and an awd car's rear motor)."""
    rear = any(w[0] == "R" for w in wheels)
    front = any(w[0] == "F" for w in wheels)
    out = {"slip": [f"+ {p}/slip/{w}" for p in (_E, _T) for w in wheels],
           "speeds": [f"+ {_E}/speed/V_mps", *[f"+ {_E}/speed/wheel_{w}_mps" for w in wheels], f"+ {_T}/speed/V_mps"],
           "friction": (["+ /runtime/v2x/mu_front"] if front else []) + (["+ /runtime/v2x/mu_rear"] if rear else [])
           + [f"+ {_E}/mu_onboard", f"+ {_E}/mu_current"] + [f"+ {_T}/mu/{w}" for w in wheels]}
    if rear_motor:
        out["torque"] = TRACTION_CONTENTS["torque"] + ["+ /runtime/act/torque_driver_rear_Nm",
                                                       "+ /runtime/act/torque_request_rear_Nm",
                                                       "+ /runtime/act/torque_actual_rear_Nm"]
    return out


def _axle_words(wheels: tuple[str, ...]) -> str:
    return "driven-wheel" if len(wheels) == 4 else ("rear" if wheels[0][0] == "R" else "front")


def _traction(c: Mapping[str, list[str]], plots, realtime: bool, passive: bool,
              wheels: tuple[str, ...] = ("FL", "FR")) -> list:
    slip_range = (-0.05, 1.0) if passive else (-0.05, 0.3)
    axle = _axle_words(wheels)
    where = "both axles" if len(wheels) == 4 else f"the {axle} axle"
    left = rrb.Vertical(
        _ts(f"{axle} slip ratio {'/'.join(wheels)}: estimate vs truth [-]", c["slip"], slip_range, "RightTop"),
        _ts(f"{'driven' if len(wheels) == 4 else axle} wheel tangential speed vs vehicle speed [m/s]", c["speeds"]),
        _ts("motor torque: driver / request / actual [Nm]", c["torque"], legend="RightTop"),
        _ts(f"mu at {where}: V2X map, on-board estimate vs road [-]", c["friction"], (0.0, 1.2), "RightTop"),
    )
    right = [_plot(p) for p in plots] + [_events(c, _timing_title(realtime))]
    overview = rrb.Horizontal(left, rrb.Vertical(*right, row_shares=[3] * len(plots) + [6]),
                              column_shares=[3, 2], name="traction")
    return [overview]


def _braking(c: Mapping[str, list[str]], plots, realtime: bool, course_eye) -> list:
    eye_pos, eye_target = course_eye
    course = rrb.Spatial3DView(
        name="course: car (red), heading (yellow), NMPC path (blue)", origin="/world",
        contents=c["top_view"], line_grid=False,
        eye_controls=rrb.EyeControls3D(position=eye_pos, look_target=eye_target, eye_up=[1.0, 0.0, 0.0]),
    )
    left = rrb.Vertical(course, rrb.Horizontal(*[_plot(p) for p in plots]), row_shares=[3, 2]) if plots else course
    middle = rrb.Vertical(
        _ts("speed V vs V_max [m/s]", c["speed"]),
        _ts("rear-axle slip angle alpha_R [deg]", c["alpha_R"]),
        _ts("sideslip beta and road-wheel steering angle [deg]", c["beta"]),
        _ts("motor torque: driver / request / actual [Nm]", c["torque"]),
        _ts("brake pressure: request / actual [bar]", c["brake"]),
        _ts("mu at the front axle: V2X map, on-board estimate vs road [-]", c["friction"], (0.0, 1.2)),
    )
    overview = rrb.Horizontal(left, middle, _events(c, _timing_title(realtime)), column_shares=[5, 3, 2],
                              name="braking")
    return [overview, rrb.MapView(name="GPS map", origin="/", contents=c["map"])]


def make_blueprint(kind: str, contents: Mapping[str, Sequence[str]] | None = None, *,
                   controller: str | None = None, realtime: bool = False, vehicle=None,
                   course_eye: tuple[Sequence[float], Sequence[float]] | None = None) -> rrb.Blueprint:
    """Default blueprint for a scenario kind ("traction" or "braking").

    controller: "passive" leaves out the NMPC views (None or any other name: included);
    realtime: the timing view also shows the scheduler slack; vehicle: scales the torque
    plots; course_eye: (eye position, look target) [m] of the braking top view.
    contents: optional {view_key: [entity path filter, ...]} overriding the keys of
    TRACTION_CONTENTS / BRAKING_CONTENTS and the common keys log, mode, rx, tx, est, monitor.
    """
    if kind not in BLUEPRINT_KINDS:
        raise ValueError(f"blueprint kind {kind!r}: expected one of {', '.join(BLUEPRINT_KINDS)}")
    nmpc = controller != "passive"
    base = {k: list(v) for k, v in _COMMON_CONTENTS.items()}
    base.update({k: list(v) for k, v in (TRACTION_CONTENTS if kind == "traction" else BRAKING_CONTENTS).items()})
    wheels = driven_wheel_names(vehicle)
    if kind == "traction" and wheels != ("FL", "FR"):      # a rear-driven or awd car: its driven wheels
        base.update(_driven_contents(wheels, len(wheels) == 4))
    if nmpc:
        for key, extra in _NMPC_EXTRA[kind].items():
            base[key] += extra
    if realtime:
        base["timing"].append("+ /runtime/timing/slack_ms")
    for key, filters in (contents or {}).items():
        if key not in base:
            raise ValueError(f"blueprint {kind!r} has no view {key!r}; views: {', '.join(sorted(base))}")
        base[key] = list(filters)
    plots = horizon_plots(kind, vehicle) if nmpc else ()
    if kind == "traction":
        tabs = _traction(base, plots, realtime, not nmpc, wheels)
    else:
        tabs = _braking(base, plots, realtime, course_eye or ([0.0, 0.0, 120.0], [60.0, 0.0, 0.0]))
    return rrb.Blueprint(rrb.Tabs(*tabs, *_common_tabs(base)),
                         rrb.TimePanel(timeline=TIMELINE, state="collapsed"),
                         rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"))


def view_queries(blueprint: rrb.Blueprint) -> list[tuple[str, str, list[str]]]:
    """(view name, origin, ["+ /path" | "- /path" filters, $origin resolved]) of every view in ``blueprint``."""
    out = []

    def walk(node) -> None:
        if isinstance(node, rrb.View):
            origin = str(node.origin)
            filters = [node.contents] if isinstance(node.contents, str) else list(node.contents)
            filters = [str(f).strip().replace("$origin", origin.rstrip("/")) for f in filters]
            out.append((str(node.name), origin, [f if f[:1] in "+-" else f"+ {f}" for f in filters]))
        else:
            for child in node.contents:
                walk(child)

    walk(blueprint.root_container)
    return out
