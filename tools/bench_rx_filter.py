"""The runtime's receive task per tick on a loaded bus, without and with the receive filters of `hil run`.

The real-time runtime node (passive controller, its ResilientBus as `hil run` opens it) and the simulated
ECU (real time, no lockstep) tick by tick on one bus, with ``--foreign-hz`` frames/s of IDs the map does
not use from a third node (sent each tick, before the runtime's receive task). Prints the receive task's
execution time per tick (median / p99 [us]) and what the runtime took in, for both set-ups in one run.

    python tools/bench_rx_filter.py [--ticks 2000] [--foreign-hz 3000] [-i virtual|socketcan -c vcan0]

On socketcan the filters are in the kernel (run it in the vcan VM: /work/shared/tools/run-in-vcan-vm.sh);
on virtual and udp_multicast python-can filters in recv, before any decode.
"""
import argparse
import itertools

import can

from hil_runtime.canio.bus import BusConfig
from hil_runtime.config.scenario import load_scenario
from hil_runtime.nodeio import NodeWiring, RunOptions, open_resilient, receive_filters
from hil_runtime.plan import resolve
from hil_runtime.runtime.build import build_runtime
from hil_runtime.timing import RealtimeClock

FOREIGN_IDS = [0x600 + i for i in range(16)]


def measure(cfg: BusConfig, filtered: bool, ticks: int, foreign_hz: int) -> dict:
    from sim_ecu.build import build_sim      # the composition point of this tool (as `hil sim`)
    plan = resolve(load_scenario("mu_step", duration_s=ticks * 0.01 + 1.0), "passive")
    iface, tick_s = plan.interface, plan.scenario.tick_s
    options = RunOptions(secoc_key=bytes(range(16)))
    filters = receive_filters(iface.sent_by_vehicle()) if filtered else None
    per_tick = max(1, round(foreign_hz * tick_s))
    with open_resilient(cfg, None, filters) as rt_bus, \
            can.Bus(interface=cfg.interface, channel=cfg.channel) as sim_bus, \
            can.Bus(interface=cfg.interface, channel=cfg.channel) as foreign:
        node = build_runtime(plan, NodeWiring(bus=rt_bus, clock=RealtimeClock(tick_s=tick_s), lockstep=False), options)
        sim = build_sim(plan.sim, NodeWiring(bus=sim_bus, lockstep=False), options)
        ids = itertools.cycle(FOREIGN_IDS)
        for k in range(ticks):
            sim.begin_tick(k)
            for _ in range(per_tick):
                foreign.send(can.Message(arbitration_id=next(ids), is_extended_id=False, data=bytes(8)))
            node.run_tick(k)
            sim.end_tick(k)
        rx = node.scheduler.stats.tasks["receive"]
        return {"median_us": rx.median(), "p99_us": rx.percentile(99), "frames_rx": node.counters.frames_rx,
                "unknown_ids": node.monitor.unknown_ids, "ticks": node.counters.ticks, "per_tick": per_tick}


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ticks", type=int, default=2000)
    ap.add_argument("--foreign-hz", type=int, default=3000)
    ap.add_argument("-i", "--interface", default="virtual")
    ap.add_argument("-c", "--channel", default="bench-rx-filter")
    a = ap.parse_args()
    cfg = BusConfig(interface=a.interface, channel=a.channel)
    res = {name: measure(cfg, filtered, a.ticks, a.foreign_hz) for name, filtered in (("no filter", False),
                                                                                    ("filters", True))}
    print(f"receive task per tick, {a.ticks} ticks of 10 ms, {a.foreign_hz} foreign frames/s "
          f"({res['filters']['per_tick']} per tick), {a.interface} {a.channel}:")
    for name, r in res.items():
        print(f"  {name:<10} median {r['median_us']:7.1f} us  p99 {r['p99_us']:7.1f} us  "
              f"(frames taken {r['frames_rx']}, foreign seen {r['unknown_ids']})")
    print(f"  ratio (no filter / filters): median {res['no filter']['median_us'] / res['filters']['median_us']:.2f}, "
          f"p99 {res['no filter']['p99_us'] / res['filters']['p99_us']:.2f}")
