"""`hil export RUN_DIR --csv|--mf4`: a run folder's traces as CSV files or one ASAM MDF4 file.

- CSV: ``runtime_trace.csv`` and ``truth_trace.csv``, one column per trace key in the trace's
  order (the key carries the unit: ``speed_mps``, ``brake_pressure_bar``, ``t_s``), one row per
  tick, values with 17 significant digits (they read back bit-identical), ``nan`` where missing.
- MF4: ``traces.mf4`` (MDF 4.10) with two channel groups, ``runtime`` and ``truth``; each trace key
  is a float64 channel named ``<group>.<key>`` (e.g. ``truth.speed_mps``) with its unit in the
  channel's unit field (``m/s``) and the group's ``t_s`` as its time base; the header comment
  names the scenario, controller and run folder.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..runtime.trace import find_trace, load_trace

# the streamed traces (runs before them: the same names as .npz, read as well)
TRACES = (("runtime", "runtime_trace.arrows"), ("truth", "truth_trace.arrows"))

# key suffix -> unit, longest first wins (speed_mps2 before speed_mps)
_UNITS = (("_rad_s", "rad/s"), ("_mps2", "m/s^2"), ("_mps", "m/s"), ("_kph", "km/h"), ("_rpm", "1/min"),
          ("_Nm", "N*m"), ("_bar", "bar"), ("_pct", "%"), ("_deg", "deg"), ("_rad", "rad"), ("_1pm", "1/m"),
          ("_N", "N"), ("_m", "m"), ("_s", "s"), ("_us", "us"))


def unit_of(key: str) -> str:
    """The unit a trace key names by its suffix ('' for counts, flags and ratios)."""
    for suffix, unit in _UNITS:
        if key.endswith(suffix):
            return unit
    return ""


def load_run_traces(run_dir) -> dict[str, dict[str, np.ndarray]]:
    """{"runtime": {...}, "truth": {...}} of a run folder; a missing file is a FileNotFoundError
    naming it."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"{run_dir}: not a run folder")
    out = {}
    for group, name in TRACES:
        try:
            p = find_trace(run_dir / name)
        except FileNotFoundError:
            raise FileNotFoundError(f"{run_dir / name}: missing (a run folder holds runtime_trace.arrows, "
                                    "truth_trace.arrows, summary.json)") from None
        out[group] = load_trace(p)
    return out


def export_csv(run_dir, out_dir=None) -> list[Path]:
    """Write runtime_trace.csv and truth_trace.csv into ``out_dir`` (default: the run folder)."""
    traces = load_run_traces(run_dir)
    out_dir = Path(out_dir or run_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for group, name in TRACES:
        tr = traces[group]
        keys = list(tr)
        p = out_dir / (Path(name).stem + ".csv")
        data = np.column_stack([tr[k] for k in keys]) if keys else np.empty((0, 0))
        np.savetxt(p, data, fmt="%.17g", delimiter=",", header=",".join(keys), comments="")
        paths.append(p)
    return paths


def export_mf4(run_dir, out_dir=None, name: str = "traces.mf4") -> Path:
    """Write both traces into one MDF4 file (see the module doc); needs asammdf."""
    try:
        from asammdf import MDF, Signal   # deferred: asammdf loads only for an MF4 export
    except ImportError as exc:
        raise ValueError("hil export --mf4 needs the asammdf package (pip install asammdf)") from exc
    run_dir = Path(run_dir)
    traces = load_run_traces(run_dir)
    out_dir = Path(out_dir or run_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    summary = {}
    if (run_dir / "summary.json").exists():
        summary = json.loads((run_dir / "summary.json").read_text())
    mdf = MDF(version="4.10")
    mdf.header.comment = (f"hil_runtime run {run_dir.resolve().name}: scenario {summary.get('scenario', '?')}, "
                          f"controller {summary.get('controller', '?')}; channels <group>.<trace key>, "
                          "time base: the trace's t_s [s]")
    for group, _ in TRACES:
        tr = traces[group]
        if "t_s" not in tr:
            raise ValueError(f"{run_dir / (group + '_trace.arrows')}: no t_s column (the time base)")
        t = np.asarray(tr["t_s"], dtype=np.float64)
        sigs = [Signal(samples=np.asarray(v, dtype=np.float64), timestamps=t, name=f"{group}.{k}", unit=unit_of(k),
                       comment=f"{group} trace key {k}", master_metadata=("t_s", 1))   # 1: time master
                for k, v in tr.items() if k != "t_s"]
        mdf.append(sigs, acq_name=group, comment=f"{group} trace of {run_dir.name}")
    p = out_dir / name
    mdf.save(p, overwrite=True)
    mdf.close()
    return p


__all__ = ["export_csv", "export_mf4", "load_run_traces", "unit_of"]
