"""NMPC predictions as curves over the horizon: one 2D plot per unit (Rerun Spatial2DView).

Each plot lives under ``runtime/nmpc/pred/<key>`` (the view's origin):
  <key>/plot            static Transform3D: (horizon time [s], value [unit]) -> plot frame
  <key>/plot/axes       static frame, grid lines and tick labels
  <key>/plot/legend     static legend (one coloured label per curve)
  <key>/plot/<curve>    LineStrips2D per tick: the curve of that solve, in physical units
so scrubbing the time line shows each solve's prediction beside its constraint.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import rerun as rr

PRED_ROOT = "runtime/nmpc/pred"

BLUE, ORANGE, GREY, GREEN = (40, 110, 230), (240, 140, 20), (120, 120, 120), (40, 160, 70)
TEAL, MAGENTA = (20, 150, 120), (200, 60, 140)
WHEELS = ("FL", "FR", "RL", "RR")
WHEEL_COLOURS = {2: (BLUE, ORANGE), 4: (BLUE, ORANGE, TEAL, MAGENTA)}   # by the number of driven wheels
LIGHT_RED = (240, 120, 120)


@dataclass(frozen=True)
class Curve:
    """One line of a plot: ``name`` (entity), ``label`` (legend), ``color`` (RGB), ``width`` [ui points];
    constraints are wide, light and drawn under the predictions (``draw_order``)."""

    name: str
    label: str
    color: tuple[int, int, int]
    width: float = 2.0
    draw_order: float = 10.0


def _limit(name: str, label: str) -> Curve:
    return Curve(name, label, LIGHT_RED, 5.0, 5.0)


@dataclass(frozen=True)
class HorizonPlot:
    """A plot of predicted quantities of one unit over the horizon time [s]."""

    key: str
    title: str
    curves: tuple[Curve, ...]
    y_range: tuple[float, float]
    y_step: float
    size: tuple[float, float] = (520.0, 120.0)    # frame width, height [scene units]: the view's aspect

    @property
    def origin(self) -> str:
        return f"{PRED_ROOT}/{self.key}"


def _plots(kind: str, vehicle=None) -> tuple[HorizonPlot, ...]:
    if kind == "traction":
        tmax = vehicle.motor.max_torque_Nm if vehicle is not None else 400.0
        wheels = tuple(WHEELS[i] for i in (vehicle.driven_wheels if vehicle is not None else (0, 1)))
        axle = "driven-wheel" if len(wheels) == 4 else ("rear" if wheels[0][0] == "R" else "front")
        return (
            HorizonPlot("slip", f"predicted {axle} slip vs reference sigma_ref [-]",
                        (*[Curve(w, w, c) for w, c in zip(wheels, WHEEL_COLOURS[len(wheels)])],
                         _limit("sigma_ref", "sigma_ref")), (-0.05, 0.3), 0.1),
            HorizonPlot("torque", "predicted motor torque vs driver [Nm]",
                        (Curve("tau_m", "predicted", BLUE), Curve("driver", "driver", GREY, 1.5)),
                        (0.0, _nice_ceil(tmax)), _nice_step(tmax)),
            HorizonPlot("mu", "friction preview ahead mu [-]", (Curve("mu", "mu ahead", GREEN),), (0.0, 1.2), 0.4),
        )
    if vehicle is not None:
        hi = _nice_ceil(vehicle.motor.max_torque_Nm * vehicle.driveline.gear_ratio)
        b = vehicle.brakes
        lo = -_nice_ceil(2 * (b.front_torque_per_bar_Nm + b.rear_torque_per_bar_Nm) * b.max_pressure_bar)
    else:
        lo, hi = -4000.0, 2000.0
    size = (300.0, 220.0)
    vtop = _nice_ceil(min(vehicle.max_speed_mps, 25.0)) if vehicle is not None else 25.0
    return (
        HorizonPlot("speed", "predicted V vs V_max [m/s]",
                    (Curve("V", "V", BLUE), _limit("V_max", "V_max")), (0.0, vtop), _nice_step(vtop), size),
        HorizonPlot("angles", "predicted alpha_R, beta [deg]",
                    (Curve("alpha_R", "alpha_R", BLUE), Curve("beta", "beta", ORANGE),
                     _limit("alpha_R_max", "limit")), (-10.0, 10.0), 5.0, size),
        HorizonPlot("torque", "planned wheel torque [Nm]",
                    (Curve("tau_wh", "planned", BLUE), Curve("driver", "driver", GREY, 1.5)),
                    (lo, hi), _nice_step(hi - lo), size),
    )


def horizon_plots(kind: str, vehicle=None) -> tuple[HorizonPlot, ...]:
    """The prediction plots of a scenario kind ("traction" | "braking")."""
    return _plots(kind, vehicle)


def _nice_step(span: float) -> float:
    raw = span / 5.0
    mag = 10 ** math.floor(math.log10(raw))
    return next(m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw)


def _nice_ceil(x: float) -> float:
    step = _nice_step(x)
    return step * math.ceil(x / step - 1e-9)


def curves_of(kind: str, pred: dict, t_s: float, info: dict, driver_Nm: float) -> dict[str, dict[str, np.ndarray]]:
    """{plot key: {curve name: (N, 2) array of (horizon time [s], value)}} from a controller's
    ``prediction`` dict (absolute node times ``t_s``); missing keys give no curve."""
    tau = np.asarray(pred["t_s"], dtype=float) - t_s

    def xy(values, scale=1.0) -> np.ndarray:
        v = np.asarray(values, dtype=float).ravel() * scale
        n = min(len(v), len(tau))
        return np.column_stack([tau[:n], v[:n]])

    def flat(value) -> np.ndarray:
        return np.column_stack([tau[[0, -1]], np.full(2, float(value))])

    out: dict[str, dict[str, np.ndarray]] = {}
    if kind == "traction":
        out["slip"] = {k: xy(pred[p]) for k, p in (*[(w, f"slip_ratio_{w}") for w in WHEELS],
                                                   ("sigma_ref", "sigma_ref")) if p in pred}
        if "tau_m_Nm" in pred:
            out["torque"] = {"tau_m": xy(pred["tau_m_Nm"]), "driver": flat(driver_Nm)}
        if "mu_preview" in pred:
            out["mu"] = {"mu": xy(pred["mu_preview"])}
        return out
    deg = 180.0 / math.pi
    out["speed"] = {k: xy(pred[p]) for k, p in (("V", "V_mps"), ("V_max", "V_max_mps")) if p in pred}
    ang = {k: xy(pred[p], deg) for k, p in (("alpha_R", "alpha_R_rad"), ("beta", "beta_rad")) if p in pred}
    amax = info.get("alpha_R_max_rad")
    if amax is not None and math.isfinite(amax):
        a = float(amax) * deg
        ang["alpha_R_max"] = [np.array([[tau[0], a], [tau[-1], a]]), np.array([[tau[0], -a], [tau[-1], -a]])]
    out["angles"] = ang
    if "tau_wh_Nm" in pred:
        drv = info.get("tau_wh_driver_Nm", float("nan"))
        out["torque"] = {"tau_wh": xy(pred["tau_wh_Nm"]), "driver": flat(drv)}
    return out


def draw_axes(rec, plot: HorizonPlot, horizon_s: float) -> None:
    """Log the static frame of ``plot`` for a horizon of ``horizon_s`` [s]: transform, grid,
    tick labels, legend (through ``rec.plot_static``)."""
    lo, hi = plot.y_range
    W, H = plot.size
    T = horizon_s if horizon_s > 0 else 1.0
    sx, sy = W / T, H / (hi - lo)
    base = f"{plot.origin}/plot"
    rec.plot_static(base, rr.Transform3D(translation=[0.0, H * hi / (hi - lo), 0.0], scale=[sx, -sy, 1.0]))
    yt = np.arange(math.ceil(lo / plot.y_step - 1e-9), math.floor(hi / plot.y_step + 1e-9) + 1) * plot.y_step
    xstep = _nice_step(T)
    xt = np.arange(0.0, T + 1e-9, xstep)
    grid = [np.array([[0.0, y], [T, y]]) for y in yt] + [np.array([[x, lo], [x, hi]]) for x in xt]
    frame = np.array([[0.0, lo], [T, lo], [T, hi], [0.0, hi], [0.0, lo]])
    rec.plot_static(f"{base}/axes/grid", rr.LineStrips2D(grid, radii=rr.Radius.ui_points(0.5),
                                                          colors=(205, 205, 205), draw_order=1.0))
    rec.plot_static(f"{base}/axes/frame", rr.LineStrips2D([frame], radii=rr.Radius.ui_points(1.0),
                                                           colors=(90, 90, 90), draw_order=2.0))
    fmt = _fmt(plot.y_step)
    # the viewer draws a label just below its point: points 7 units above the tick, 3 below the frame
    ylab = np.column_stack([np.full(len(yt), -26.0 / sx), yt + 7.0 / sy])
    xlab = np.column_stack([xt, np.full(len(xt), lo - 3.0 / sy)])
    labels = [fmt(y) for y in yt] + [_fmt(xstep)(x) for x in xt[:-1]] + [f"{_fmt(xstep)(xt[-1])} s"]
    pts = np.vstack([ylab, xlab])
    rec.plot_static(f"{base}/axes/labels", rr.Points2D(pts, radii=rr.Radius.ui_points(0.01), labels=labels,
                                                        colors=(60, 60, 60), show_labels=True))
    n = len(plot.curves)
    leg = np.column_stack([T * (np.arange(n) + 0.5) / n, np.full(n, hi + 30.0 / sy)])
    rec.plot_static(f"{base}/legend", rr.Points2D(leg, radii=rr.Radius.ui_points(4.0),
                                                  colors=[c.color for c in plot.curves],
                                                  labels=[c.label for c in plot.curves], show_labels=True))


def _fmt(step: float):
    digits = max(0, -math.floor(math.log10(step) + 1e-9)) + (1 if round(step / 10 ** math.floor(math.log10(step)), 6)
                                                             in (2.5,) else 0)
    return lambda v: f"{v:.{digits}f}"


def view_bounds(plot: HorizonPlot) -> tuple[list[float], list[float]]:
    """(x_range, y_range) of the 2D view in plot-frame units: frame, labels and legend."""
    W, H = plot.size
    return [-56.0, W + 24.0], [-40.0, H + 30.0]
