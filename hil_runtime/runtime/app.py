"""`hil run`: the runtime as its own process on any python-can bus, lockstep or real time.

Every exit writes the run: SIGINT, SIGTERM, a fatal error or the simulator never answering still
leave the bus log, the traces, ``run_summary.json`` (with ``exit_reason``) and the recording. While it
runs, the trace streams to ``runtime_trace.arrows`` and the summary is replaced every second
(``exit_reason: running``), so a SIGKILL or a power cut leaves them as they were a second before.
"""
from __future__ import annotations

import contextlib
import logging
import time
from dataclasses import replace
from pathlib import Path

from ..canio.bus import BusConfig, describe_bus, open_bus
from ..canio.secoc import KEY_ENV, KEY_FILE_ENV, key_from_environment
from ..nodeio import READY_TICK, ProcessOptions, RunEnd, exit_code, node_io, receive_filters, run_loop
from ..nodeio import NodeWiring, RunOptions
from ..nodeio.summary import LiveSummary, write_json_atomic
from ..plan import RunPlan
from ..timing import RealtimeClock
from ..timing.rt_setup import realtime_process
from ..xcp import XcpConfig
from .build import build_runtime
from .node import RuntimeNode

log = logging.getLogger("hil_runtime.run")


class PeerTimeout(TimeoutError):
    """The simulator did not start or went quiet."""


def announce_ready(node: RuntimeNode) -> None:
    """Lockstep handshake: not logged (it is not part of the run's traffic)."""
    ack = node.iface.ack.name
    msg = node.codec.encode(ack, node.iface.encode_values(ack, {"tick_index": READY_TICK, "ack_status": 0,
                                                                "frames_received": 0}))
    try:
        node.bus.send(msg)
    except Exception as exc:  # noqa: BLE001 - a bus that is down: keep announcing
        log.debug("ready frame not sent: %s", exc)


def run_lockstep_process(node: RuntimeNode, n_ticks: int, wait_s: float = 60.0, idle_timeout_s: float = 10.0,
                         bus_name: str = "the bus", end: RunEnd | None = None) -> None:
    """Serve tick frames until tick n_ticks - 1 ran; PeerTimeout if no tick frame 0 came within
    ``wait_s`` or no tick frame for ``idle_timeout_s`` after it (however busy the bus: both are checked
    on every pass, each ``recv`` waits at most 0.05 s); stops where ``end`` asks to."""
    last_ready = 0.0
    t0 = last_tick = last_say = time.monotonic()
    started = False
    print(f"waiting for tick 0 ({node.iface.tick.name}) from the simulator on {bus_name} (start `hil sim` with "
          f"the same scenario and bus); giving up after {wait_s:.0f} s", flush=True)
    while True:
        if end is not None:
            end.check()
        now = time.monotonic()
        if not started:
            if now - last_ready > 0.1:
                announce_ready(node)
                last_ready = now
            if now - t0 > wait_s:
                raise PeerTimeout(f"no {node.iface.tick.name} from a simulator on {bus_name} within {wait_s:.0f} s "
                                  "(start `hil sim SCENARIO` on the same bus, or raise --wait-s)")
            if now - last_say > 10.0:
                print(f"  still waiting for the simulator ({now - t0:.0f} s)", flush=True)
                last_say = now
        elif now - last_tick > idle_timeout_s:     # no tick frame: other frames on a busy bus do not count
            raise PeerTimeout(f"the simulator went quiet for {idle_timeout_s:.0f} s after tick {node._last_tick}")
        msg = node.bus.recv(0.05)
        if msg is None:
            continue
        k = node.handle(msg)
        if k is not None:
            started, last_tick = True, time.monotonic()
            if k >= n_ticks - 1:
                return


def main_run(plan: RunPlan, bus_cfg: BusConfig | None, ns, out_dir: Path, options: RunOptions = RunOptions(),
             process: ProcessOptions = ProcessOptions(), recorder=None) -> dict:
    """Run the runtime node of ``plan`` on the bus; returns the summary (``exit_reason``, ``exit_code`` inside)."""
    sc, iface, realtime = plan.scenario, plan.interface, process.realtime
    end = RunEnd()
    sched = rt_report = None
    options = replace(options, secoc_key=options.secoc_key or key_from_environment())   # both processes: one key
    filters = receive_filters(iface.sent_by_vehicle())   # sensor, V2X and tick frames (XCP: a bus of its own)
    with node_io(bus_cfg, ns, out_dir / options.bus_log_name, recorder, dbc=iface.protocol.paths[0],
                 can_filters=filters) as (bus, buslog), contextlib.ExitStack() as stack:
        xcp = options.xcp
        xcp_bus = xcp_bus_for(bus_cfg, ns, xcp) if xcp is not None and xcp.enabled else None
        stack.callback(lambda: xcp_bus is not None and xcp_bus.shutdown())
        node = build_runtime(plan, NodeWiring(bus=bus, buslog=buslog, recorder=recorder, xcp_bus=xcp_bus,
                                              clock=RealtimeClock(tick_s=sc.tick_s) if realtime else None,
                                              lockstep=not realtime), options)
        stream_run_files(node, out_dir, end, node.scheduler if realtime else None)
        announce_start(node, plan, bus, process)
        if node.live.server is not None:
            stack.callback(node.live.server.close)
        with run_loop(end):
            if realtime:
                sched, rt_report = node.scheduler, run_realtime(node, sc.duration_s, end, process)
            else:
                run_lockstep_process(node, plan.n_ticks, wait_s=process.wait_s, bus_name=describe_bus(bus), end=end)
    return write_run_files(node, out_dir, end, sched, rt_report)


def announce_start(node: RuntimeNode, plan: RunPlan, bus, process: ProcessOptions) -> None:
    """The start lines of `hil run`: a missing V2X key, the XCP IDs, what runs on which bus."""
    controller = plan.controller
    if node.v2x_keyless and node.v2x_expected:
        print(f"hil run: warning: no V2X key (${KEY_ENV} or ${KEY_FILE_ENV}): every friction patch on the bus "
              f"will be refused and {controller} runs on the nominal mu 1.0 (no friction preview); "
              "`hil key new FILE` writes a key for both processes", flush=True)
    xcp = node.live.server.cfg if node.live.server is not None else None
    if xcp is not None:
        print(f"hil run: XCP on CAN, request 0x{xcp.request_id:X}, response 0x{xcp.response_id:X} "
              f"(`hil a2l --controller {controller}` writes the A2L)", flush=True)
    print(f"hil run: {plan.scenario.name} with {controller} on {describe_bus(bus)} "
          f"({'real time' if process.realtime else 'lockstep'}), {plan.scenario.duration_s:.1f} s", flush=True)


def run_realtime(node: RuntimeNode, duration_s: float, end: RunEnd, process: ProcessOptions):
    """The runtime's scheduler on the wall clock for ``duration_s``; returns the real-time set-up's report."""
    sched = node.scheduler
    end.on_stop = sched.stop             # SIGTERM: stop after the current tick
    rt = realtime_process(process.rt_priority, process.rt_cpus, process.rt_no_gc) \
        if (process.rt_priority or process.rt_cpus or process.rt_no_gc) else contextlib.nullcontext(None)
    with rt as rt_report:
        if rt_report is not None:
            print(f"real-time set-up: {rt_report.as_dict()}", flush=True)
        sched.run(duration_s=duration_s)
    return rt_report


def xcp_bus_for(bus_cfg: BusConfig | None, ns, xcp: XcpConfig):
    """A second bus on the runtime's interface and channel for the XCP server, filtered to its
    request ID (in the kernel for SocketCAN; python-can's software filter elsewhere)."""
    bus = open_bus(bus_cfg, ns)
    bus.set_filters([{"can_id": xcp.request_id, "can_mask": 0x7FF, "extended": False}])
    return bus


LIVE_LIST_MAX = 50      # mode changes and events in the live run_summary.json (all of them, up to 1000, at the exit)


def stream_run_files(node: RuntimeNode, out_dir: Path, end: RunEnd, sched=None) -> None:
    """From now on the trace streams to ``runtime_trace.arrows`` and ``run_summary.json`` follows it
    (replaced at most once a second, after a trace flush)."""
    live = LiveSummary(out_dir / "run_summary.json", lambda: run_summary(node, end, sched, list_max=LIVE_LIST_MAX),
                       default=str, io=node.trace.submit)
    node.trace.stream_to(out_dir / "runtime_trace.arrows", on_flush=live.write)


def run_summary(node: RuntimeNode, end: RunEnd, sched=None, rt_report=None, list_max: int | None = None) -> dict:
    """The summary of a runtime process: the node's, how it ended, its timing and real-time set-up
    (``list_max``: the live summary's cap on the mode-change and event lists)."""
    summary = node.summary(list_max)
    summary["exit_reason"] = str(end)
    summary["exit_code"] = exit_code(end)
    if sched is not None:
        summary["timing"] = sched.stats.summary()
    if rt_report is not None:
        summary["realtime_setup"] = rt_report.as_dict()
    return summary


def write_run_files(node: RuntimeNode, out_dir: Path, end: RunEnd, sched=None, rt_report=None) -> dict:
    """Traces and run_summary.json of a runtime process, whatever ended it."""
    node.trace.save(out_dir / "runtime_trace.arrows")
    summary = run_summary(node, end, sched, rt_report)
    if sched is not None:
        print(sched.stats.format())
    print("message validity (times each went invalid):")
    for name, n in summary["invalid_transitions"].items():
        print(f"  {name:<24} {n}")
    print(f"ticks {summary['ticks']}, frames rx {summary['frames_rx']} tx {summary['frames_tx']} "
          f"rejected {summary['frames_rejected']}, tx errors {summary['tx_errors']}, bus failures "
          f"{summary['bus_failures']}, solver failures {summary['solver_failures']}, deepest mode "
          f"{summary['deepest_mode']}, backup/limp entries {summary['fallback_entries']}")
    if summary["v2x"].get("missing"):
        print(f"V2X: {summary['v2x']['missing']}")
    x = summary.get("calibration", {}).get("xcp")
    if x is not None:
        print(f"XCP: {x['commands']} commands, {x['dto_frames']} DAQ frames (peak {100 * x['dto_bus_load_peak']:.1f} % "
              f"of a 500 kbit/s bus in a second), {x['refused_writes']} writes refused, {x['locked_refusals']} "
              f"commands locked; calibration changes "
              f"{len(summary['calibration']['changes'])}")
    write_json_atomic(out_dir / "run_summary.json", summary, default=str)
    print(f"run ended: {end}; files: {out_dir}")
    return summary


__all__ = ["main_run", "run_lockstep_process", "run_summary", "stream_run_files", "write_run_files", "READY_TICK",
           "node_io", "PeerTimeout"]
