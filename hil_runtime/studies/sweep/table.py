"""The sweep table: one flat row per case, ``table.csv`` (rewritten as rows arrive) and ``table.parquet``.

Columns: ``case_index``, ``case_id``, ``controller``, ``seed``, every swept key path (its dotted
name), ``status`` (ok | failed), ``error``, ``wall_s`` (the task, scenario build to summary [s]),
``loop_wall_s`` (the lockstep loop alone [s]), ``solver_failures``, ``fallback_ticks_torque``,
``fallback_ticks_brake``, then the run's metrics (``summary["metrics"]``, nested keys joined by
dots; traction and braking runs have different ones, a missing one is NaN). ``sweep.json`` beside
the table names the swept keys (``plots`` reads it).
"""
from __future__ import annotations

import csv
import json
import math
import numbers
import os
from pathlib import Path

HEAD = ("case_index", "case_id", "controller", "seed")
TAIL = ("status", "error", "wall_s", "loop_wall_s", "exit_reason", "solver_failures", "fallback_ticks_torque",
        "fallback_ticks_brake")
TEXT_COLUMNS = {"case_id", "controller", "status", "error", "exit_reason"}
TIMING_COLUMNS = ("wall_s", "loop_wall_s")          # differ from run to run; everything else is reproducible
CSV_NAME, PARQUET_NAME, META_NAME = "table.csv", "table.parquet", "sweep.json"
NAN = float("nan")


def flatten(d: dict, prefix: str = "") -> dict:
    """Nested mappings to dotted keys; bools to 0/1, lists to JSON text, None to NaN."""
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, key + "."))
        else:
            out[key] = cell(v)
    return out


def cell(v):
    """A value as a table cell: int, float or text (bools 0/1, lists JSON, None NaN, numpy scalars unwrapped)."""
    if v is None:
        return NAN
    if isinstance(v, str):
        return v
    if isinstance(v, (bool, numbers.Integral)) or type(v).__name__ == "bool_":
        return int(v)
    if isinstance(v, numbers.Real):
        return float(v)
    if isinstance(v, (list, tuple, dict)):
        return json.dumps(v, default=str)
    return str(v)


def columns(rows: list[dict], axes: list[str]) -> list[str]:
    """HEAD, the swept keys, TAIL, then every other key in order of first appearance."""
    cols = list(dict.fromkeys([*HEAD, *axes, *TAIL]))
    seen = set(cols)
    for r in rows:
        for k in r:
            if k not in seen:
                seen.add(k)
                cols.append(k)
    return cols


def sort_rows(rows: list[dict]) -> list[dict]:
    return sorted(rows, key=lambda r: int(r["case_index"]))


def write_csv(path: Path, rows: list[dict], axes: list[str]) -> Path:
    """Rewrite the whole table (sorted by case index), atomically: a reader never sees half a file."""
    rows = sort_rows(rows)
    cols = columns(rows, axes)
    tmp = Path(path).with_suffix(".csv.tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in rows:
            w.writerow([_text(r.get(c, "" if c in TEXT_COLUMNS else NAN)) for c in cols])
    os.replace(tmp, path)
    return Path(path)


def _text(v) -> str:
    if isinstance(v, float):
        return repr(v)           # round-trips exactly; nan -> 'nan'
    return str(v)


def _parse(col: str, s: str):
    if col in TEXT_COLUMNS:
        return s
    if s == "":
        return NAN
    try:
        f = float(s)
    except ValueError:
        return s
    return int(f) if f.is_integer() and "." not in s and "e" not in s.lower() and "n" not in s.lower() else f


def read_csv(path) -> list[dict]:
    with open(path, newline="") as fh:
        return [{k: _parse(k, v) for k, v in r.items()} for r in csv.DictReader(fh)]


def write_parquet(path: Path, rows: list[dict], axes: list[str], meta: dict | None = None) -> Path:
    """The table as Parquet: numeric columns float64 (int64 where every value is an integer), the rest text;
    ``meta`` goes into the schema metadata (key ``hil_sweep``)."""
    import pyarrow as pa           # deferred: pyarrow loads only for the Parquet table
    import pyarrow.parquet as pq   # deferred: pyarrow
    rows = sort_rows(rows)
    cols = columns(rows, axes)
    arrays = {}
    for c in cols:
        vals = [r.get(c, "" if c in TEXT_COLUMNS else NAN) for r in rows]
        numeric = c not in TEXT_COLUMNS and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals)
        if numeric and all(isinstance(v, int) for v in vals):
            arrays[c] = pa.array(vals, pa.int64())
        elif numeric:
            arrays[c] = pa.array([float(v) for v in vals], pa.float64())
        else:
            arrays[c] = pa.array([v if isinstance(v, str) else _text(v) for v in vals], pa.string())
    table = pa.table(arrays)
    if meta:
        table = table.replace_schema_metadata({"hil_sweep": json.dumps(meta)})
    pq.write_table(table, path)
    return Path(path)


def read_parquet(path) -> list[dict]:
    import pyarrow.parquet as pq   # deferred: pyarrow loads only for the Parquet table
    rows = pq.read_table(path).to_pylist()
    return [{k: (NAN if v is None and k not in TEXT_COLUMNS else ("" if v is None else v)) for k, v in r.items()}
            for r in rows]


def read_table(path) -> list[dict]:
    """A sweep table, ``.csv`` or ``.parquet``."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no such table (a sweep folder holds {CSV_NAME} and {PARQUET_NAME})")
    return read_parquet(p) if p.suffix == ".parquet" else read_csv(p)


def table_meta(path) -> dict:
    """What ``sweep.json`` beside the table says (swept keys, controllers); {} if there is none."""
    p = Path(path)
    side = p.parent / META_NAME
    if side.is_file():
        return json.loads(side.read_text())
    if p.suffix == ".parquet":
        import pyarrow.parquet as pq   # deferred: pyarrow loads only for the Parquet table
        md = pq.read_schema(p).metadata or {}
        if b"hil_sweep" in md:
            return json.loads(md[b"hil_sweep"])
    return {}


def same(a, b) -> bool:
    """Cell equality with NaN == NaN."""
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


__all__ = ["HEAD", "TAIL", "TIMING_COLUMNS", "CSV_NAME", "PARQUET_NAME", "META_NAME", "flatten", "cell",
           "write_csv", "read_csv", "write_parquet", "read_parquet", "read_table", "table_meta", "same", "sort_rows"]
