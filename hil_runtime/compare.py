"""Closed-loop comparisons: the traction controllers over a delay sweep (paper Fig. 3, Fig. 4), and
the braking set (``kind: braking``: U-turn and ISO 3888-2 runs, paper Fig. 5, Fig. 6).

A set file (``configs/scenarios/mu_step_delay_sweep.yaml``) names a base scenario and the runs:
controllers x delays_ms x horizons, in ``full`` and a ``quick`` subset. Each run is one
``run_lockstep``; the table and PNG plots go to ``out``.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import numpy as np

from .config.loader import from_dict, load_yaml
from .paths import resolve_config


@dataclass(frozen=True)
class Horizon:
    N: int = 10
    step_s: float = 0.025


@dataclass(frozen=True)
class RunSet:
    controllers: list[str] = field(default_factory=lambda: ["passive", "nmpc", "pre_nmpc"])
    delays_ms: list[float] = field(default_factory=lambda: [100.0])
    horizons: list[Horizon] = field(default_factory=lambda: [Horizon()])


@dataclass(frozen=True)
class CompareSet:
    name: str
    scenario: str
    full: RunSet
    quick: Optional[RunSet] = None            # the CI-sized subset
    duration_s: Optional[float] = None        # [s] per run; None: the scenario's
    fig3_delay_ms: float = 100.0

    def validate(self):
        for key, rs in (("full", self.full), ("quick", self.quick)):
            if rs is not None and any(not 0 <= d <= 300 for d in rs.delays_ms):
                return (f"{key}.delays_ms", "expected 0 to 300 ms")


def load_compare_set(path) -> CompareSet:
    p = resolve_config(path, "scenarios") if not Path(path).exists() else Path(path)
    return from_dict(CompareSet, load_yaml(p), source=str(p))


def run_one(cs: CompareSet, controller: str, delay_ms: float, hz: Horizon, out: Path):
    """One closed-loop run; returns (row dict, RunResult)."""
    from .config.scenario import load_scenario
    from .session import run_lockstep
    kw = {"powertrain_delay_s": delay_ms / 1000.0}
    if cs.duration_s:
        kw["duration_s"] = cs.duration_s
    sc = load_scenario(cs.scenario, **kw)
    ov = None
    if controller != "passive":
        from .control.traction import horizon_overrides, load_traction_config
        from .paths import resolve_config
        ov = horizon_overrides(load_traction_config(resolve_config(controller, "controllers")), hz.N, hz.step_s)
    tag = f"{controller}_d{int(round(delay_ms))}_N{hz.N}"
    r = run_lockstep(sc, controller, out / tag, controller_overrides=ov)
    m = r.summary["metrics"]
    row = {"controller": controller, "delay_ms": delay_ms, "N": hz.N if ov else 0,
           "peak_slip_after_drop": m["peak_front_slip_after_drop"],
           "time_above_0p1_s": m["time_above_threshold_s"], "mean_torque_Nm": m["mean_motor_torque_Nm"],
           "distance_3s_m": m["distance_3s_m"], "t_low_mu_s": m["t_low_mu_s"],
           "t_torque_cut_s": m.get("t_torque_cut_s", float("nan")),
           "solver_failures": r.summary["runtime"].get("solver_failures", 0)}
    return row, r


def format_table(rows) -> str:
    head = f"{'controller':10s} {'delay_ms':>8s} {'N':>3s} {'peak_slip':>9s} {'t>0.1_s':>8s} {'mean_Nm':>8s} {'dist3s_m':>8s} {'t_cut_s':>7s} {'t_lowmu':>7s}"
    lines = [head]
    for w in rows:
        lines.append(f"{w['controller']:10s} {w['delay_ms']:8.0f} {w['N']:3d} {w['peak_slip_after_drop']:9.3f} "
                     f"{w['time_above_0p1_s']:8.2f} {w['mean_torque_Nm']:8.1f} {w['distance_3s_m']:8.2f} "
                     f"{w['t_torque_cut_s']:7.2f} {w['t_low_mu_s']:7.2f}")
    return "\n".join(lines)


def run_compare(set_file, out: Path, quick: bool = False) -> list[dict]:
    """Run the set (or its quick subset), print the table, save fig3_*.png / fig4_*.png in out.
    A set file with ``kind: braking`` goes to ``run_braking_compare`` (``quick`` is ignored)."""
    p = resolve_config(set_file, "scenarios") if not Path(set_file).exists() else Path(set_file)
    if load_yaml(p).get("kind") == "braking":
        return run_braking_compare(p, out)
    cs = load_compare_set(set_file)
    rs = cs.quick if (quick and cs.quick is not None) else cs.full
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows, traces = [], {}
    for hz in rs.horizons:
        for d in rs.delays_ms:
            for c in rs.controllers:
                if c == "passive" and hz is not rs.horizons[0]:
                    continue                      # passive has no horizon
                row, r = run_one(cs, c, d, hz, out)
                rows.append(row)
                traces[(c, d, hz.N)] = (r.runtime, r.truth)
    table = format_table(rows)
    print(table)
    (out / "table.txt").write_text(table + "\n")
    _plots(rows, traces, rs, cs.fig3_delay_ms, out)
    return rows


def _plots(rows, traces, rs, fig3_delay_ms, out: Path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    cols = {"passive": "tab:gray", "nmpc": "tab:red", "pre_nmpc": "tab:blue"}
    for hz in rs.horizons:
        key = lambda c, d: (c, d, hz.N if c != "passive" else rs.horizons[0].N)   # noqa: E731
        if any(key(c, fig3_delay_ms) in traces for c in rs.controllers):
            fig, ax = plt.subplots(3, 1, figsize=(8, 9), sharex=True)
            first = True
            for c in rs.controllers:
                if key(c, fig3_delay_ms) not in traces:
                    continue
                rt, tr = traces[key(c, fig3_delay_ms)]
                if first:
                    ax[0].plot(rt["t_s"], rt["driver_torque_Nm"], "k--", label="driver request")
                    ti = tr["t_s"][np.argmax(np.minimum(tr["mu_FL"], tr["mu_FR"]) < tr["mu_FR"][0] - 1e-6)]
                    for a in ax:
                        a.axvline(ti, color="k", ls=":")
                    first = False
                if c != "passive":
                    ax[0].plot(rt["t_s"], rt["torque_request_Nm"], color=cols.get(c), ls="-.", label=f"{c} request")
                ax[0].plot(tr["t_s"], tr["motor_torque_Nm"], color=cols.get(c), label=f"{c} actual")
                ax[1].plot(tr["t_s"], tr["speed_mps"] * 3.6, color=cols.get(c), ls="--", label=f"{c} V")
                ax[1].plot(tr["t_s"], tr["wheel_speed_FR_rad_s"] * _radius() * 3.6, color=cols.get(c), label=f"{c} wR FR")
                ax[2].plot(tr["t_s"], tr["slip_ratio_FR"], color=cols.get(c), label=c)
            ax[0].set_ylabel("motor torque [Nm]")
            ax[1].set_ylabel("speed [km/h]")
            ax[2].set_ylabel("slip ratio FR [-]")
            ax[2].set_xlabel("t [s]")
            for a in ax:
                a.legend(fontsize=7)
                a.grid(True)
            fig.suptitle(f"mu step, delay {fig3_delay_ms:.0f} ms, N = {hz.N}")
            fig.savefig(out / f"fig3_N{hz.N}.png", dpi=110)
            plt.close(fig)
        fig, ax = plt.subplots(1, 2, figsize=(12, 4.5))
        for c in rs.controllers:
            for d in rs.delays_ms:
                if key(c, d) in traces:
                    tr = traces[key(c, d)][1]
                    ax[0].plot(tr["t_s"], tr["slip_ratio_FR"], color=cols.get(c),
                               alpha=0.3 + 0.7 * d / max(max(rs.delays_ms), 1), label=f"{c} {d:.0f} ms")
            pts = [(w["delay_ms"], w["peak_slip_after_drop"]) for w in rows
                   if w["controller"] == c and (w["N"] == hz.N or c == "passive")]
            if pts:
                ax[1].plot(*zip(*pts), "o-", color=cols.get(c), label=c)
        ax[0].set_xlabel("t [s]")
        ax[0].set_ylabel("slip ratio FR [-]")
        ax[0].legend(fontsize=6, ncol=3)
        ax[1].set_xlabel("pure delay [ms]")
        ax[1].set_ylabel("peak FR slip after the drop [-]")
        ax[1].legend()
        for a in ax:
            a.grid(True)
        fig.suptitle(f"delay sensitivity, N = {hz.N}")
        fig.savefig(out / f"fig4_N{hz.N}.png", dpi=110)
        plt.close(fig)


# ---- braking set (paper section 4: Fig. 5 ISO 3888-2, Fig. 6 U-turn) ----------------------------

@dataclass(frozen=True)
class BrakingRun:
    scenario: str
    controller: str = "dt_nmpc"
    alpha_R_max_deg: Optional[float] = None      # dt_nmpc only; None: the config's / scenario's


@dataclass(frozen=True)
class BrakingSet:
    """configs/scenarios/braking_set.yaml: a list of (scenario, controller, alpha_R,max) runs."""
    name: str
    runs: list[BrakingRun]
    kind: str = "braking"
    controller_overrides: dict = field(default_factory=dict)   # for every dt_nmpc run (e.g. codegen)

    def validate(self):
        if self.kind != "braking":
            return ("kind", "expected 'braking'")
        if not self.runs:
            return ("runs", "expected at least one run")


BRAKING_COLUMNS = (("controller", "controller", "10s"), ("alpha_R_max_deg", "aRmax_deg", "9.1f"),
                   ("entry_speed_kph", "entry_kph", "9.1f"), ("max_abs_beta_deg", "|beta|_deg", "10.2f"),
                   ("max_abs_alpha_R_deg", "|aR|_deg", "8.2f"), ("cones_hit", "cones", "5d"),
                   ("left_lane", "left_lane", "9s"), ("max_lateral_deviation_m", "max_dev_m", "9.2f"),
                   ("intervention_onset_s_m", "onset_s_m", "9.1f"), ("intervention_release_s_m", "release_s_m", "11.1f"),
                   ("max_V_minus_Vmax_course_mps", "V-Vmax_mps", "10.2f"))


def braking_row(run: BrakingRun, metrics: dict, alpha_deg: float) -> dict:
    row = {"scenario": run.scenario, "controller": run.controller,
           "alpha_R_max_deg": alpha_deg if run.controller != "passive" else float("nan")}
    for key, _, _ in BRAKING_COLUMNS[2:]:
        row[key] = metrics.get(key, float("nan"))
    row["left_lane"] = "yes" if row["left_lane"] else "no"
    row["course_start_s_m"], row["course_end_s_m"] = metrics["course_start_s_m"], metrics["course_end_s_m"]
    return row


def format_braking_table(rows) -> str:
    """One table per scenario (rows in run order)."""
    blocks = []
    for scn in dict.fromkeys(w["scenario"] for w in rows):
        sel = [w for w in rows if w["scenario"] == scn]
        w0 = sel[0]
        width = lambda f: int(f.rstrip("sdf").split(".")[0])   # noqa: E731
        lines = [f"{scn}: course s = {w0['course_start_s_m']:.1f} .. {w0['course_end_s_m']:.1f} m",
                 " ".join(f"{h:<{width(f)}s}" if f.endswith("s") else f"{h:>{width(f)}s}" for _, h, f in BRAKING_COLUMNS)]
        for w in sel:
            cells = []
            for key, head, f in BRAKING_COLUMNS:
                v = w[key]
                if f.endswith("s"):
                    cells.append(f"{v:{f}}")
                elif f.endswith("d"):
                    cells.append(f"{int(v):{f}}")
                else:
                    cells.append(f"{v:{f}}" if v == v else f"{'-':>{f.split('.')[0]}s}")
            lines.append(" ".join(cells))
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks)


def load_braking_set(path) -> BrakingSet:
    p = resolve_config(path, "scenarios") if not Path(path).exists() else Path(path)
    return from_dict(BrakingSet, load_yaml(p), source=str(p))


def run_braking_compare(set_file, out: Path) -> list[dict]:
    """Run every entry of a braking set, print one table per scenario, save table.txt and
    fig5_<scenario>.png (ISO: path against cones, V(X), beta(X)) and fig6_<scenario>.png (XY
    against lane limits, V(s) with V_max (16), motor torque and brake pressure over s)."""
    from .config.scenario import load_scenario
    from .control.braking import load_braking_config
    from .session import run_lockstep
    bs = load_braking_set(set_file)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows, traces = [], {}
    for run in bs.runs:
        sc = load_scenario(run.scenario)
        ov = None
        alpha = float("nan")
        if run.controller != "passive":
            ov = {**(sc.controller_overrides or {}), **bs.controller_overrides}
            if run.alpha_R_max_deg is not None:
                ov["alpha_R_max_deg"] = run.alpha_R_max_deg
            alpha = load_braking_config(resolve_config("dt_nmpc", "controllers"), **ov).alpha_R_max_deg
        tag = f"{run.scenario}_{run.controller}" + (f"_a{alpha:g}" if ov is not None else "")
        r = run_lockstep(sc, run.controller, out / tag, controller_overrides=ov)
        row = braking_row(run, r.summary["metrics"], alpha)
        rows.append(row)
        traces.setdefault(run.scenario, []).append((tag, row, sc, r.truth))
    table = format_braking_table(rows)
    print(table)
    (out / "table.txt").write_text(table + "\n")
    for scn, runs in traces.items():
        _braking_plots(scn, runs, bs, out)
    return rows


def _braking_plots(scn, runs, bs, out: Path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from .control.braking import load_braking_config, speed_limit_mps
    from .preview.friction import FrictionMap
    from .runtime.build import scenario_track, scenario_vehicle
    sc0 = runs[0][2]
    veh = scenario_vehicle(sc0)
    track = scenario_track(sc0, veh)
    cols = ["tab:gray", "tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple"]
    label = lambda row: row["controller"] + ("" if row["alpha_R_max_deg"] != row["alpha_R_max_deg"]   # noqa: E731
                                             else f" aRmax {row['alpha_R_max_deg']:g} deg")
    left, right = track.lane_limit_polylines()

    def lanes(ax):
        for pl in left + right:
            ax.plot(pl[:, 0], pl[:, 1], "k-", lw=1.2)
        if len(track.cones_xy):
            ax.plot(track.cones_xy[:, 0], track.cones_xy[:, 1], "o", color="darkorange", ms=3)
        ax.plot(track.path.x_m, track.path.y_m, "g--", lw=1, label="reference path")

    if track.gates:                                            # Fig. 5 (ISO 3888-2)
        fig, ax = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
        lanes(ax[0])
        for i, (tag, row, sc, tr) in enumerate(runs):
            c = cols[i % len(cols)]
            ax[0].plot(tr["x_m"], tr["y_m"], color=c, label=f"{label(row)} ({row['cones_hit']} cones)")
            ax[1].plot(tr["x_m"], tr["speed_mps"] * 3.6, color=c, label=label(row))
            ax[2].plot(tr["x_m"], np.degrees(tr["sideslip_rad"]), color=c, label=label(row))
        for a in ax:
            for g in track.gates:
                for xv in (g.x_start_m, g.x_end_m):
                    a.axvline(xv, color="k", ls=":", lw=0.7)
            a.grid(True)
            a.legend(fontsize=7)
        ax[0].set_xlim(-20.0, 70.0)
        ax[0].set_ylim(-2.0, 6.0)
        ax[0].set_ylabel("Y [m]")
        ax[1].set_ylabel("V [km/h]")
        ax[2].set_ylabel("beta [deg]")
        ax[2].set_ylim(-15.0, 15.0)                             # a spinning passive car leaves the plot
        ax[2].set_xlabel("X [m]")
        fig.suptitle(f"{scn}: obstacle avoidance (cf. paper Fig. 5)")
        fig.tight_layout()
        fig.savefig(out / f"fig5_{scn}.png", dpi=110)
        plt.close(fig)
    # Fig. 6: XY, V(s) with V_max (16), motor torque, brake pressure over s
    fig = plt.figure(figsize=(12, 8))
    gs = fig.add_gridspec(3, 2)
    axy = fig.add_subplot(gs[:, 0])
    axv, axt, axp = (fig.add_subplot(gs[i, 1]) for i in range(3))
    lanes(axy)
    s_grid = np.arange(0.0, track.path.length_m, 0.2)
    over = {k: v for k, v in {**(sc0.controller_overrides or {}), **bs.controller_overrides}.items()
            if k in ("safety_factor", "V_veh_max_mps", "curvature_floor_1pm")}
    cfg = load_braking_config(resolve_config("dt_nmpc", "controllers"), **over)
    vmax = speed_limit_mps(track.path.curvature_at(s_grid), FrictionMap(list(sc0.friction.segments)).mu_at(s_grid),
                           cfg.safety_factor, cfg.V_veh_max_mps or veh.max_speed_mps, cfg.curvature_floor_1pm)
    axv.plot(s_grid, vmax * 3.6, "k--", lw=1, label=f"V_max (16), F_s {cfg.safety_factor:g}")
    for i, (tag, row, sc, tr) in enumerate(runs):
        c = cols[i % len(cols)]
        s = tr["path_s_m"]
        axy.plot(tr["x_m"], tr["y_m"], color=c, label=label(row))
        axv.plot(s, tr["speed_mps"] * 3.6, color=c, label=label(row))
        axt.plot(s, tr["motor_torque_Nm"], color=c, label=label(row))
        axp.plot(s, tr["brake_pressure_bar"], color=c, label=label(row))
        for a in (axv, axt, axp):
            for key in ("intervention_onset_s_m", "intervention_release_s_m"):
                if row[key] == row[key]:
                    a.axvline(row[key], color=c, ls=":", lw=0.8)
    for a in (axv, axt, axp):
        for key in ("course_start_s_m", "course_end_s_m"):
            a.axvline(runs[0][1][key], color="k", ls="-.", lw=0.6)
        a.grid(True)
        a.legend(fontsize=7)
    vtop = max(float(np.max(tr["speed_mps"])) for _, _, _, tr in runs) * 3.6
    axv.set_ylim(0.0, 1.15 * vtop)
    if track.gates:                                            # ISO: 61 m x 6 m, equal axes would flatten it
        axy.set_xlim(-20.0, 70.0)
        axy.set_ylim(-2.0, 6.0)
    else:
        axy.set_aspect("equal", adjustable="datalim")
    axy.set_xlabel("X [m]")
    axy.set_ylabel("Y [m]")
    axy.grid(True)
    axy.legend(fontsize=7)
    axv.set_ylabel("V [km/h]")
    axt.set_ylabel("motor torque [Nm]")
    axp.set_ylabel("brake pressure [bar]")
    axp.set_xlabel("s along the reference path [m]")
    fig.suptitle(f"{scn} (cf. paper Fig. 6; dotted: braking onset / release, dash-dot: course)")
    fig.tight_layout()
    fig.savefig(out / f"fig6_{scn}.png", dpi=110)
    plt.close(fig)


def _radius() -> float:
    from .config.vehicle import load_vehicle
    from .paths import resolve_config as rc
    return load_vehicle(rc("tell_ev", "vehicles")).wheel.radius_m


__all__ = ["CompareSet", "RunSet", "Horizon", "load_compare_set", "run_compare", "run_one", "format_table",
           "BrakingRun", "BrakingSet", "load_braking_set", "run_braking_compare", "format_braking_table", "braking_row"]
