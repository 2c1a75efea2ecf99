"""Run a sweep's cases on Dask: a local cluster of worker processes (one thread each) or the
scheduler at ``--scheduler``/``$DASK_SCHEDULER_ADDRESS``.

Each task is one ``run_lockstep`` (``run_case``) and returns one flat row; a failed run is a row
with its error, never the end of the sweep. Rows are written to ``table.csv`` as they arrive (the
whole file, sorted by case index, so the table never depends on the number of workers) and to
``table.parquet`` at the end. A sweep folder given again (``out``) is resumed: cases whose id is
in its table with status ok are not run again. One exception stops the sweep: a run that fails on
an unknown key under a swept path (``sensors.bias.gps_positon_m``), a typo in the sweep file
that only the simulator's own config can tell.
"""
from __future__ import annotations

import json
import shutil
import tempfile
import time
import traceback
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from ...config.loader import ConfigError
from .cluster import ClusterWait, WorkerWatch, open_client
from .design import Case, Sweep, build_scenario
from .table import CSV_NAME, META_NAME, PARQUET_NAME, cell, flatten, read_csv, sort_rows, write_csv, write_parquet


@dataclass(frozen=True)
class SweepRun:
    """How ``run_sweep`` runs: ``workers`` local processes (None: the default) or the dask ``scheduler``
    at that address, keep each run's folder (``keep_runs``), the plots (``plots``; axes ``plot_x``,
    ``plot_y``: None = the sweep's own), and how long it waits on the cluster (``wait``)."""
    workers: int | None = None
    scheduler: str | None = None
    keep_runs: bool = False
    plots: bool = True
    plot_x: list[str] | None = None
    plot_y: str | None = None
    wait: ClusterWait = ClusterWait()


@dataclass
class SweepResult:
    """What ``run_sweep`` did: the table's rows (sorted by case index) and the counts of this call."""
    out_dir: Path
    rows: list[dict]
    ran: int                                        # cases run now
    skipped: int                                    # cases already ok in the table
    failed: int                                     # of the table's rows
    elapsed_s: float                                # first submit to last result [s]
    workers: int
    files: dict = field(default_factory=dict)
    lost_workers: int = 0                           # workers that died during this call

    @property
    def runs_per_min(self) -> float:
        return 60.0 * self.ran / self.elapsed_s if self.elapsed_s > 0 else float("nan")


def _print(text: str) -> None:
    print(text, flush=True)


def _one_line(exc: BaseException) -> str:
    text = "; ".join(s.strip() for s in str(exc).splitlines() if s.strip())
    if not isinstance(exc, ValueError):          # ConfigError is a ValueError: it names file and key
        where = next((f" (at {Path(f.filename).name}:{f.lineno} in {f.name})"
                      for f in reversed(traceback.extract_tb(exc.__traceback__))
                      if "hil_runtime" in f.filename or "sim_ecu" in f.filename), "")
        text = f"{type(exc).__name__}: {text or repr(exc)}{where}"
    return text if len(text) <= 500 else text[:497] + "..."


def summary_row(summary: dict) -> dict:
    """The table cells of one run's summary."""
    ok = summary.get("exit_code", 1) == 0 and "metrics_error" not in summary
    error = "" if ok else summary.get("metrics_error") or summary.get("exit_reason", "")
    fb = (summary.get("sim") or {}).get("fallback_ticks") or {}
    row = {"status": "ok" if ok else "failed", "error": error, "loop_wall_s": cell(summary.get("wall_time_s")),
           "exit_reason": str(summary.get("exit_reason", "")),
           "solver_failures": cell((summary.get("runtime") or {}).get("solver_failures", 0)),
           "fallback_ticks_torque": cell(fb.get("torque", 0)), "fallback_ticks_brake": cell(fb.get("brake", 0))}
    row.update(flatten(summary.get("metrics") or {}))
    return row


def case_row(case: Case) -> dict:
    return {"case_index": case.index, "case_id": case.id, "controller": case.controller, "seed": case.seed,
            **{k: cell(v) for k, v in case.values.items()}}


def run_case(case: Case, run_dir: str | None = None, topic: str | None = None) -> dict:
    """The Dask task: build the case's scenario, run it in lockstep (no recording) into ``run_dir``
    (None: a temporary folder, removed afterwards) and return its row. Never raises.

    With ``topic`` (on a cluster) the row is also published to the scheduler under that event topic before the
    task returns, and a task that finds its own row there returns that copy instead of running again: a
    result its worker finished but died holding (not yet fetched by the client) is not recomputed."""
    worker = _current_worker()
    shared = worker is not None and topic is not None
    kept = _scheduler_copy(worker, topic) if shared else None
    if kept is not None:
        return {**kept, "_copy": True}
    row = _run(case, run_dir)
    row["_worker"] = str(worker.name) if worker is not None else None   # `dask worker --name`, else its address
    if shared:
        _publish(worker, topic, row)
    return row


def _run(case: Case, run_dir: str | None) -> dict:
    t0 = time.perf_counter()
    row = case_row(case)
    out = Path(run_dir) if run_dir else Path(tempfile.mkdtemp(prefix=f"hil_sweep_{case.id}_"))
    try:
        from ...plan import resolve                       # deferred: casadi (the controllers) loads only in a run
        from ...harness.lockstep import run_lockstep      # deferred: casadi, as above
        res = run_lockstep(resolve(build_scenario(case), case.controller), out)
        row.update(summary_row(res.summary))
    except Exception as exc:  # noqa: BLE001 - a failed run is a row
        row.update(status="failed", error=_one_line(exc))
        if isinstance(exc, ConfigError):
            row["_config"] = (exc.path, exc.message)
    finally:
        if not run_dir:
            shutil.rmtree(out, ignore_errors=True)
    row["wall_s"] = time.perf_counter() - t0
    return row


def _current_worker():
    """The Dask worker running this task; None outside one (or without dask/distributed)."""
    try:
        from distributed import get_worker      # deferred: dask/distributed, as in the runner
        return get_worker()
    except (ImportError, ValueError):
        return None


def _scheduler_copy(worker, topic: str) -> dict | None:
    """This task's row as published to the scheduler by an earlier execution of the same key; None if none."""
    from distributed import get_client          # deferred: dask/distributed (there is a worker: it imports)
    try:
        key, events = worker.get_current_task(), get_client().get_events(topic)
    except ValueError:                          # no client for this task: nothing to look up, the case runs
        return None
    return next((msg["row"] for _, msg in reversed(events) if isinstance(msg, dict) and msg.get("key") == key),
                None)


def _publish(worker, topic: str, row: dict) -> None:
    """Send the row to the scheduler (``Worker.log_event``) ahead of the task's result, on the same stream."""
    if "_config" in row:                                    # (path, message): plain text for msgpack
        row = {**row, "_config": [str(v) for v in row["_config"]]}
    worker.log_event(topic, {"key": worker.get_current_task(), "row": row})


def _previous(out: Path, sweep: Sweep) -> tuple[dict[str, dict], int]:
    """The ok rows of an existing table (case index renumbered from the design) and the number of
    its failed rows (run again). A row of another sweep is an error: the table must not mix designs."""
    p = out / CSV_NAME
    if not p.is_file():
        return {}, 0
    by_id = {c.id: c for c in sweep.cases}
    rows = read_csv(p)
    foreign = [r for r in rows if r.get("case_id") not in by_id]
    if foreign:
        raise ValueError(f"{p}: {len(foreign)} of its {len(rows)} rows are no case of {sweep.source} (another "
                         "sweep file, other base: values or --quick); give another --out")
    ok = {r["case_id"]: {**r, "case_index": by_id[r["case_id"]].index} for r in rows if r.get("status") == "ok"}
    return ok, len(rows) - len(ok)


def _design_error(config: tuple[str, str], sweep: Sweep) -> ConfigError | None:
    """A run's 'unknown key' under a path the sweep sets: the sweep file's error, not the case's."""
    path, message = config
    if not message.startswith("unknown key"):
        return None
    for k, key in sweep.where.items():
        if k == path or k.startswith(path + ".") or k.startswith(path + "["):
            return ConfigError(sweep.source, key, f"{message} (from the first run that built {path})")
    return None


def _fmt_eta(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


def _values_text(case: Case) -> str:
    return " ".join(f"{k}={v:g}" if isinstance(v, (int, float)) else f"{k}={v}" for k, v in case.values.items())


def write_meta(out: Path, sweep: Sweep) -> Path:
    meta = {"name": sweep.name, "file": sweep.source, "description": sweep.spec.description,
            "scenario": sweep.scenario_name, "controllers": sweep.controllers, "axes": sweep.axes,
            "linked": sweep.linked, "design": sweep.spec.design, "repeats": sweep.spec.repeats,
            "cases": len(sweep.cases)}
    (out / META_NAME).write_text(json.dumps(meta, indent=2) + "\n")
    src = Path(sweep.source)
    if src.resolve() != (out / "sweep.yaml").resolve():
        shutil.copyfile(src, out / "sweep.yaml")
    return out / META_NAME


def run_sweep(sweep: Sweep, out, run: SweepRun = SweepRun(), *, log=None) -> SweepResult:
    """Run every case of ``sweep`` not yet ok in ``out``'s table (``run``: workers, scheduler, plots);
    returns the whole table. Nothing is written before the cluster answered: a scheduler that cannot be
    reached (``cluster.SchedulerUnreachable``) leaves no sweep folder behind."""
    log = log or _print
    out = Path(out)
    rows, n_failed_before = _previous(out, sweep)
    todo = [c for c in sweep.cases if c.id not in rows]
    log(f"hil sweep: {sweep.name}, {len(sweep.cases)} cases ({sweep.spec.design}: "
        f"{', '.join(sweep.axes) or 'no axes'}; {', '.join(sweep.controllers)}) into {out}")
    if rows or n_failed_before:
        log(f"resume: {len(rows)} cases already ok in {CSV_NAME} (skipped), {len(todo)} to run"
            + (f" ({n_failed_before} failed before)" if n_failed_before else ""))
    slots, elapsed, lost = 0, 0.0, 0
    if todo:
        with open_client(run.workers, run.scheduler, len(todo), log, run.wait) as (client, slots):
            meta, csv_path = _start_folder(out, sweep, rows)
            elapsed, lost = _run_todo(client, sweep, todo, rows, out, run, log)
    else:
        meta, csv_path = _start_folder(out, sweep, rows)
    table = sort_rows(list(rows.values()))
    write_csv(csv_path, table, sweep.columns)
    pq_meta = {"name": sweep.name, "axes": sweep.axes, "linked": sweep.linked, "controllers": sweep.controllers}
    files = {"csv": csv_path, "parquet": write_parquet(out / PARQUET_NAME, table, sweep.columns, meta=pq_meta),
             "meta": meta}
    res = SweepResult(out, table, len(todo), len(sweep.cases) - len(todo),
                      sum(r.get("status") != "ok" for r in table), elapsed, slots, files, lost)
    if run.plots:
        from .plots import sweep_plots   # deferred: sweep.plots -> analysis.figures (plotting)
        try:
            files["plots"] = sweep_plots(table, pq_meta, out, x=run.plot_x, y=run.plot_y)
        except Exception as exc:  # noqa: BLE001 - the table is written; a plot must not lose the summary
            log(f"plots: none ({_one_line(exc)})")
            files["plots"] = []
    rate = f", {res.runs_per_min:.1f} runs/min on {slots} worker(s)" if todo else ""
    n_ok = sum(rows[c.id].get("status") == "ok" for c in todo)
    log(f"done: {res.ran} runs ({n_ok} ok), {res.skipped} skipped, {res.failed} failed in the table; "
        f"{elapsed:.1f} s{rate}" + (f"; {lost} worker(s) lost on the way" if lost else ""))
    log(f"table: {csv_path}, {files['parquet']}")
    if files.get("plots"):
        log("plots: " + ", ".join(str(p) for p in files["plots"]))
    return res


def _start_folder(out: Path, sweep: Sweep, rows: dict) -> tuple[Path, Path]:
    """The sweep folder with its sweep.json, sweep.yaml and the table so far; (meta, table.csv)."""
    out.mkdir(parents=True, exist_ok=True)
    return write_meta(out, sweep), write_csv(out / CSV_NAME, list(rows.values()), sweep.columns)


def _run_todo(client, sweep, todo, rows, out, run: SweepRun, log) -> tuple[float, int]:
    """Submit ``todo`` and collect rows into ``rows`` (id -> row) as they arrive; each future is released once
    its row is in table.csv (a worker that dies later holds nothing of this sweep's to recompute). Lost
    workers and no worker at all are said (``cluster.WorkerWatch``). Returns (first submit to last result
    [s], workers lost)."""
    from distributed import as_completed   # deferred: dask/distributed
    csv_path = out / CSV_NAME
    t0 = time.perf_counter()
    run_dir = (lambda c: str(out / "runs" / f"{c.id}_{c.controller}")) if run.keep_runs else (lambda c: None)
    token = uuid.uuid4().hex[:8]             # this call's tasks: another sweep on the scheduler has its own
    topic = f"hil_sweep-{token}"             # each finished row is also kept by the scheduler (``run_case``)
    futures = {client.submit(run_case, c, run_dir(c), topic, key=f"hil_sweep-{c.id}-{token}"): c for c in todo}
    watch = WorkerWatch(client, {f.key: f"{c.id} {c.controller}" for f, c in futures.items()}, run.wait)
    done = as_completed(futures)
    n_done = n_failed = 0
    try:
        while not done.is_empty():
            for line in watch.check(len(futures)):
                log(line)
            if not done.has_ready():
                time.sleep(0.05)
                continue
            fut = next(done)
            c = futures.pop(fut)
            try:
                row = fut.result()
            except Exception as exc:  # noqa: BLE001 - e.g. the worker died: the case fails, the sweep goes on
                row = {**case_row(c), "status": "failed", "error": _one_line(exc), "wall_s": float("nan")}
            fut.release()                    # the row is here: the cluster may forget the result
            config, worker, copy = row.pop("_config", None), row.pop("_worker", None), row.pop("_copy", False)
            rows[c.id] = row
            n_done += 1
            n_failed += row["status"] != "ok"
            write_csv(csv_path, list(rows.values()), sweep.columns)
            dt = time.perf_counter() - t0
            eta = _fmt_eta(dt / n_done * (len(todo) - n_done))
            log(f"[{n_done}/{len(todo)}] failed {n_failed}, ETA {eta} | {row['status']:6s} {c.id} {c.controller} "
                f"{_values_text(c)} ({row['wall_s']:.1f} s" + (f", worker {worker}" if worker else "")
                + (", the scheduler's copy: not run again)" if copy else ")")
                + (f": {row['error']}" if row["error"] else ""))
            err = _design_error(config, sweep) if config else None
            if err is not None:
                client.cancel(list(futures))
                raise err
    except KeyboardInterrupt:
        client.cancel(list(futures))
        log(f"interrupted: {len(rows)} rows in {csv_path}; run again with --out {out} to go on")
        raise
    except BaseException:
        client.cancel(list(futures))
        raise
    finally:
        for line in watch.check(len(futures), poll_s=float("inf")):    # a loss reported just before the end
            log(line)
        watch.close()
    return time.perf_counter() - t0, len(watch.lost)


__all__ = ["SweepRun", "run_sweep", "run_case", "open_client", "SweepResult", "summary_row", "ClusterWait"]
