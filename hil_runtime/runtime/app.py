"""`hil run`: the runtime as its own process on any python-can bus, lockstep or real time."""
from __future__ import annotations

import contextlib
import json
import logging
import time
from pathlib import Path

import can

from ..canio.bus import BusConfig, describe_bus, open_bus, set_socketcan_rcvbuf
from ..canio.buslog import BusLog
from ..canio.protocol import Protocol
from ..config.scenario import Scenario
from ..timing import RealtimeClock, Scheduler
from .build import build_runtime
from .node import RuntimeNode

log = logging.getLogger("hil_runtime.run")

READY_TICK = 0xFFFFFFFF   # RUNTIME_ACK with this TickIndex: "runtime up, waiting for SIM_TICK 0"


def announce_ready(node: RuntimeNode) -> None:
    """Lockstep handshake: not logged (it is not part of the run's traffic)."""
    msg = node.codec.encode("RUNTIME_ACK", {"TickIndex": READY_TICK, "AckStatus": 0, "FramesReceived": 0})
    node.bus.send(msg)


def run_lockstep_process(node: RuntimeNode, n_ticks: int, idle_timeout_s: float = 10.0) -> None:
    """Serve SIM_TICKs until tick n_ticks - 1 ran (or the simulator went quiet)."""
    last_ready = 0.0
    last_frame = time.monotonic()
    started = False
    while True:
        now = time.monotonic()
        if not started and now - last_ready > 0.1:
            announce_ready(node)
            last_ready = now
        msg = node.bus.recv(0.05)
        if msg is None:
            if started and time.monotonic() - last_frame > idle_timeout_s:
                log.error("lockstep: no frame for %.0f s after tick %s; stopping", idle_timeout_s, node._last_tick)
                return
            continue
        last_frame = time.monotonic()
        k = node.handle(msg)
        if k is not None:
            started = True
            if k >= n_ticks - 1:
                return


def run_realtime_process(node: RuntimeNode, duration_s: float) -> Scheduler:
    """The node's own scheduler (built on a RealtimeClock) for ``duration_s`` of wall time."""
    node.scheduler.run(duration_s=duration_s)
    return node.scheduler


@contextlib.contextmanager
def node_io(bus_cfg: BusConfig | None, ns, log_path: Path, recorder=None):
    """(bus, bus log) for a node process; on exit (also Ctrl-C) the log and the recording are
    flushed and closed and the bus is shut down. Ctrl-C inside ends the run, not the program."""
    buslog = BusLog(log_path)
    bus = open_bus(bus_cfg, ns)
    try:
        set_socketcan_rcvbuf(bus)
        try:
            yield bus, buslog
        except KeyboardInterrupt:
            print("interrupted: files are flushed")
    finally:
        buslog.close()
        if recorder is not None:
            recorder.close()
        bus.shutdown()


def main_run(sc: Scenario, controller: str, bus_cfg: BusConfig | None, ns, *, realtime: bool, out_dir: Path,
             duration_s: float | None = None, recorder=None, bus_log_name: str = "bus.log") -> dict:
    protocol = Protocol.load()
    duration = duration_s or sc.duration_s
    n_ticks = int(round(duration / sc.tick_s))
    sched = None
    with node_io(bus_cfg, ns, out_dir / bus_log_name, recorder) as (bus, buslog):
        clock = RealtimeClock(tick_s=sc.tick_s) if realtime else None
        node = build_runtime(sc, controller, bus=bus, protocol=protocol, lockstep=not realtime, buslog=buslog,
                             recorder=recorder, clock=clock)
        print(f"hil run: {sc.name} with {controller} on {describe_bus(bus)} "
              f"({'real time' if realtime else 'lockstep'}), {duration:.1f} s")
        if realtime:
            sched = node.scheduler
            run_realtime_process(node, duration)
        else:
            run_lockstep_process(node, n_ticks)
    node.trace.save(out_dir / "runtime_trace.npz")
    summary = node.summary()
    if sched is not None:
        summary["timing"] = sched.stats.summary()
        print(sched.stats.format())
    print("message validity (times each went invalid):")
    for name, n in summary["invalid_transitions"].items():
        print(f"  {name:<24} {n}")
    print(f"ticks {summary['ticks']}, frames rx {summary['frames_rx']} tx {summary['frames_tx']} "
          f"rejected {summary['frames_rejected']}, solver failures {summary['solver_failures']}, "
          f"fallback entries {summary['fallback_entries']}")
    (out_dir / "run_summary.json").write_text(json.dumps(summary, indent=2, default=str))
    print(f"files: {out_dir}")
    return summary


__all__ = ["main_run", "run_lockstep_process", "run_realtime_process", "READY_TICK", "node_io"]
