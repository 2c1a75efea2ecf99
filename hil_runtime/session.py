"""A whole run in one process: simulated vehicle ECU + runtime on a python-can virtual bus, lockstep.

This is what ``hil demo`` and ``hil compare`` use (the only place besides ``hil sim`` where the
runtime and the simulator are composed). Every run writes into its run folder:
``bus.log`` (candump format: ``python -m can.player`` and ``cantools decode`` read it),
``runtime_trace.npz``, ``truth_trace.npz``, ``summary.json`` and, unless off, ``recording.rrd``.
Ctrl-C, SIGTERM or an error inside the loop end the run, not the files: they are written for
the ticks that ran, with ``exit_reason`` in the summary.
"""
from __future__ import annotations

import contextlib
import itertools
import json
import queue
import time
from dataclasses import dataclass, field
from pathlib import Path

import can
from can.interfaces.virtual import VirtualBus
from can.interfaces.virtual import channels_lock as virtual_channels_lock

from .canio.buslog import BusLog
from .canio.secoc import key_from_environment, throwaway_key, write_run_key
from .interface import vehicle_interface
from .config.scenario import Scenario
from .metrics import traction_metrics
from .nodeio import RunEnd, exit_code, run_loop
from .runtime.build import build_runtime, scenario_track, scenario_vehicle
from .xcp import XcpConfig

_channels = itertools.count()


class LockstepVirtualBus(VirtualBus):
    """python-can's ``virtual`` bus with a plain copy per receiver instead of ``copy.deepcopy``.

    The copy is what deepcopy gives for a CAN frame (a new Message with its own ``bytearray``; the
    channel is overwritten by the receiver's anyway), at a fraction of the cost: deepcopy was a
    tenth of a lockstep run. Timestamps, ``is_rx``, ordering and the shared channel queues are
    python-can's; both nodes of a run use this class."""

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._check_if_open()
        timestamp = msg.timestamp if self.preserve_timestamps else time.time()
        all_sent = True
        for bus_queue in self.channel:
            if bus_queue is self.queue and not self.receive_own_messages:
                continue
            accepted = getattr(bus_queue, "ids", None)        # an acceptance filter (accept_only)
            if accepted is not None and msg.arbitration_id not in accepted:
                continue
            copy = can.Message(timestamp=timestamp, arbitration_id=msg.arbitration_id,
                               is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                               is_error_frame=msg.is_error_frame, channel=self.channel_id, dlc=msg.dlc,
                               data=bytearray(msg.data), is_fd=msg.is_fd, is_rx=bus_queue is not self.queue,
                               bitrate_switch=msg.bitrate_switch, error_state_indicator=msg.error_state_indicator)
            try:
                bus_queue.put(copy, block=True, timeout=timeout)
            except queue.Full:
                all_sent = False
        if not all_sent:
            raise can.CanOperationError("Could not send message to one or more recipients")


class _AcceptQueue(queue.Queue):
    """A receive queue that keeps only frames of the given IDs (a filter at the sender, as a CAN
    controller's acceptance filter would: the XCP server's thread is not woken by sensor frames)."""

    def __init__(self, ids):
        super().__init__()
        self.ids = frozenset(ids)

    def put(self, item, block=True, timeout=None):
        if item.arbitration_id in self.ids:
            super().put(item, block, timeout)


def accept_only(bus: VirtualBus, ids) -> VirtualBus:
    """``bus`` (a virtual bus) receives only frames with these arbitration IDs from now on."""
    q = _AcceptQueue(ids)
    with virtual_channels_lock:
        bus.channel[bus.channel.index(bus.queue)] = q
    bus.queue = q
    return bus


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


def run_lockstep(sc: Scenario, controller: str, out_dir: Path, *, rerun: str = "off",
                 controller_overrides: dict | None = None, bus_log_name: str = "bus.log",
                 progress=None, keep_node: bool = False, pace_s: float | None = None,
                 interface: str | None = None, dbc: str | None = None, xcp: XcpConfig | None = None,
                 cal_file: str | Path | None = None, cal_schedule: dict | None = None,
                 between_ticks=None, channel: str | None = None, secoc_key: bytes | None = None) -> RunResult:
    """Run ``sc`` with ``controller`` for its duration; returns traces and the summary.

    ``interface``/``dbc``: the interface map (a path or a name under configs/interfaces/) and its DBC
    (default: the map's own); both nodes speak it.

    ``xcp``: serve XCP from the runtime (its own bus on the run's channel); ``cal_file``: a calibration
    file for the first tick; ``cal_schedule``: {tick: {name: value}} staged at those ticks;
    ``between_ticks(k, node)``: called after tick k with the runtime node (e.g. an XCP master acting
    while the run waits);
    ``channel``: the virtual bus channel (default: a fresh one per run), for a master to join.
    ``secoc_key``: the V2X SecOC key of both nodes (default: $HIL_V2X_KEY / $HIL_V2X_KEY_FILE, else a
    throw-away key for this run; written to the run folder as ``v2x_key.hex`` for ``hil replay``).

    ``pace_s``: hold each tick to this wall period (e.g. 0.01: lockstep paced at 100 Hz, as a
    real-time run would be; results are the same, only the timing figures change)."""
    from sim_ecu.build import build_sim  # composition point: the runtime never imports sim_ecu
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    vehicle = scenario_vehicle(sc)
    iface = vehicle_interface(interface, dbc, vehicle)
    track = scenario_track(sc, vehicle)
    channel = channel or f"hil-demo-{next(_channels)}-{id(sc)}"
    files = {"bus_log": out_dir / bus_log_name}
    key = secoc_key or key_from_environment() or throwaway_key()     # both nodes: one process, one key
    files["v2x_key"] = write_run_key(out_dir, key)                      # for `hil replay` of this run's log
    recorder_rt = recorder_sim = None
    if rerun != "off":
        from .recorder.session import make_recorders
        recorder_rt, recorder_sim, rrd = make_recorders(rerun, out_dir, sc, vehicle, track, controller,
                                                        gps_origin_deg=sc.gps_origin_deg)
        if rrd:
            files["recording"] = rrd
    buslog = BusLog(files["bus_log"], dbc=iface.protocol.path)
    n_ticks = int(round(sc.duration_s / sc.tick_s))
    end = RunEnd()
    wall0 = time.perf_counter()
    build_s = 0.0
    try:
        xcp_on = xcp is not None and xcp.enabled
        with LockstepVirtualBus(channel=channel) as sim_bus, LockstepVirtualBus(channel=channel) as rt_bus, \
                (LockstepVirtualBus(channel=channel) if xcp_on else contextlib.nullcontext()) as xcp_bus:
            if xcp_on:
                accept_only(xcp_bus, [xcp.request_id])       # the XCP server hears its requests only
            runtime = build_runtime(sc, controller, bus=rt_bus, iface=iface, lockstep=True, buslog=buslog,
                                    recorder=recorder_rt, vehicle=vehicle, track=track,
                                    controller_overrides=controller_overrides, xcp=xcp, xcp_bus=xcp_bus,
                                    cal_file=cal_file, cal_schedule=cal_schedule, secoc_key=key)
            sim = build_sim(sc, bus=sim_bus, iface=iface, lockstep=True, recorder=recorder_sim,
                            vehicle=vehicle, track=track, secoc_key=key)
            build_s = time.perf_counter() - wall0        # compiling is not part of the loop's speed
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
    finally:
        server = getattr(getattr(runtime, "live", None), "server", None) if "runtime" in locals() else None
        if server is not None:
            server.close()
        buslog.close()
        serving = rerun.strip().startswith("serve")
        for r in (recorder_rt, recorder_sim):
            if r is not None and not serving:
                r.close()
    wall = time.perf_counter() - wall0 - build_s
    rt, truth = runtime.trace.arrays(), sim.trace.arrays()
    runtime.trace.save(out_dir / "runtime_trace.npz")
    sim.trace.save(out_dir / "truth_trace.npz")
    files["runtime_trace"] = out_dir / "runtime_trace.npz"
    files["truth_trace"] = out_dir / "truth_trace.npz"
    sim_time = sim.counters.ticks * sc.tick_s
    summary = {"scenario": sc.name, "kind": sc.kind, "controller": controller, "sim_time_s": sim_time,
               "wall_time_s": wall, "build_time_s": build_s,
               "real_time_factor": sim_time / wall if wall > 0 else float("inf"),
               "exit_reason": str(end), "exit_code": exit_code(end),
               "runtime": runtime.summary(), "sim": sim.summary()}
    try:
        if sc.kind == "traction":
            summary["metrics"] = traction_metrics(truth, rt, radius_m=vehicle.wheel.radius_m)
        else:
            from .metrics_braking import braking_metrics
            summary["metrics"] = braking_metrics(truth, rt, track, vehicle, sc)
    except Exception as exc:  # noqa: BLE001 - a cut-short run still writes its summary
        summary["metrics_error"] = f"{type(exc).__name__}: {exc}"
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2, default=_jsonable))
    files["summary"] = out_dir / "summary.json"
    return RunResult(sc, controller, out_dir, rt, truth, summary, files, wall, runtime if keep_node else None,
                     recorder_rt if rerun.strip().startswith("serve") else None)


def _run_timed(sc: Scenario, controller: str, out_dir: Path, kwargs: dict) -> tuple[RunResult, float]:
    t0 = time.perf_counter()
    res = run_lockstep(sc, controller, out_dir, **kwargs)
    return res, time.perf_counter() - t0


def run_lockstep_many(runs: list[tuple], jobs: int = 1, done=None) -> list[tuple[RunResult, float]]:
    """``runs``: (scenario, controller, out_dir[, run_lockstep keyword dict]) each; returns (result, wall [s])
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
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed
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
