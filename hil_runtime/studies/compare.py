"""Closed-loop comparisons: the traction controllers over a delay sweep (paper Fig. 3, Fig. 4), and
the braking set (``kind: braking``: U-turn and ISO 3888-2 runs, paper Fig. 5, Fig. 6).

A set file (``configs/scenarios/mu_step_delay_sweep.yaml``) names a base scenario and the runs:
controllers x delays_ms x horizons, in ``full`` and a ``quick`` subset. Each run is one
``run_lockstep``; one line per finished run, then the table; the table and the PNG plots
(``hil_runtime.analysis.figures``, shared with `hil plot`) go to ``out``, and their paths are printed.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

from ..config.loader import from_dict, load_yaml
from ..config.scenario import CONDITIONS, load_scenario, with_conditions
from ..harness.lockstep import run_lockstep
from ..paths import resolve_config
from ..plan import resolve
from ..scenario_parts import scenario_vehicle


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
    conditions: str = "realistic"             # "paper": perfect sensors, map a priori (config.scenario.with_conditions)

    def validate(self):
        if self.conditions not in CONDITIONS:
            return ("conditions", f"expected one of {', '.join(CONDITIONS)}, got {self.conditions!r}")
        for key, rs in (("full", self.full), ("quick", self.quick)):
            if rs is not None and any(not 0 <= d <= 300 for d in rs.delays_ms):
                return (f"{key}.delays_ms", "expected 0 to 300 ms")


def load_compare_set(path) -> CompareSet:
    p = resolve_config(path, "scenarios") if not Path(path).exists() else Path(path)
    return from_dict(CompareSet, load_yaml(p), source=str(p))


def run_one(cs: CompareSet, controller: str, delay_ms: float, hz: Horizon, out: Path):
    """One closed-loop run; returns (row dict, RunResult)."""
    kw = {"powertrain_delay_s": delay_ms / 1000.0}
    if cs.duration_s:
        kw["duration_s"] = cs.duration_s
    sc = with_conditions(load_scenario(cs.scenario, **kw), cs.conditions)
    ov = None
    if controller != "passive":
        from ..control.traction import horizon_overrides, load_traction_config  # deferred: the traction NMPC (~50 ms)
        ov = horizon_overrides(load_traction_config(resolve_config(controller, "controllers")), hz.N, hz.step_s)
    tag = f"{controller}_d{int(round(delay_ms))}_N{hz.N}"
    r = run_lockstep(resolve(sc, controller, cli_overrides=ov), out / tag)
    m = r.summary["metrics"]
    row = {"controller": controller, "delay_ms": delay_ms, "N": hz.N if ov else 0,
           "peak_slip_after_drop": m["peak_driven_slip_after_drop"],
           "time_above_0p1_s": m["time_above_threshold_s"], "mean_torque_Nm": m["mean_motor_torque_Nm"],
           "distance_3s_m": m["distance_3s_m"], "t_low_mu_s": m["t_low_mu_s"],
           "t_torque_cut_s": m.get("t_torque_cut_s", float("nan")),
           "solver_failures": r.summary["runtime"].get("solver_failures", 0)}
    return row, r


def format_table(rows) -> str:
    head = (f"{'controller':10s} {'delay_ms':>8s} {'N':>3s} {'peak_slip':>9s} {'t>0.1_s':>8s} {'mean_Nm':>8s} "
            f"{'dist3s_m':>8s} {'t_cut_s':>7s} {'t_lowmu':>7s}")
    lines = [head]
    for w in rows:
        lines.append(f"{w['controller']:10s} {w['delay_ms']:8.0f} {w['N']:3d} {w['peak_slip_after_drop']:9.3f} "
                     f"{w['time_above_0p1_s']:8.2f} {w['mean_torque_Nm']:8.1f} {w['distance_3s_m']:8.2f} "
                     f"{w['t_torque_cut_s']:7.2f} {w['t_low_mu_s']:7.2f}")
    return "\n".join(lines)


def _planned_runs(rs: RunSet):
    """(controller, delay_ms, Horizon) in run order; passive once (it has no horizon)."""
    return [(c, d, hz) for hz in rs.horizons for d in rs.delays_ms for c in rs.controllers
            if not (c == "passive" and hz is not rs.horizons[0])]


def _report_files(out: Path, pngs) -> None:
    print(f"table: {out / 'table.txt'}")
    print("plots: " + (", ".join(str(p) for p in pngs) if pngs else "none"), flush=True)


def run_compare(set_file, out: Path, quick: bool = False) -> list[dict]:
    """Run the set (or its quick subset), one line per finished run, print the table, save
    table.txt and fig3_N*.png / fig4_N*.png in out and print where they are.
    A set file with ``kind: braking`` goes to ``run_braking_compare`` (``quick`` is ignored)."""
    from ..analysis.figures import Run, run_label   # deferred: analysis.figures (plotting)
    p = resolve_config(set_file, "scenarios") if not Path(set_file).exists() else Path(set_file)
    if load_yaml(p).get("kind") == "braking":
        return run_braking_compare(p, out)
    cs = load_compare_set(set_file)
    rs = cs.quick if (quick and cs.quick is not None) else cs.full
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    plan = _planned_runs(rs)
    print(f"hil compare: {cs.name}, {len(plan)} runs into {out}", flush=True)
    rows, runs = [], {}
    for i, (c, d, hz) in enumerate(plan, 1):
        row, r = run_one(cs, c, d, hz, out)
        rows.append(row)
        runs[(c, d, hz.N)] = Run(run_label(c, r.runtime), c, r.runtime, r.truth, r.summary["metrics"], r.scenario,
                                 r.out_dir)
        print(f"[{i}/{len(plan)}] {r.out_dir.name}: {r.wall_s:.1f} s wall, peak FR slip after the drop "
              f"{row['peak_slip_after_drop']:.3f}", flush=True)
    table = format_table(rows)
    print(table)
    (out / "table.txt").write_text(table + "\n")
    radius = scenario_vehicle(next(iter(runs.values())).scenario).wheel.radius_m
    _report_files(out, _plots(rows, runs, rs, cs.fig3_delay_ms, out, radius))
    return rows


def _plots(rows, runs, rs, fig3_delay_ms, out: Path, radius_m: float) -> list[Path]:
    """fig3_N<N>.png (Fig. 3 at ``fig3_delay_ms``) and fig4_N<N>.png (delay sweep) per horizon."""
    from ..analysis.figures import delay_figure, traction_figure   # deferred: analysis.figures (plotting)
    paths = []
    for hz in rs.horizons:
        key = lambda c, d, hz=hz: (c, d, hz.N if c != "passive" else rs.horizons[0].N)
        sel = [runs[key(c, fig3_delay_ms)] for c in rs.controllers if key(c, fig3_delay_ms) in runs]
        if sel:
            paths.append(traction_figure(sel, f"mu step, powertrain delay {fig3_delay_ms:.0f} ms, N = {hz.N} "
                                              "(cf. paper Fig. 3)", out / f"fig3_N{hz.N}.png", radius_m))
        series = [(c, d, runs[key(c, d)].truth) for c in rs.controllers for d in rs.delays_ms if key(c, d) in runs]
        peaks = {c: [(w["delay_ms"], w["peak_slip_after_drop"]) for w in rows
                     if w["controller"] == c and (w["N"] == hz.N or c == "passive")] for c in rs.controllers}
        if series:
            paths.append(delay_figure(series, peaks, f"delay sensitivity, N = {hz.N} (cf. paper Fig. 4)",
                                      out / f"fig4_N{hz.N}.png"))
    return paths


# ---- braking set (paper section 4: Fig. 5 ISO 3888-2, Fig. 6 U-turn) ----------------------------

@dataclass(frozen=True)
class BrakingRun:
    scenario: str
    controller: str = "dt_nmpc"
    alpha_R_max_deg: Optional[float] = None      # dt_nmpc only; None: the config's / scenario's
    conditions: str = "realistic"                # "paper": perfect sensors, map a priori (with_conditions)

    def validate(self):
        if self.conditions not in CONDITIONS:
            return ("conditions", f"expected one of {', '.join(CONDITIONS)}, got {self.conditions!r}")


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


BRAKING_COLUMNS = (("controller", "controller", "10s"), ("conditions", "sensors", "9s"),
                   ("alpha_R_max_deg", "aRmax_deg", "9.1f"),
                   ("entry_speed_kph", "entry_kph", "9.1f"), ("max_abs_beta_deg", "|beta|_deg", "10.2f"),
                   ("max_abs_alpha_R_deg", "|aR|_deg", "8.2f"), ("cones_hit", "cones", "5d"),
                   ("left_lane", "left_lane", "9s"), ("max_lateral_deviation_m", "max_dev_m", "9.2f"),
                   ("intervention_onset_s_m", "onset_s_m", "9.1f"),
                   ("intervention_release_s_m", "release_s_m", "11.1f"),
                   ("max_V_minus_Vmax_course_mps", "V-Vmax_mps", "10.2f"))


def braking_row(run: BrakingRun, metrics: dict, alpha_deg: float) -> dict:
    row = {"scenario": run.scenario, "controller": run.controller,
           "conditions": "perfect" if run.conditions == "paper" else "realistic",
           "alpha_R_max_deg": alpha_deg if run.controller != "passive" else float("nan")}
    for key, _, _ in BRAKING_COLUMNS[3:]:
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
                 " ".join(f"{h:<{width(f)}s}" if f.endswith("s") else f"{h:>{width(f)}s}"
                          for _, h, f in BRAKING_COLUMNS)]
        for w in sel:
            cells = []
            for key, _head, f in BRAKING_COLUMNS:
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
    """Run every entry of a braking set (one line per finished run), print one table per
    scenario, save table.txt and per scenario fig5_<scenario>.png (ISO: Y, V, beta over X against
    the cones), fig6_<scenario>.png (top view; V vs V_max (16), motor torque and brake pressure
    over s) and fig7_<scenario>.png (beta, alpha_R over s), and print where they are."""
    from ..control.braking import load_braking_config   # deferred: the braking NMPC (~50 ms)
    from ..analysis.figures import Run, braking_figures, run_label   # deferred: analysis.figures (plotting)
    bs = load_braking_set(set_file)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    print(f"hil compare: {bs.name}, {len(bs.runs)} runs into {out}", flush=True)
    rows, runs = [], {}
    for i, run in enumerate(bs.runs, 1):
        sc = with_conditions(load_scenario(run.scenario), run.conditions)
        ov = None
        alpha = float("nan")
        if run.controller != "passive":
            ov = {**(sc.controller_overrides or {}), **bs.controller_overrides}
            if run.alpha_R_max_deg is not None:
                ov["alpha_R_max_deg"] = run.alpha_R_max_deg
            alpha = load_braking_config(resolve_config("dt_nmpc", "controllers"), **ov).alpha_R_max_deg
        tag = f"{run.scenario}_{run.controller}" + (f"_a{alpha:g}" if ov is not None else "") + \
            ("_perfect" if run.conditions == "paper" else "")
        r = run_lockstep(resolve(sc, run.controller, cli_overrides=ov), out / tag)
        m = r.summary["metrics"]
        row = braking_row(run, m, alpha)
        rows.append(row)
        runs.setdefault(run.scenario, []).append(
            Run(run_label(run.controller, r.runtime), run.controller, r.runtime, r.truth, m, sc, r.out_dir))
        print(f"[{i}/{len(bs.runs)}] {tag}: {r.wall_s:.1f} s wall, entry {m['entry_speed_kph']:.1f} km/h, "
              f"max|beta| {m['max_abs_beta_deg']:.1f} deg, cones {m['cones_hit']}", flush=True)
    table = format_braking_table(rows)
    print(table)
    (out / "table.txt").write_text(table + "\n")
    pngs = []
    for scn, sel in runs.items():
        pngs += braking_figures(scn, sel, out, bs.controller_overrides)
    _report_files(out, pngs)
    return rows


__all__ = ["CompareSet", "RunSet", "Horizon", "load_compare_set", "run_compare", "run_one", "format_table",
           "BrakingRun", "BrakingSet", "load_braking_set", "run_braking_compare", "format_braking_table", "braking_row"]
