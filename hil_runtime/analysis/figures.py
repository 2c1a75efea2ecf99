"""Paper-style figures from runs: one set of plotting functions for `hil compare` and `hil plot`.

- ``traction_figure``: Fig. 3 — motor torque (driver, request, actual), speeds (V, front wheel
  tangential speed), front slip ratio over time, the mu drop marked per run.
- ``delay_figure``: Fig. 4 — slip over time for every delay, peak slip after the drop vs delay.
- ``braking_figures``: Fig. 5 (ISO 3888-2 only: Y, V, beta over X against cones and sections),
  Fig. 6 (top view; V vs V_max (16), motor torque, brake pressure over s), Fig. 7 (beta and
  alpha_R over s with alpha_R,max).

Runs overlay in one colour each (cones are the only orange); earlier runs are drawn wider, and
each run has its own dashes (braking) or markers (traction, where dashes tell quantities apart),
so a run under a later one still shows; runs with identical traces share one line and one label
("6° = 9°"). Legends sit outside the axes; stacked panels share their x-range; y-ranges
are clipped to the data that matters (an off-scale run is named in the panel). 100 dpi, 10-12 pt:
a figure is 1100-1250 px wide, readable at 100 % zoom on a laptop screen.
"""
from __future__ import annotations

import json
import textwrap
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..paths import resolve_config
from ..preview.friction import FrictionMap

DPI = 100
STYLE = {"font.size": 11, "axes.titlesize": 12, "axes.labelsize": 11, "legend.fontsize": 10,
         "xtick.labelsize": 10, "ytick.labelsize": 10, "figure.titlesize": 13, "lines.linewidth": 1.6,
         "axes.grid": True, "grid.alpha": 0.35, "legend.framealpha": 0.9}
CONTROLLER_COLOURS = {"passive": "tab:gray", "nmpc": "tab:red", "pre_nmpc": "tab:blue", "dt_nmpc": "tab:green"}
SPARE_COLOURS = ("tab:purple", "tab:blue", "tab:red", "tab:cyan", "tab:pink", "tab:olive", "black",
                 "tab:green", "tab:brown")
CONE_COLOUR = "darkorange"          # no run is drawn in orange
RUN_MARKERS = ("o", "s", "^", "D", "v", "P")
RUN_DASHES = ("-", (0, (7, 2.5)), (0, (2.5, 1.5)), (0, (8, 2, 2, 2)), (0, (4, 4)), (0, (1, 1)))
LEGEND_OUT = {"loc": "upper left", "bbox_to_anchor": (1.01, 1.0), "borderaxespad": 0.0}


@dataclass
class Run:
    """One run's data for the figures (from a RunResult or a saved run folder)."""
    label: str
    controller: str
    runtime: dict
    truth: dict
    metrics: dict
    scenario: object = None                    # config.scenario.Scenario
    path: Path | None = None
    colour: str = "tab:gray"
    lw: float = 1.8
    ls: object = "-"                           # braking figures: dashes per run (traction: per quantity)
    marker: str | None = None                  # traction figures: a marker per run
    index: int = 0                             # position in the overlay (staggers the markers)
    merged: list = field(default_factory=list)  # the identical runs drawn as this one (itself first)


# ---- loading -----------------------------------------------------------------------------------

def run_label(controller: str, runtime: dict) -> str:
    """'dt_nmpc, alpha_R,max 6°' for dt_nmpc runs (from the runtime trace), else the controller."""
    a = runtime.get("info_alpha_R_max_rad")
    if a is not None and np.isfinite(a).any():
        return f"{controller}, $\\alpha_{{R,max}}$ {np.degrees(a[np.isfinite(a)][0]):g}°"
    return controller


def load_run(run_dir) -> Run:
    """A saved run folder (runtime_trace.arrows, truth_trace.arrows, summary.json) as a Run; a missing
    file or an unknown scenario is an error naming it."""
    from ..config.scenario import load_scenario   # deferred: python-can (+asammdf, ~0.5 s) only to read a run
    from .export import load_run_traces           # deferred: python-can, as above
    run_dir = Path(run_dir)
    tr = load_run_traces(run_dir)
    sp = run_dir / "summary.json"
    if not sp.exists():
        raise FileNotFoundError(f"{sp}: missing (a run folder holds runtime_trace.arrows, truth_trace.arrows, "
                                "summary.json)")
    summary = json.loads(sp.read_text())
    name = summary.get("scenario")
    try:
        sc = load_scenario(name)
    except (FileNotFoundError, ValueError) as exc:
        raise ValueError(f"{sp}: scenario {name!r} cannot be loaded ({exc})") from None
    ctrl = summary.get("controller", "?")
    return Run(run_label(ctrl, tr["runtime"]), ctrl, tr["runtime"], tr["truth"], summary.get("metrics", {}), sc,
               run_dir)


def run_kind(run: Run) -> str:
    """'traction' or 'braking': the scenario's kind, else guessed from the metrics."""
    return getattr(run.scenario, "kind", None) or ("braking" if "entry_speed_kph" in run.metrics else "traction")


# ---- styling -----------------------------------------------------------------------------------

def style_runs(runs: list[Run]) -> list[Run]:
    """Colour per run (the controller's for its first run, spare colours after), line widths
    falling from 3.6 to 1.5 pt, and dashes (braking figures) or markers (traction figures, whose
    dashes mean quantities) in run order, so a run under a later one still shows."""
    used, out = set(), []
    step = min(1.05, 2.1 / max(len(runs) - 1, 1))
    for i, r in enumerate(runs):
        c = CONTROLLER_COLOURS.get(r.controller)
        if c is None or c in used:
            c = next((s for s in SPARE_COLOURS if s not in used), "black")
        used.add(c)
        r.colour = c
        r.lw = 3.6 - step * i if len(runs) > 1 else 1.8
        r.ls = RUN_DASHES[i % len(RUN_DASHES)]
        r.marker = RUN_MARKERS[i % len(RUN_MARKERS)] if len(runs) > 1 else None
        r.index = i
        out.append(r)
    return out


def merge_labels(labels: list[str]) -> str:
    """['dt_nmpc, a 6°', 'dt_nmpc, a 9°'] -> 'dt_nmpc, a 6° = 9°' (common prefix to a word boundary)."""
    if len(labels) == 1:
        return labels[0]
    pre = labels[0]
    for lab in labels[1:]:
        while not lab.startswith(pre):
            pre = pre[:-1]
    pre = pre[:pre.rfind(" ") + 1] if " " in pre else ""
    return pre + " = ".join(lab[len(pre):] for lab in labels)


def merge_identical(runs: list[Run], keys: tuple[str, ...]) -> list[Run]:
    """Runs whose truth arrays ``keys`` are equal (to 1e-9) drawn once, labelled 'A = B'."""
    groups: list[list[Run]] = []
    for r in runs:
        for g in groups:
            h = g[0]
            if all(k in r.truth and k in h.truth and r.truth[k].shape == h.truth[k].shape
                   and np.allclose(r.truth[k], h.truth[k], rtol=1e-9, atol=1e-9, equal_nan=True) for k in keys):
                g.append(r)
                break
        else:
            groups.append([r])
    out = []
    for g in groups:
        head = g[0]
        if len(g) > 1:
            head = Run(**{**head.__dict__, "label": merge_labels([r.label for r in g]) + " (identical)",
                          "merged": list(g)})
        out.append(head)
    return out


def _mpl():
    import matplotlib                 # deferred: matplotlib loads only when a figure is drawn
    import matplotlib.patches  # noqa: F401  (legend patches; deferred: matplotlib)
    from matplotlib.figure import Figure  # deferred: matplotlib
    from matplotlib.lines import Line2D   # deferred: matplotlib
    return matplotlib, Figure, Line2D


def _save(fig, path: Path) -> Path:
    fig.savefig(path, dpi=DPI)
    return Path(path)


def _clip_abs(series, cap: float, floor: float = 1.0):
    """Symmetric y-limit: 1.25 x the largest |value| of the series that stay within ``cap``; the
    names of the series beyond it."""
    inside = [float(np.nanmax(np.abs(v))) for _, v in series if v.size and np.nanmax(np.abs(v)) <= cap]
    lim = max(floor, 1.25 * max(inside)) if inside else cap
    off = [(n, float(np.nanmax(np.abs(v)))) for n, v in series if v.size and np.nanmax(np.abs(v)) > lim]
    return lim, off


def _clip_top(series):
    """Upper y-limit over named series: a peak more than twice the next one is left off scale
    (a spinning wheel next to controlled ones); returns (top, [(name, peak), ...] off scale)."""
    peaks = sorted(((float(np.nanmax(v)), n) for n, v in series if v.size), reverse=True)
    off = []
    while len(peaks) > 1 and peaks[0][0] > 2.0 * max(peaks[1][0], 1e-9):
        off.append((peaks[0][1], peaks[0][0]))
        peaks.pop(0)
    return (1.12 * peaks[0][0] if peaks else 1.0), off


def _note_off_scale(ax, off, unit: str):
    if off:
        ax.text(0.01, 0.03, "off scale: " + "; ".join(f"{n} (up to {v:.0f}{unit})" for n, v in off),
                transform=ax.transAxes, fontsize=9, va="bottom", bbox={"fc": "white", "ec": "0.7", "alpha": 0.9})


# ---- traction (Fig. 3, Fig. 4) -------------------------------------------------------------------

def traction_figure(runs: list[Run], title: str, path: Path, radius_m: float) -> Path:
    """Fig. 3: torque, speeds and front-right slip ratio over time, one colour per run."""
    matplotlib, Figure, Line2D = _mpl()
    runs = style_runs(merge_identical(list(runs), ("motor_torque_Nm", "speed_mps", "slip_ratio_FR")))
    with matplotlib.rc_context(STYLE):
        fig = Figure(figsize=(11, 8.2), layout="constrained")
        ax = fig.subplots(3, 1, sharex=True)
        rt0 = max(runs, key=lambda r: len(r.runtime["t_s"])).runtime
        ax[0].plot(rt0["t_s"], rt0["driver_torque_Nm"], color="k", ls="--", lw=1.2, zorder=5)
        drops = [(r, r.metrics.get("t_low_mu_s", float("nan"))) for r in runs]
        drops = [(r, t) for r, t in drops if t == t]
        one_drop = bool(drops) and max(t for _, t in drops) - min(t for _, t in drops) < 0.02
        speeds = []
        for r in runs:
            tr, rt = r.truth, r.runtime
            n = len(tr["t_s"])
            every = max(1, n // 12)
            kw = {"color": r.colour, "lw": r.lw, "marker": r.marker, "ms": 6, "mfc": "white", "mew": 1.4,
                  "markevery": (min(n - 1, r.index * every // max(len(runs), 1)), every)}
            speeds += [(f"{r.label} V", tr["speed_mps"] * 3.6),
                       (f"{r.label} $\\omega R$", tr["wheel_speed_FR_rad_s"] * radius_m * 3.6)]
            if r.controller != "passive":
                ax[0].plot(rt["t_s"], rt["torque_request_Nm"], ls="-.",
                           **{**kw, "lw": max(1.2, r.lw - 0.6), "marker": None})
            ax[0].plot(tr["t_s"], tr["motor_torque_Nm"], **kw)
            ax[1].plot(tr["t_s"], tr["speed_mps"] * 3.6, ls="--", **kw)
            ax[1].plot(tr["t_s"], tr["wheel_speed_FR_rad_s"] * radius_m * 3.6, **kw)
            ax[2].plot(tr["t_s"], tr["slip_ratio_FR"], label=r.label, **kw)
        for r, t in (drops[:1] if one_drop else drops):
            for a in ax:
                a.axvline(t, color="k" if one_drop else r.colour, ls=":", lw=1.4)
        grey = "0.35"
        h0 = [Line2D([], [], color="k", ls="--", label="driver request")]
        if any(r.controller != "passive" for r in runs):
            h0.append(Line2D([], [], color=grey, ls="-.", label="controller request"))
        ax[0].legend(handles=h0 + [Line2D([], [], color=grey, label="actual (motor)")], **LEGEND_OUT)
        ax[1].legend(handles=[Line2D([], [], color=grey, label=r"$\omega R$ front right"),
                              Line2D([], [], color=grey, ls="--", label="V vehicle")], **LEGEND_OUT)
        h, _ = ax[2].get_legend_handles_labels()
        if drops:
            t0 = drops[0][1]
            h.append(Line2D([], [], color="k", ls=":", lw=1.4,
                            label=(f"$\\mu$ drop at the front\nwheels, t = {t0:.2f} s" if one_drop
                                   else "$\\mu$ drop at the front\nwheels (run colour)")))
        ax[2].legend(handles=h, title="runs", **LEGEND_OUT)
        top, off = _clip_top(speeds)
        ax[1].set_ylim(0.0, top)
        if off:
            ax[1].text(0.01, 0.97, "off scale: " + "; ".join(f"{n} up to {v:.0f} km/h" for n, v in off),
                       transform=ax[1].transAxes, fontsize=9, va="top",
                       bbox={"fc": "white", "ec": "0.7", "alpha": 0.9})
        ax[0].set_ylabel("motor torque [Nm]")
        ax[1].set_ylabel("speed [km/h]")
        ax[2].set_ylabel("slip ratio FR [-]")
        ax[2].set_xlabel("t [s]")
        t_end = max(float(r.truth["t_s"][-1]) for r in runs)
        ax[2].set_xlim(0.0, t_end)
        fig.suptitle(title)
        return _save(fig, path)


def delay_figure(series: list[tuple[str, float, dict]], peaks: dict[str, list[tuple[float, float]]],
                 title: str, path: Path) -> Path:
    """Fig. 4: FR slip over time for every (controller, delay_ms, truth) in ``series`` (darker:
    longer delay) and the peak slip after the drop vs delay (``peaks[controller]``)."""
    matplotlib, Figure, Line2D = _mpl()
    cmaps = {"passive": "Greys", "nmpc": "Reds", "pre_nmpc": "Blues", "dt_nmpc": "Greens"}
    delays = sorted({d for _, d, _ in series})
    shade = {d: 0.45 + 0.5 * (i / max(len(delays) - 1, 1)) for i, d in enumerate(delays)}
    with matplotlib.rc_context(STYLE):
        fig = Figure(figsize=(12.5, 5.6), layout="constrained")
        ax = fig.subplots(1, 2)
        for c, d, tr in series:
            cm = matplotlib.colormaps[cmaps.get(c, "Purples")]
            ax[0].plot(tr["t_s"], tr["slip_ratio_FR"], color=cm(shade[d]), lw=1.4, label=f"{c}, {d:.0f} ms")
        for c, pts in peaks.items():
            if pts:
                ax[1].plot(*zip(*sorted(pts)), "o-", color=CONTROLLER_COLOURS.get(c, "tab:purple"), label=c, ms=6)
        ax[0].set_xlabel("t [s]")
        ax[0].set_ylabel("slip ratio FR [-]")
        ax[0].set_xlim(0.0, max(float(tr["t_s"][-1]) for _, _, tr in series))
        ax[1].set_xlabel("powertrain pure delay [ms]")
        ax[1].set_ylabel("peak FR slip after the mu drop [-]")
        vals = [v for pts in peaks.values() for _, v in pts if v == v]
        if vals and min(vals) > 0 and max(vals) / min(vals) > 10:   # 0.02 .. 0.8: log, labelled ticks
            ax[1].set_yscale("log")
            ticks = [t for t in (0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0) if 0.5 * min(vals) <= t <= 2 * max(vals)]
            ax[1].set_yticks(ticks, [f"{t:g}" for t in ticks])
            ax[1].minorticks_off()
        for c, pts in peaks.items():
            for d, v in pts:
                if v == v:
                    ax[1].annotate(f"{v:.3g}", (d, v), textcoords="offset points", xytext=(0, 7), ha="center",
                                   fontsize=9, color=CONTROLLER_COLOURS.get(c, "tab:purple"))
        ax[1].legend(loc="best")
        fig.legend(*ax[0].get_legend_handles_labels(), loc="outside lower center", ncol=len(delays),
                   title="FR slip over time: controller, delay (darker: longer delay)")
        fig.suptitle(title)
        return _save(fig, path)


# ---- braking (Fig. 5, 6, 7) --------------------------------------------------------------------

BRAKING_KEYS = ("x_m", "y_m", "speed_mps", "sideslip_rad", "rear_axle_slip_angle_rad", "motor_torque_Nm",
                "brake_pressure_bar")


def _lanes(ax, track, Line2D):
    left, right = track.lane_limit_polylines()
    for pl in left + right:
        ax.plot(pl[:, 0], pl[:, 1], "k-", lw=1.2, zorder=2)
    ax.plot(track.path.x_m, track.path.y_m, color="k", ls=":", lw=1.0, zorder=2)
    h = [Line2D([], [], color="k", lw=1.2, label="lane limits"),
         Line2D([], [], color="k", ls=":", label="reference path")]
    if len(track.cones_xy):
        ax.plot(track.cones_xy[:, 0], track.cones_xy[:, 1], "^", color=CONE_COLOUR, mec="k", mew=0.6, ms=6, zorder=6)
        h.append(Line2D([], [], color=CONE_COLOUR, marker="^", mec="k", mew=0.6, ls="", label="cones"))
    return h


def _run_note(r: Run) -> str:
    m = r.metrics
    bits = []
    if m.get("cones_hit"):
        bits.append(f"{m['cones_hit']} cones")
    if m.get("max_abs_beta_deg", 0.0) > 30.0:
        bits.append("spins")
    elif m.get("left_lane"):
        bits.append("leaves the lane")
    return r.label + (f" ({', '.join(bits)})" if bits else "")


def _sections(ax, track):
    for g in track.gates:
        ax.axvspan(g.x_start_m, g.x_end_m, color="0.85", alpha=0.5, lw=0, zorder=0)


def iso_figure(runs: list[Run], track, title: str, path: Path, x_range=(-20.0, 70.0)) -> Path:
    """Fig. 5: Y, V and beta over X against the ISO 3888-2 cones and sections (shaded)."""
    matplotlib, Figure, Line2D = _mpl()
    with matplotlib.rc_context(STYLE):
        fig = Figure(figsize=(11, 8.2), layout="constrained")
        ax = fig.subplots(3, 1, sharex=True)
        h = _lanes(ax[0], track, Line2D)
        x0, x1 = x_range
        vs, betas = [], []
        for r in runs:
            tr = r.truth
            kw = {"color": r.colour, "lw": r.lw, "ls": r.ls}
            win = (tr["x_m"] >= x0) & (tr["x_m"] <= x1)
            ax[0].plot(tr["x_m"], tr["y_m"], label=_run_note(r), **kw)
            ax[1].plot(tr["x_m"], tr["speed_mps"] * 3.6, **kw)
            beta = np.degrees(tr["sideslip_rad"])
            ax[2].plot(tr["x_m"], beta, **kw)
            vs.append(tr["speed_mps"][win] * 3.6)
            betas.append((r.label, beta[win]))
        for a in ax:
            _sections(a, track)
        hr, _ = ax[0].get_legend_handles_labels()
        ax[0].legend(handles=hr, title="runs", **LEGEND_OUT)
        ax[1].legend(handles=h + [matplotlib.patches.Patch(color="0.85", label="ISO 3888-2 sections")], **LEGEND_OUT)
        ys = np.concatenate([pl[:, 1] for pl in sum(track.lane_limit_polylines(), [])])
        ax[0].set_ylim(float(ys.min()) - 0.8, float(ys.max()) + 0.8)
        ax[0].set_xlim(x0, x1)
        v = np.concatenate([a for a in vs if a.size]) if any(a.size for a in vs) else np.array([0.0, 100.0])
        ax[1].set_ylim(max(0.0, float(v.min()) - 5.0), float(v.max()) + 5.0)
        lim, off = _clip_abs(betas, cap=20.0)
        ax[2].set_ylim(-lim, lim)
        _note_off_scale(ax[2], off, "°")
        ax[0].set_ylabel("Y [m]")
        ax[1].set_ylabel("V [km/h]")
        ax[2].set_ylabel(r"sideslip $\beta$ [deg]")
        ax[2].set_xlabel("X [m]")
        fig.suptitle(title)
        return _save(fig, path)


def _s_markers(axes, runs: list[Run], Line2D):
    """Course start/end (black dash-dot) and each run's braking onset/release (run colour, dotted)."""
    m0 = runs[0].metrics
    for a in axes:
        for key in ("course_start_s_m", "course_end_s_m"):
            if m0.get(key) == m0.get(key) and key in m0:
                a.axvline(m0[key], color="k", ls="-.", lw=0.9)
        for r in runs:
            for key in ("intervention_onset_s_m", "intervention_release_s_m"):
                v = r.metrics.get(key, float("nan"))
                if v == v:
                    a.axvline(v, color=r.colour, ls=":", lw=1.3)
    return [Line2D([], [], color="k", ls="-.", lw=0.9, label="course start / end"),
            Line2D([], [], color="0.35", ls=":", lw=1.3, label="braking onset / release\n(run colour)")]


def _s_range(runs: list[Run]):
    s = np.concatenate([r.truth["path_s_m"] for r in runs])
    return float(np.nanmin(s)), float(np.nanmax(s))


def braking_figure(runs: list[Run], track, vmax: tuple, title: str, path: Path) -> Path:
    """Fig. 6: top view (left); V vs V_max (16), motor torque, brake pressure over s (right).
    ``vmax``: (s_grid [m], V_max [m/s], label)."""
    matplotlib, Figure, Line2D = _mpl()
    with matplotlib.rc_context(STYLE):
        fig = Figure(figsize=(12.5, 7.6), layout="constrained")
        gs = fig.add_gridspec(3, 2, width_ratios=(1.0, 1.15))
        axy = fig.add_subplot(gs[:, 0])
        axv = fig.add_subplot(gs[0, 1])
        axt = fig.add_subplot(gs[1, 1], sharex=axv)
        axp = fig.add_subplot(gs[2, 1], sharex=axv)
        h_lane = _lanes(axy, track, Line2D)
        s_grid, vm, vm_label = vmax
        axv.plot(s_grid, vm * 3.6, color="k", ls="--", lw=1.3, zorder=6)
        for r in runs:
            tr, kw = r.truth, {"color": r.colour, "lw": r.lw, "ls": r.ls}
            axy.plot(tr["x_m"], tr["y_m"], label=_run_note(r), **kw)
            axv.plot(tr["path_s_m"], tr["speed_mps"] * 3.6, **kw)
            axt.plot(tr["path_s_m"], tr["motor_torque_Nm"], **kw)
            axp.plot(tr["path_s_m"], tr["brake_pressure_bar"], **kw)
        h_s = _s_markers((axv, axt, axp), runs, Line2D)
        hr, _ = axy.get_legend_handles_labels()
        axy.legend(handles=hr + h_lane, loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=2, title="runs")
        axv.legend(handles=[Line2D([], [], color="k", ls="--", label=vm_label)] + h_s, **LEGEND_OUT)
        vtop = max(float(np.nanmax(r.truth["speed_mps"])) for r in runs) * 3.6
        axv.set_ylim(0.0, 1.15 * vtop)                 # V_max is huge on the straights: clip to V
        ptop = max(float(np.nanmax(r.truth["brake_pressure_bar"])) for r in runs)
        axp.set_ylim(-0.02 * max(ptop, 1.0), 1.1 * max(ptop, 1.0))
        axv.set_xlim(*_s_range(runs))
        if track.gates:                                # ISO: 61 m x 6 m, equal axes would flatten it
            ys = np.concatenate([pl[:, 1] for pl in sum(track.lane_limit_polylines(), [])])
            axy.set_xlim(-20.0, 70.0)
            axy.set_ylim(float(ys.min()) - 0.8, float(ys.max()) + 0.8)
        else:
            axy.set_aspect("equal", adjustable="datalim")
        axy.set_xlabel("X [m]")
        axy.set_ylabel("Y [m]")
        axy.set_title("top view")
        axv.set_ylabel("V [km/h]")
        axt.set_ylabel("motor torque [Nm]")
        axp.set_ylabel("brake pressure [bar]")
        axp.set_xlabel("s along the reference path [m]")
        for a in (axv, axt):
            a.tick_params(labelbottom=False)
        fig.suptitle(title)
        return _save(fig, path)


def angles_figure(runs: list[Run], title: str, path: Path) -> Path:
    """Fig. 7: sideslip beta and rear axle slip angle alpha_R over s, with each dt_nmpc run's
    alpha_R,max (run colour, dashed)."""
    matplotlib, Figure, Line2D = _mpl()
    with matplotlib.rc_context(STYLE):
        fig = Figure(figsize=(11, 6.6), layout="constrained")
        ax = fig.subplots(2, 1, sharex=True)
        betas, alphas, limits = [], [], []
        for r in runs:
            tr, kw = r.truth, {"color": r.colour, "lw": r.lw, "ls": r.ls}
            b, a = np.degrees(tr["sideslip_rad"]), np.degrees(tr["rear_axle_slip_angle_rad"])
            ax[0].plot(tr["path_s_m"], b, label=_run_note(r), **kw)
            ax[1].plot(tr["path_s_m"], a, **kw)
            betas.append((r.label, b))
            alphas.append((r.label, a))
            for m in r.merged or [r]:                  # "6° = 9°": both limits
                amax = m.runtime.get("info_alpha_R_max_rad")
                if amax is not None and np.isfinite(amax).any():
                    lim = float(np.degrees(amax[np.isfinite(amax)][0]))
                    limits.append(lim)
                    for sign in (1, -1):
                        ax[1].axhline(sign * lim, color=r.colour, ls="--", lw=1.1)
        h_s = _s_markers(ax, runs, Line2D)
        hr, _ = ax[0].get_legend_handles_labels()
        ax[0].legend(handles=hr, title="runs", **LEGEND_OUT)
        extra = [Line2D([], [], color="0.35", ls="--", label=r"$\pm\alpha_{R,max}$ (run colour)")] if limits else []
        ax[1].legend(handles=extra + h_s, **LEGEND_OUT)
        for a, series, name in ((ax[0], betas, r"sideslip $\beta$ [deg]"),
                                (ax[1], alphas, r"rear axle slip $\alpha_R$ [deg]")):
            lim, off = _clip_abs(series, cap=20.0)
            if a is ax[1] and limits:
                lim = max(lim, 1.15 * max(limits))
                off = [(n, v) for n, v in off if v > lim]
            a.set_ylim(-lim, lim)
            _note_off_scale(a, off, "°")
            a.set_ylabel(name)
        ax[1].set_xlabel("s along the reference path [m]")
        ax[1].set_xlim(*_s_range(runs))
        fig.suptitle(title)
        return _save(fig, path)


def braking_figures(scn: str, runs: list[Run], out: Path, controller_overrides: dict | None = None) -> list[Path]:
    """Fig. 5 (ISO tracks only), Fig. 6 and Fig. 7 of one braking scenario's runs into ``out``:
    fig5_<scn>.png, fig6_<scn>.png, fig7_<scn>.png."""
    from ..control.braking import load_braking_config, speed_limit_mps  # deferred: casadi (the braking NMPC)
    from ..scenario_parts import scenario_track, scenario_vehicle   # deferred: casadi (via the controllers)
    sc0 = runs[0].scenario
    veh = scenario_vehicle(sc0)
    track = scenario_track(sc0, veh)
    runs = style_runs(merge_identical(list(runs), BRAKING_KEYS))
    s_grid = np.arange(0.0, track.path.length_m, 0.2)
    over = {k: v for k, v in {**(sc0.controller_overrides or {}), **(controller_overrides or {})}.items()
            if k in ("safety_factor", "V_veh_max_mps", "curvature_floor_1pm")}
    cfg = load_braking_config(resolve_config("dt_nmpc", "controllers"), **over)
    vm = speed_limit_mps(track.path.curvature_at(s_grid), FrictionMap(list(sc0.friction.segments)).mu_at(s_grid),
                         cfg.safety_factor, cfg.V_veh_max_mps or veh.max_speed_mps, cfg.curvature_floor_1pm)
    paths = []
    if track.gates:
        paths.append(iso_figure(runs, track, f"{scn}: obstacle avoidance (cf. paper Fig. 5)", out / f"fig5_{scn}.png"))
    paths.append(braking_figure(runs, track, (s_grid, vm, f"$V_{{max}}$ (16), $F_s$ = {cfg.safety_factor:g}"),
                                f"{scn}: speed against the limit, torque, brakes (cf. paper Fig. 6)",
                                out / f"fig6_{scn}.png"))
    paths.append(angles_figure(runs, f"{scn}: sideslip and rear axle slip angle", out / f"fig7_{scn}.png"))
    return paths


# ---- `hil plot` ----------------------------------------------------------------------------------

def plot_runs(run_dirs, out=None) -> list[Path]:
    """The figures of saved runs, overlaid per scenario: traction -> fig3_<scenario>.png,
    braking -> fig5/6/7_<scenario>.png, into ``out`` (default: the first run folder)."""
    from ..scenario_parts import scenario_vehicle   # deferred: casadi (via the controllers)
    runs = [load_run(d) for d in run_dirs]
    seen: dict[tuple, int] = {}
    for r in runs:
        seen[r.scenario.name, r.label] = seen.get((r.scenario.name, r.label), 0) + 1
    for r in runs:                                # same label twice in one figure: say which folder
        if seen[r.scenario.name, r.label] > 1:
            r.label = f"{r.label} ({r.path.name})"
    out = Path(out) if out else Path(run_dirs[0])
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for scn in dict.fromkeys(r.scenario.name for r in runs):
        group = [r for r in runs if r.scenario.name == scn]
        if run_kind(group[0]) == "braking":
            paths += braking_figures(scn, group, out)
        else:
            radius = scenario_vehicle(group[0].scenario).wheel.radius_m
            desc = textwrap.shorten(group[0].scenario.description or "traction", 110, placeholder=" ...")
            paths.append(traction_figure(group, f"{scn} (cf. paper Fig. 3)\n{desc}", out / f"fig3_{scn}.png", radius))
    return paths


__all__ = ["Run", "load_run", "run_kind", "run_label", "style_runs", "merge_identical", "merge_labels",
           "traction_figure", "delay_figure", "iso_figure", "braking_figure", "angles_figure", "braking_figures",
           "plot_runs"]
