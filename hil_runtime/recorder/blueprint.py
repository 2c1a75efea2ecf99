"""Default Rerun blueprints (rerun.blueprint, sdk 0.41): "traction" and "braking" layouts.

Each view shows entity subtrees by the naming convention below; pass
``contents={view_key: [filter, ...]}`` to make_blueprint to change any view.
Filters are Rerun entity-path filters ("+ /a/b/**" includes a subtree).

Entity naming convention (what the runtime and the sim should log):
  runtime/rx/<MESSAGE>/<Signal>     every decoded rx signal        (scalars)
  runtime/tx/<MESSAGE>/<Signal>     every tx request               (scalars)
  runtime/est/slip/{FL,FR,RL,RR}    slip ratio estimate [-]        (scalars)
  runtime/est/speed/{V_mps,wheel_FL_mps,...}  vehicle and wheel tangential speed
  runtime/est/beta_rad, runtime/est/alpha_R_rad                   (scalars)
  runtime/act/{torque_driver_Nm,torque_request_Nm,torque_actual_Nm,brake_pressure_bar}
  runtime/preview/v_max_mps         V_max at the current position   (scalar)
  runtime/preview/{mu,v_max_mps,curvature_1pm}  ahead, over the horizon (series)
  runtime/nmpc/pred/<quantity>/<name>   predicted trajectory          (series)
  runtime/timing/{solver_ms,slack_ms}                              (scalars)
  runtime/mode                      controller / safety mode        (state)
  runtime/log                       fault and safety events         (text)
  truth/...                         the sim ECU's ground truth, same sub-names as runtime/est
                                    (truth/slip/FL, truth/speed/V_mps, truth/beta_rad, ...)
  world/...                         top view, x forward y left (ISO 8855), z up:
                                    world/track/*, world/cones, world/friction, world/car
  gps/...                           GeoPoints (lat/lon) for the map view
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import rerun.blueprint as rrb

BLUEPRINT_KINDS = ("traction", "braking")

TRACTION_CONTENTS: dict[str, list[str]] = {
    "slip": ["+ /runtime/est/slip/**", "+ /truth/slip/**"],
    "speeds": ["+ /runtime/est/speed/**", "+ /truth/speed/**"],
    "torque": ["+ /runtime/act/torque_driver_Nm", "+ /runtime/act/torque_request_Nm",
               "+ /runtime/act/torque_actual_Nm", "+ /truth/act/**"],
    "mu_preview": ["+ /runtime/preview/mu/**"],
    "nmpc_pred": ["+ /runtime/nmpc/pred/**"],
    "timing": ["+ /runtime/timing/**"],
}

BRAKING_CONTENTS: dict[str, list[str]] = {
    "top_view": ["+ /world/**"],
    "speed": ["+ /runtime/est/speed/V_mps", "+ /truth/speed/V_mps", "+ /runtime/preview/v_max_mps"],
    "beta": ["+ /runtime/est/beta_rad", "+ /truth/beta_rad"],
    "alpha_R": ["+ /runtime/est/alpha_R_rad", "+ /truth/alpha_R_rad"],
    "actuators": ["+ /runtime/act/**", "+ /truth/act/**"],
    "v_max_preview": ["+ /runtime/preview/v_max_mps/**"],
    "nmpc_pred": ["+ /runtime/nmpc/pred/**"],
    "timing": ["+ /runtime/timing/**"],
    "map": ["+ /gps/**"],
}

_COMMON_CONTENTS: dict[str, list[str]] = {
    "log": ["+ /**"],
    "mode": ["+ /**"],
    "rx": ["+ /runtime/rx/**"],
    "tx": ["+ /runtime/tx/**"],
    "est": ["+ /runtime/est/**", "+ /truth/**"],
}


def _ts(name: str, contents: list[str]) -> rrb.TimeSeriesView:
    return rrb.TimeSeriesView(name=name, origin="/", contents=contents)


def _bars(name: str, contents: list[str]) -> rrb.BarChartView:
    return rrb.BarChartView(name=name, origin="/", contents=contents)


def _common_tabs(c: Mapping[str, list[str]]) -> list:
    return [
        _ts("rx signals", c["rx"]),
        _ts("tx requests", c["tx"]),
        _ts("estimate vs truth", c["est"]),
    ]


def _events(c: Mapping[str, list[str]]) -> rrb.Vertical:
    return rrb.Vertical(
        rrb.StateTimelineView(name="mode", origin="/", contents=c["mode"]),
        rrb.TextLogView(name="events", origin="/", contents=c["log"]),
        row_shares=[1, 2],
    )


def _traction(c: Mapping[str, list[str]]) -> rrb.Blueprint:
    overview = rrb.Horizontal(
        rrb.Vertical(
            _ts("slip ratio FL/FR: estimate vs truth", c["slip"]),
            _ts("wheel tangential speed vs vehicle speed [m/s]", c["speeds"]),
            _ts("motor torque: driver / request / actual [Nm]", c["torque"]),
        ),
        rrb.Vertical(
            _bars("mu preview over the horizon", c["mu_preview"]),
            _bars("NMPC predicted trajectory", c["nmpc_pred"]),
            _ts("solver time and scheduler slack [ms]", c["timing"]),
            _events(c),
            row_shares=[2, 2, 2, 3],
        ),
        column_shares=[3, 2],
        name="traction",
    )
    return rrb.Blueprint(rrb.Tabs(overview, *_common_tabs(c)), collapse_panels=True)


def _braking(c: Mapping[str, list[str]]) -> rrb.Blueprint:
    top = rrb.Spatial3DView(
        name="top view (x forward, y left)",
        origin="/world",
        contents=c["top_view"],
        eye_controls=rrb.EyeControls3D(position=[0.0, 0.0, 120.0], look_target=[60.0, 0.0, 0.0],
                                       eye_up=[1.0, 0.0, 0.0]),
    )
    overview = rrb.Horizontal(
        rrb.Vertical(
            top,
            rrb.Horizontal(_bars("NMPC predicted trajectory", c["nmpc_pred"]),
                           _bars("V_max ahead [m/s]", c["v_max_preview"])),
            row_shares=[3, 2],
        ),
        rrb.Vertical(
            _ts("V vs V_max [m/s]", c["speed"]),
            _ts("sideslip beta [rad]", c["beta"]),
            _ts("rear slip angle alpha_R [rad]", c["alpha_R"]),
            _ts("motor torque [Nm] and brake pressure [bar]", c["actuators"]),
            _ts("solver time and scheduler slack [ms]", c["timing"]),
        ),
        rrb.Vertical(rrb.MapView(name="GPS", origin="/", contents=c["map"]), _events(c)),
        column_shares=[3, 3, 2],
        name="braking",
    )
    return rrb.Blueprint(rrb.Tabs(overview, *_common_tabs(c)), collapse_panels=True)


def make_blueprint(kind: str, contents: Mapping[str, Sequence[str]] | None = None) -> rrb.Blueprint:
    """Default blueprint for a scenario kind ("traction" or "braking").

    contents: optional {view_key: [entity path filter, ...]} overriding the keys of
    TRACTION_CONTENTS / BRAKING_CONTENTS and the common keys log, mode, rx, tx, est.
    """
    if kind not in BLUEPRINT_KINDS:
        raise ValueError(f"blueprint kind {kind!r}: expected one of {', '.join(BLUEPRINT_KINDS)}")
    base = dict(_COMMON_CONTENTS)
    base.update(TRACTION_CONTENTS if kind == "traction" else BRAKING_CONTENTS)
    for key, filters in (contents or {}).items():
        if key not in base:
            raise ValueError(f"blueprint {kind!r} has no view {key!r}; views: {', '.join(sorted(base))}")
        base[key] = list(filters)
    return _traction(base) if kind == "traction" else _braking(base)
