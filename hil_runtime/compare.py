"""Closed-loop comparison of the traction controllers over a delay sweep (paper Fig. 3, Fig. 4).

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
    quick: Optional[RunSet] = None            # typing.Optional: the loader does not convert PEP 604 unions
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
    ov = None if controller == "passive" else {"horizon_steps": hz.N, "step_s": hz.step_s}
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
    """Run the set (or its quick subset), print the table, save fig3_*.png / fig4_*.png in out."""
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


def _radius() -> float:
    from .config.vehicle import load_vehicle
    from .paths import resolve_config as rc
    return load_vehicle(rc("tell_ev", "vehicles")).wheel.radius_m


__all__ = ["CompareSet", "RunSet", "Horizon", "load_compare_set", "run_compare", "run_one", "format_table"]
