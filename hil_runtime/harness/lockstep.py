"""A whole run in one process: simulated vehicle ECU + runtime on a python-can virtual bus, lockstep.

This is what ``hil demo`` and ``hil compare`` use (the only place besides ``hil sim`` where the
runtime and the simulator are composed). Every run writes into its run folder:
``bus.log`` (candump format: ``python -m can.player`` and ``cantools decode`` read it),
``runtime_trace.arrows``, ``truth_trace.arrows`` (streamed as the run goes), ``summary.json`` (replaced
every second while it runs, ``exit_reason: running``; the metrics at the end) and, unless off,
``recording.rrd``. Ctrl-C, SIGTERM or an error inside the loop end the run, not the files: they are
written for the ticks that ran, with ``exit_reason`` in the summary.
"""
from __future__ import annotations

import contextlib
import itertools
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field, replace
from pathlib import Path

from ..canio.buslog import BusLog
from ..canio.virtual import LockstepVirtualBus, accept_only
from ..canio.secoc import key_from_environment, throwaway_key, write_run_key
from ..config.scenario import Scenario
from ..analysis.metrics import traction_metrics
from ..analysis.metrics_braking import braking_metrics
from ..nodeio import RunEnd, exit_code, run_loop
from ..nodeio.summary import LiveSummary, write_json_atomic
from ..plan import NodeWiring, RunOptions, RunPlan, resolve
from ..runtime.build import build_runtime

_channels = itertools.count()


@dataclass
class RunResult:
    scenario: Scenario
    controller: str
    out_dir: Path
    runtime: dict                     # runtime trace arrays
    truth: dict                       # simulator trace arrays
    summary: dict
    files: dict = field(default_factory=dict)
    wall_s: float = 0.0
    node: object = None               # the RuntimeNode (keep_node=True), e.g. for timing figures
    recorder: object = None           # still open when serving (close it when the user is done)


def run_lockstep(plan: RunPlan, out_dir: Path, options: RunOptions = RunOptions(), *, progress=None,
                 between_ticks=None, keep_node: bool = False) -> RunResult:
    """Run ``plan`` for its scenario's duration; returns traces and the summary.

    ``options``: the run's optional parts (recording, bus log name, XCP on its own bus on the run's channel,
    calibration, the V2X key: default $HIL_V2X_KEY / $HIL_V2X_KEY_FILE, else a throw-away key for this run,
    written to the run folder as ``v2x_key.hex`` for ``hil replay``; ``pace_s``: lockstep paced at that wall
    period, as a real-time run would be: the results are the same, only the timing figures change).
    ``between_ticks(k, node)``: called after tick k with the runtime node (e.g. an XCP master acting while
    the run waits); ``keep_node``: the result keeps the RuntimeNode."""
    from sim_ecu.build import build_sim  # deferred: sim_ecu, at its composition point (the runtime never imports it)
    sc = plan.scenario
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    channel = options.channel or f"hil-demo-{next(_channels)}-{id(plan)}"
    files = {"bus_log": out_dir / options.bus_log_name}
    key = options.secoc_key or key_from_environment() or throwaway_key()     # both nodes: one process, one key
    options = replace(options, secoc_key=key)
    files["v2x_key"] = write_run_key(out_dir, key)                      # for `hil replay` of this run's log
    recorder_rt, recorder_sim, rrd = open_recorders(plan, out_dir, options.rerun)
    if rrd:
        files["recording"] = rrd
    buslog = BusLog(files["bus_log"], dbc=plan.interface.protocol.paths[0])
    end = RunEnd()
    wall0 = time.perf_counter()
    build_s = 0.0
    xcp = options.xcp
    try:
        xcp_on = xcp is not None and xcp.enabled
        with LockstepVirtualBus(channel=channel) as sim_bus, LockstepVirtualBus(channel=channel) as rt_bus, \
                (LockstepVirtualBus(channel=channel) if xcp_on else contextlib.nullcontext()) as xcp_bus:
            if xcp_on:
                accept_only(xcp_bus, [xcp.request_id])       # the XCP server hears its requests only
            runtime = build_runtime(plan, NodeWiring(bus=rt_bus, buslog=buslog, recorder=recorder_rt,
                                                     xcp_bus=xcp_bus), options)
            sim = build_sim(plan.sim, NodeWiring(bus=sim_bus, recorder=recorder_sim), options)
            build_s = time.perf_counter() - wall0        # compiling is not part of the loop's speed
            stream_traces(plan, out_dir, runtime, sim, end)
            step_lockstep(plan, runtime, sim, rt_bus, end, options.pace_s, between_ticks, progress)
    finally:
        server = getattr(getattr(runtime, "live", None), "server", None) if "runtime" in locals() else None
        if server is not None:
            server.close()
        buslog.close()
        serving = options.rerun.strip().startswith("serve")
        for r in (recorder_rt, recorder_sim):
            if r is not None and not serving:
                r.close()
    wall = time.perf_counter() - wall0 - build_s
    rt, truth, summary = write_run(plan, out_dir, files, (runtime, sim, end), (wall, build_s))
    return RunResult(sc, plan.controller, out_dir, rt, truth, summary, files, wall, runtime if keep_node else None,
                     recorder_rt if serving else None)


def write_run(plan: RunPlan, out_dir: Path, files: dict, nodes: tuple, times: tuple) -> tuple[dict, dict, dict]:
    """Both traces and ``summary.json`` of a one-process run (``nodes``: runtime, simulator, RunEnd; ``times``:
    loop and build wall time [s]); adds their paths to ``files``; returns (runtime, truth, summary)."""
    (runtime, sim, end), (wall, build_s) = nodes, times
    for name, node, file in (("runtime_trace", runtime, "runtime_trace.arrows"),
                             ("truth_trace", sim, "truth_trace.arrows")):
        files[name] = node.trace.save(out_dir / file)
    rt, truth = runtime.trace.arrays(), sim.trace.arrays()
    summary = {**run_head(plan, sim, wall, build_s), "exit_reason": str(end), "exit_code": exit_code(end),
               "runtime": runtime.summary(), "sim": sim.summary(), **run_metrics(plan, rt, truth)}
    files["summary"] = write_json_atomic(out_dir / "summary.json", summary, default=_jsonable)
    return rt, truth, summary


def run_head(plan: RunPlan, sim, wall_s: float, build_s: float) -> dict:
    """The first keys of a one-process run's summary: what ran, for how long [s], how fast."""
    sc = plan.scenario
    sim_time = sim.counters.ticks * sc.tick_s
    return {"scenario": sc.name, "kind": sc.kind, "controller": plan.controller,
            "vehicle": {"name": plan.plant_vehicle.name, "drivetrain": plan.plant_vehicle.drivetrain},
            "sim_time_s": sim_time,
            "wall_time_s": wall_s, "build_time_s": build_s,
            "real_time_factor": sim_time / wall_s if wall_s > 0 else float("inf")}


def stream_traces(plan: RunPlan, out_dir: Path, runtime, sim, end: RunEnd) -> None:
    """Both traces stream into the run folder; ``summary.json`` (no metrics yet) follows the runtime's."""
    wall0 = time.perf_counter()
    live = LiveSummary(out_dir / "summary.json", lambda: {**run_head(plan, sim, time.perf_counter() - wall0, 0.0),
                                                          "runtime": runtime.summary(), "sim": sim.summary()},
                       default=_jsonable, io=runtime.trace.submit)
    runtime.trace.stream_to(out_dir / "runtime_trace.arrows", on_flush=live.write)
    sim.trace.stream_to(out_dir / "truth_trace.arrows")


def run_metrics(plan: RunPlan, rt: dict, truth: dict) -> dict:
    """``{"metrics": ...}`` of the run's kind, or ``{"metrics_error": ...}`` (a cut-short run still has a summary)."""
    sc = plan.scenario
    try:
        if sc.kind == "traction":
            veh = plan.plant_vehicle
            return {"metrics": traction_metrics(truth, rt, radius_m=veh.wheel.radius_m,
                                                driven_axles=tuple(d.axle for d in veh.drives))}
        return {"metrics": braking_metrics(truth, rt, plan.track, plan.plant_vehicle, sc)}
    except Exception as exc:  # noqa: BLE001 - a cut-short run still writes its summary
        return {"metrics_error": f"{type(exc).__name__}: {exc}"}


def step_lockstep(plan: RunPlan, runtime, sim, rt_bus, end: RunEnd, pace_s=None, between_ticks=None,
                  progress=None) -> None:
    """The lockstep loop of one process: tick k of the simulator, then the runtime's frames of it."""
    n_ticks = plan.n_ticks
    t_next = time.perf_counter()
    with run_loop(end):
        for k in range(n_ticks):
            end.check()                      # Ctrl-C / SIGTERM: stop here, between ticks
            sim.begin_tick(k)
            while (m := rt_bus.recv(0.0)) is not None:
                runtime.handle(m)
            sim.end_tick(k)
            if between_ticks is not None:
                between_ticks(k, runtime)
            if pace_s:
                t_next += pace_s
                time.sleep(max(0.0, t_next - time.perf_counter()))
            if progress and k % 100 == 0:
                progress(k, n_ticks)


def open_recorders(plan: RunPlan, out_dir: Path, rerun: str):
    """(runtime recorder, simulator recorder, .rrd path) of a one-process run; Nones when ``rerun`` is off."""
    if rerun == "off":
        return None, None, None
    from ..recorder.session import RecordingOptions, make_recorders     # deferred: rerun-sdk loads only if recorded
    opts = RecordingOptions(gps_origin_deg=plan.scenario.gps_origin_deg)
    return make_recorders(rerun, out_dir, plan.scenario, plan.plant_vehicle, plan.track, plan.controller,
                          interface=plan.interface, options=opts)


def _run_timed(sc: Scenario, controller: str, out_dir: Path, kwargs: dict) -> tuple[RunResult, float]:
    """One run of ``run_lockstep_many`` (in a worker process: the plan is resolved there)."""
    t0 = time.perf_counter()
    options = RunOptions(**kwargs.pop("options", {}))
    res = run_lockstep(resolve(sc, controller, **kwargs), out_dir, options)
    return res, time.perf_counter() - t0


def run_lockstep_many(runs: list[tuple], jobs: int = 1, done=None) -> list[tuple[RunResult, float]]:
    """``runs``: (scenario, controller, out_dir[, keywords]) each, the keywords those of ``plan.resolve``
    (interface, dbc, cli_overrides) and ``options`` (a dict of RunOptions fields); returns (result, wall [s])
    in the same order. ``jobs`` > 1: that many at a time in worker processes (spawn: fresh interpreters,
    no thread of this process forked); every run is bit-reproducible, so results do not depend on
    ``jobs``. ``done(i, result, wall_s)`` is called as each finishes."""
    args = [(r[0], r[1], Path(r[2]), dict(r[3]) if len(r) > 3 else {}) for r in runs]
    out: list = [None] * len(args)
    jobs = max(1, min(int(jobs), len(args)))
    if jobs == 1:
        for i, a in enumerate(args):
            out[i] = _run_timed(*a)
            if done:
                done(i, *out[i])
        return out
    with ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
        futures = {pool.submit(_run_timed, *a): i for i, a in enumerate(args)}
        for fut in as_completed(futures):
            i = futures[fut]
            out[i] = fut.result()
            if done:
                done(i, *out[i])
    return out


def _jsonable(x):
    try:
        return float(x)
    except (TypeError, ValueError):
        return str(x)
