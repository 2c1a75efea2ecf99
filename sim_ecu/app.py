"""`hil sim`: the simulated vehicle ECU as its own process on any python-can bus."""
from __future__ import annotations

import json
import logging
import time
from pathlib import Path

from hil_runtime.canio.bus import BusConfig, describe_bus
from hil_runtime.canio.protocol import Protocol
from hil_runtime.config.scenario import Scenario
from hil_runtime.runtime.app import READY_TICK, node_io
from hil_runtime.timing import RealtimeClock, Scheduler

from .build import build_sim
from .node import SimEcu

log = logging.getLogger("sim_ecu")


def wait_for_runtime(sim: SimEcu, timeout_s: float) -> bool:
    """Lockstep handshake: wait for the runtime's ready acknowledgement (not logged)."""
    ack = sim.protocol["RUNTIME_ACK"].frame_id
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        m = sim.bus.recv(0.1)
        if m is not None and m.arbitration_id == ack and sim.codec.decode(m)[1]["TickIndex"] == READY_TICK:
            # drain the other ready frames so they are not taken for acknowledgements
            while (m := sim.bus.recv(0.05)) is not None:
                pass
            return True
    return False


def main_sim(sc: Scenario, bus_cfg: BusConfig | None, ns, *, realtime: bool, out_dir: Path,
             duration_s: float | None = None, wait_s: float = 60.0, recorder=None,
             bus_log_name: str = "bus.log") -> dict:
    protocol = Protocol.load()
    duration = duration_s or sc.duration_s
    n_ticks = int(round(duration / sc.tick_s))
    with node_io(bus_cfg, ns, out_dir / ("sim_" + bus_log_name), recorder) as (bus, buslog):
        sim = build_sim(sc, bus=bus, protocol=protocol, lockstep=not realtime, buslog=buslog, recorder=recorder)
        print(f"hil sim: {sc.name} on {describe_bus(bus)} ({'real time' if realtime else 'lockstep'}), {duration:.1f} s")
        if realtime:
            sched = Scheduler(RealtimeClock(tick_s=sc.tick_s))
            sched.add_task("sim", lambda k, t: (sim.begin_tick(k), sim.end_tick(k)))
            sched.run(duration_s=duration)
            print(sched.stats.format())
        else:
            if not wait_for_runtime(sim, wait_s):
                raise ConnectionError(f"no runtime answered on {describe_bus(bus)} within {wait_s:.0f} s "
                                      "(start `hil run` on the same bus)")
            for k in range(n_ticks):
                sim.begin_tick(k)
                sim.end_tick(k)
    sim.trace.save(out_dir / "truth_trace.npz")
    summary = sim.summary()
    (out_dir / "sim_summary.json").write_text(json.dumps(summary, indent=2, default=str))
    if summary["lost_acks"]:
        print(f"lost acknowledgements at ticks {summary['lost_acks'][:20]}")
    print(f"sim: {summary['ticks']} ticks, {summary['frames_tx']} frames sent, fallback entries "
          f"{summary['fallback_entries']}; files: {out_dir}")
    return summary
