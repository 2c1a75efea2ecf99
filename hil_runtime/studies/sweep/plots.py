"""`hil sweep plot TABLE [--x KEY [--x KEY2]] [--y METRIC]`: a metric over the swept keys.

One key: a line per controller, the mean over every other row of that value (seeds, other keys)
with a min-max band. Two keys: a heatmap per controller (one colour scale for all, so they
compare). More keys and no ``--x``: one line plot per key. Failed rows are left out. Units come
from the names (``_mps`` m/s, ``_m`` m, ``_s`` s, ...); the house style is ``figures.STYLE``.
"""
from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np

from ...config.loader import did_you_mean
from ...analysis.figures import CONTROLLER_COLOURS, DPI, STYLE
from .table import HEAD, TAIL, read_table, table_meta

UNITS = (("_mps2", "m/s²"), ("_mps", "m/s"), ("_kph", "km/h"), ("_rad_s", "rad/s"), ("_deg_s", "deg/s"),
         ("_Nm", "N m"), ("_bar", "bar"), ("_deg", "deg"), ("_rad", "rad"), ("_pct", "%"), ("_ms", "ms"),
         ("_Hz", "Hz"), ("_s", "s"), ("_m", "m"))
PREFERRED_Y = ("peak_driven_slip_after_drop", "max_abs_beta_deg", "peak_front_slip", "max_lateral_deviation_m")


def label(key: str) -> str:
    """``powertrain_delay_s`` -> ``powertrain_delay_s [s]``; no unit suffix: ``[-]``."""
    last = re.sub(r"\[\d+\]$", "", key.split(".")[-1])
    unit = next((u for suffix, u in UNITS if last.endswith(suffix)), "-")
    return f"{key} [{unit}]"


def _num(v) -> float | None:
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) else None


def _order(values) -> list:
    vals = list(dict.fromkeys(values))
    return sorted(vals) if all(isinstance(v, (int, float)) for v in vals) else sorted(vals, key=str)


def _pick(rows, meta, x, y) -> tuple[list[list[str]], str]:
    cols = list(dict.fromkeys(k for r in rows for k in r))
    axes = [a for a in meta.get("axes", []) if a in cols]
    for k in list(x or []) + ([y] if y else []):
        if k not in cols:
            shown = [c for c in cols if c not in (*HEAD, *TAIL)]
            raise ValueError(f"{k!r}: no such column{did_you_mean(k, cols)} (swept keys and metrics: "
                             f"{', '.join(shown)})")
    if y is None:
        numeric = [c for c in cols if c not in (*HEAD, *TAIL, *axes, *meta.get("linked", []))
                   and any(_num(r.get(c)) is not None for r in rows)]
        y = next((c for c in PREFERRED_Y if c in numeric), numeric[0] if numeric else None)
        if y is None:
            raise ValueError("no metric with a finite value in the ok rows")
    if x:
        if len(x) > 2:
            raise ValueError(f"--x: one key (lines) or two (heatmap), got {len(x)}")
        return [list(x)], y
    varied = [a for a in axes if len({str(r.get(a)) for r in rows}) > 1]
    if not varied:
        raise ValueError("no swept key with more than one value in the ok rows (give --x KEY)")
    return ([varied] if len(varied) == 2 else [[a] for a in varied]), y


def sweep_plots(rows: list[dict], meta: dict, out, *, x: list[str] | None = None, y: str | None = None,
                title: str = "") -> list[Path]:
    """The PNGs for the table's ok rows into ``out``; returns their paths."""
    ok = [r for r in rows if r.get("status") == "ok"]
    if not ok:
        raise ValueError("no ok rows to plot")
    groups, y = _pick(ok, meta, x, y)
    title = title or meta.get("name", "sweep")
    out = Path(out)
    paths = []
    for keys in groups:
        stem = "_".join([y, "vs", *keys]) if len(keys) == 1 else "_".join([y, "over", *keys])
        path = out / ("sweep_" + re.sub(r"[^A-Za-z0-9_.-]+", "_", stem) + ".png")
        others = [a for a in meta.get("axes", []) if a not in keys and len({str(r.get(a)) for r in ok}) > 1]
        paths.append(line_plot(ok, keys[0], y, path, title, others) if len(keys) == 1
                     else heatmap(ok, keys[0], keys[1], y, path, title))
    return paths


def _controllers(rows) -> list[str]:
    return list(dict.fromkeys(str(r.get("controller")) for r in rows))


def line_plot(rows, xk: str, yk: str, path: Path, title: str, others=()) -> Path:
    """Mean of ``yk`` per value of ``xk``, one line per controller, min-max band."""
    import matplotlib                     # deferred: matplotlib loads only when a plot is drawn
    from matplotlib.figure import Figure  # deferred: matplotlib
    xs = _order(r.get(xk) for r in rows)
    numeric_x = all(_num(v) is not None for v in xs)
    pos = {v: (float(v) if numeric_x else i) for i, v in enumerate(xs)}
    with matplotlib.rc_context(STYLE):
        fig = Figure(figsize=(9.0, 5.2), layout="constrained")
        ax = fig.subplots()
        for i, c in enumerate(_controllers(rows)):
            pts = []
            for v in xs:
                ys = [f for r in rows if r.get("controller") == c and r.get(xk) == v
                      if (f := _num(r.get(yk))) is not None]
                if ys:
                    pts.append((pos[v], sum(ys) / len(ys), min(ys), max(ys)))
            if not pts:
                continue
            colour = CONTROLLER_COLOURS.get(c, f"C{i}")
            px, mean, lo, hi = zip(*pts)
            ax.fill_between(px, lo, hi, color=colour, alpha=0.18, lw=0)
            ax.plot(px, mean, "o-", color=colour, label=c, ms=5)
        if not numeric_x:
            ax.set_xticks(list(pos.values()), [str(v) for v in xs], rotation=20)
        ax.set_xlabel(label(xk))
        ax.set_ylabel(label(yk))
        over = "seeds" + (f" and {', '.join(others)}" if others else "")
        ax.set_title(f"mean over {over}; band: min-max", fontsize=10)
        ax.legend(loc="best")
        fig.suptitle(f"{title}: {yk} over {xk}")
        fig.savefig(path, dpi=DPI)
    return path


def heatmap(rows, xk: str, yk2: str, metric: str, path: Path, title: str) -> Path:
    """Mean of ``metric`` over (``xk``, ``yk2``), one panel per controller, one colour scale."""
    import matplotlib                     # deferred: matplotlib loads only when a plot is drawn
    from matplotlib.figure import Figure  # deferred: matplotlib
    xs, ys, ctrls = _order(r.get(xk) for r in rows), _order(r.get(yk2) for r in rows), _controllers(rows)
    grids = {}
    for c in ctrls:
        g = np.full((len(ys), len(xs)), np.nan)
        for j, yv in enumerate(ys):
            for i, xv in enumerate(xs):
                vals = [f for r in rows if r.get("controller") == c and r.get(xk) == xv and r.get(yk2) == yv
                        if (f := _num(r.get(metric))) is not None]
                if vals:
                    g[j, i] = sum(vals) / len(vals)
        grids[c] = g
    finite = np.concatenate([g[np.isfinite(g)] for g in grids.values()])
    vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    annotate = len(xs) * len(ys) <= 150
    with matplotlib.rc_context(STYLE):
        fig = Figure(figsize=(min(max(3.6 * len(ctrls) + 2.4, 8.0), 12.5), 5.2), layout="constrained")
        axs = np.atleast_1d(fig.subplots(1, len(ctrls), sharey=True, squeeze=False)[0])
        cmap = matplotlib.colormaps["viridis"].with_extremes(bad="lightgrey")
        for ax, c in zip(axs, ctrls):
            im = ax.imshow(grids[c], origin="lower", aspect="auto", cmap=cmap, vmin=vmin, vmax=vmax)
            ax.set_xticks(range(len(xs)), [f"{v:g}" if _num(v) is not None else str(v) for v in xs],
                          rotation=45 if len(xs) > 6 else 0)
            ax.set_yticks(range(len(ys)), [f"{v:g}" if _num(v) is not None else str(v) for v in ys])
            ax.set_xlabel(label(xk))
            ax.set_title(c)
            ax.grid(False)
            if annotate:
                for (j, i), v in np.ndenumerate(grids[c]):
                    ax.text(i, j, f"{v:.3g}" if np.isfinite(v) else "-", ha="center", va="center", fontsize=8,
                            color="white" if np.isfinite(v) and v < (vmin + vmax) / 2 else "black")
        axs[0].set_ylabel(label(yk2))
        fig.colorbar(im, ax=list(axs), label=label(metric))
        fig.suptitle(f"{title}: {metric} (mean over seeds; grey: no ok run)")
        fig.savefig(path, dpi=DPI)
    return path


def plot_table(table, *, x: list[str] | None = None, y: str | None = None, out=None) -> list[Path]:
    """`hil sweep plot`: the PNGs of a saved table (``.csv`` or ``.parquet``), beside it by default."""
    rows = read_table(table)
    meta = table_meta(table)
    if not meta.get("axes") and not x:
        raise ValueError(f"{table}: no sweep.json beside it names the swept keys: give --x KEY")
    out = Path(out) if out else Path(table).parent
    out.mkdir(parents=True, exist_ok=True)
    return sweep_plots(rows, meta, out, x=x, y=y)


__all__ = ["sweep_plots", "plot_table", "line_plot", "heatmap", "label"]
