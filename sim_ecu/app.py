"""`hil sim`: the simulated vehicle ECU as its own process on any python-can bus.

Every exit writes the run (``truth_trace.arrows``, ``sim_summary.json`` with ``exit_reason``, the
bus log): Ctrl-C, SIGTERM, a fatal error, no runtime answering. The trace streams as the run goes and
the summary is replaced every second (``exit_reason: running``): a SIGKILL loses at most a second.
"""
from __future__ import annotations

import logging
import time
from dataclasses import replace
from pathlib import Path
from typing import Callable

from hil_runtime.canio.bus import BusConfig, describe_bus
from hil_runtime.canio.secoc import key_from_environment
from hil_runtime.nodeio import (READY_TICK, NodeWiring, ProcessOptions, RunEnd, RunOptions, drain, exit_code, node_io,
                                receive_filters, run_loop)
from hil_runtime.nodeio.summary import LiveSummary, write_json_atomic
from hil_runtime.scenario_parts import SimPlan
from hil_runtime.timing import RealtimeClock, Scheduler

from .build import build_sim
from .node import SimEcu

log = logging.getLogger("sim_ecu")


class RuntimeMissing(TimeoutError):
    """No runtime answered the lockstep handshake."""


def wait_for_runtime(sim: SimEcu, timeout_s: float, end: RunEnd | None = None,
                     clock: Callable[[], float] = time.monotonic) -> float | None:
    """Lockstep handshake: wait at most ``timeout_s`` for the runtime's ready acknowledgement (not logged),
    then drop the other ready frames still in flight for at most ``DRAIN_MAX_S`` (``nodeio.drain``); returns
    the seconds from the ready frame to the end of the drain, None if no runtime answered. The bus is
    filtered to the runtime's frames (``receive_filters``); anything else that arrives is skipped."""
    ack = sim.iface.ack
    index = next(b for b in ack.bindings if b.logical == "tick_index")
    deadline = clock() + timeout_s
    while (left := deadline - clock()) > 0:
        if end is not None:
            end.check()
        m = sim.bus.recv(min(0.1, left))
        if m is not None and m.arbitration_id == ack.frame_id and not m.is_error_frame and \
                len(m.data) == ack.spec.length and \
                round(index.to_runtime(sim.codec.decode(m)[1][index.signal])) == READY_TICK:
            ready = clock()
            drain(sim.bus, clock=clock)     # so they are not taken for acknowledgements
            return clock() - ready
    return None


def main_sim(plan: SimPlan, bus_cfg: BusConfig | None, ns, out_dir: Path, options: RunOptions = RunOptions(),
             process: ProcessOptions = ProcessOptions(), recorder=None) -> dict:
    """Run the simulated vehicle ECU of ``plan`` on the bus; returns its summary."""
    sc, realtime = plan.scenario, process.realtime
    end = RunEnd()
    sched = None
    options = replace(options, secoc_key=options.secoc_key or key_from_environment())   # both processes: one key
    dbc = plan.interface.protocol.paths[0]
    filters = receive_filters(plan.interface.sent_by_runtime())      # the runtime's requests and acknowledgements
    with node_io(bus_cfg, ns, out_dir / ("sim_" + options.bus_log_name), recorder, dbc=dbc,
                 can_filters=filters) as (bus, buslog):
        sim = build_sim(plan, NodeWiring(bus=bus, buslog=buslog, recorder=recorder, lockstep=not realtime), options)
        bus_name = describe_bus(bus)
        box: dict = {}                       # the real-time scheduler, once it exists (for the live summary)
        live = LiveSummary(out_dir / "sim_summary.json", lambda: sim_summary(sim, end, box.get("sched")), default=str,
                           io=sim.trace.submit)
        sim.trace.stream_to(out_dir / "truth_trace.arrows", on_flush=live.write)
        print(f"hil sim: {sc.name} on {bus_name} ({'real time' if realtime else 'lockstep'}), "
              f"{sc.duration_s:.1f} s", flush=True)
        with run_loop(end):
            if realtime:
                sched = run_sim_realtime(sim, plan, end, box)
            else:
                run_sim_lockstep(sim, plan, end, bus_name, process.wait_s)
    return write_sim_files(sim, out_dir, end, sched)


def run_sim_realtime(sim: SimEcu, plan: SimPlan, end: RunEnd, box: dict | None = None) -> Scheduler:
    """The simulator on the wall clock for the scenario's duration; returns its scheduler (timing figures;
    also put in ``box["sched"]`` at once, for the live summary)."""
    sched = Scheduler(RealtimeClock(tick_s=plan.scenario.tick_s))
    if box is not None:
        box["sched"] = sched
    sched.add_task("sim", lambda k, t: (sim.begin_tick(k), sim.end_tick(k)))
    end.on_stop = sched.stop             # SIGTERM: stop after the current tick
    sched.run(duration_s=plan.scenario.duration_s)
    sim.finish(plan.n_ticks)        # ticks skipped at the end still pass for the plant
    return sched


def run_sim_lockstep(sim: SimEcu, plan: SimPlan, end: RunEnd, bus_name: str, wait_s: float) -> None:
    """Tick by tick with the runtime's acknowledgements, after its ready frame."""
    print(f"waiting for the runtime on {bus_name} (start `hil run` with the same scenario and bus); "
          f"giving up after {wait_s:.0f} s", flush=True)
    handshake_s = wait_for_runtime(sim, wait_s, end)
    if handshake_s is None:
        raise RuntimeMissing(f"no runtime answered on {bus_name} within {wait_s:.0f} s "
                             "(start `hil run` on the same bus, or raise --wait-s)")
    sim.handshake_s = handshake_s
    for k in range(plan.n_ticks):
        end.check()
        sim.begin_tick(k)
        sim.end_tick(k)


def sim_summary(sim: SimEcu, end: RunEnd, sched=None) -> dict:
    """The summary of a simulator process: the node's, how it ended, simulated time, timing."""
    summary = sim.summary()
    summary["exit_reason"] = str(end)
    summary["exit_code"] = exit_code(end)
    summary["sim_time_s"] = sim.plant.t_s
    if getattr(sim, "handshake_s", None) is not None:      # lockstep: the runtime's ready frame to tick 0 [s]
        summary["handshake_s"] = sim.handshake_s
    if sched is not None:
        summary["timing"] = sched.stats.summary()
    return summary


def write_sim_files(sim: SimEcu, out_dir: Path, end: RunEnd, sched=None) -> dict:
    """Truth trace and sim_summary.json of a simulator process, whatever ended it."""
    sim.trace.save(out_dir / "truth_trace.arrows")
    summary = sim_summary(sim, end, sched)
    if sched is not None:
        print(sched.stats.format())
    write_json_atomic(out_dir / "sim_summary.json", summary, default=str)
    if summary["lost_acks"]:
        print(f"lost acknowledgements at ticks {summary['lost_acks'][:20]}")
    print(f"sim: {summary['ticks']} ticks ({summary['missed_ticks']} missed, integrated), simulated "
          f"{summary['sim_time_s']:.2f} s, {summary['frames_tx']} frames sent ({summary['tx_errors']} failed), "
          f"fallback entries {summary['fallback_entries']}; run ended: {end}; files: {out_dir}")
    return summary
