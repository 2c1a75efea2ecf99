"""The runtime's tick rate with and without a DAQ at the slave's DTO budget: `hil run --xcp` and `hil sim`
as two processes over udp_multicast inside a private network namespace (root: ``unshare -n``), a pyXCP
master in this process that unlocks with the key, asks for a DAQ flood (ALLOC_ODT 252: refused)
and then runs the largest DAQ the budget allows (one float32 per ODT, every tick).

    PYTHONPATH=$PWD .venv/bin/python tools/bench_xcp_daq.py [--repeats 3] [--duration-s 6] [--realtime]
        [--controller pre_nmpc]

Lockstep (default): ticks/s from the RUNTIME_ACK frames' timestamps (middle 80 % of the run); real time:
the runtime's ticks per second of its run and its overruns (the DAQ starts once the master has
connected). Runs are interleaved (off, daq, off, daq, ...): machine load hits both.
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SETUP = "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo"
GROUP = "239.74.163.9"
ACK_ID = 2                                   # RUNTIME_ACK (lockstep): one per runtime tick
KEY = bytes(range(32, 48))


def in_namespace(argv) -> int:
    """Re-run this script inside ``unshare -n`` (its own loopback: nothing reaches the real network)."""
    cmd = " ".join([sys.executable, str(Path(__file__).resolve()), "--inside", *argv])
    return subprocess.call(["unshare", "-n", "bash", "-c", f"set -e; {SETUP}; {cmd}"],
                           env={**os.environ, "PYTHONPATH": str(ROOT)})


class Listener(threading.Thread):
    """Timestamps of RUNTIME_ACK frames and the count of DTOs on the bus."""

    def __init__(self, response_id: int):
        super().__init__(daemon=True)
        import can
        self.bus = can.Bus(interface="udp_multicast", channel=GROUP, fd=True)
        self.response_id, self.acks, self.dtos = response_id, [], 0
        self.stop = threading.Event()

    def run(self):
        while not self.stop.is_set():
            m = self.bus.recv(0.1)
            if m is None:
                continue
            if m.arbitration_id == ACK_ID:
                self.acks.append(m.timestamp)
            elif m.arbitration_id == self.response_id and m.data and m.data[0] < 0xFC:
                self.dtos += 1

    def close(self):
        self.stop.set()
        self.join(2)
        self.bus.shutdown()


def start_daq(x, n_odts_max: int) -> dict:
    """Unlock, ask for 252 ODTs (a flood: 25,200 DTOs/s on a 10 ms event), then the budget's largest DAQ."""
    from pyxcp.types import XcpResponseError
    from hil_runtime.xcp.image import measurement_entries
    x.getCommModeInfo()
    x.cond_unlock()
    x.freeDaq()
    x.allocDaq(1)
    out = {}
    try:
        x.allocOdt(0, 252)
        out["alloc_252"] = "accepted"
    except XcpResponseError as exc:
        out["alloc_252"] = str(exc)
    meas = measurement_entries()[:n_odts_max]
    x.allocOdt(0, len(meas))
    for i in range(len(meas)):
        x.allocOdtEntry(0, i, 1)
    for i, e in enumerate(meas):
        x.setDaqPtr(0, i, 0)
        x.writeDaq(0xFF, 4, 0, e.address)
    x.setDaqListMode(0x00, 0, 0, 1, 0)
    x.startStopDaqList(2, 0)
    x.startStopSynch(1)
    out["odts"] = len(meas)
    return out


def one_run(mode: str, args, tmp: Path, i: int) -> dict:
    from pyxcp.config import create_application_from_config
    from pyxcp.master import Master
    from pyxcp.types import XcpTimeoutError
    from hil_runtime.xcp import XcpConfig
    from hil_runtime.xcp.protection import hmac_key
    from hil_runtime.xcp.slave import max_odts
    xcp = XcpConfig()
    hil = [sys.executable, "-m", "hil_runtime.cli"]
    common = ["mu_step", "-i", "udp_multicast", "-c", GROUP, "--duration-s", str(args.duration_s)]
    rt_flags = ["--realtime"] if args.realtime else []
    env = {**os.environ, "HIL_XCP_KEY": KEY.hex(), "PYTHONPATH": str(ROOT)}
    out = tmp / f"{mode}{i}"
    listener = Listener(xcp.response_id)
    listener.start()
    rt = subprocess.Popen(hil + ["run", *common, "--controller", args.controller, "--xcp", *rt_flags, "--out",
                                 str(out / "rt")], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True)
    sim = subprocess.Popen(hil + ["sim", *common, *rt_flags, "--out", str(out / "sim")], cwd=ROOT, env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    app = create_application_from_config(
        {"Transport": {"CAN": {"interface": "udp_multicast", "channel": GROUP, "fd": True,
                               "can_id_master": xcp.request_id, "can_id_slave": xcp.response_id}},
         "General": {"disable_error_handling": True, "seed_n_key_function": hmac_key(KEY)}},
        log_level=logging.ERROR)
    result = {"mode": mode}
    with Master("can", config=app) as x:     # leaves after starting DAQ (its own DTO decoding is not the runtime's)
        deadline = time.monotonic() + 300
        while True:
            try:
                x.connect()
                break
            except XcpTimeoutError:
                if time.monotonic() > deadline or rt.poll() is not None:
                    raise RuntimeError("no XCP slave: " + (rt.stdout.read() if rt.poll() is not None else "")) \
                        from None
        if mode == "daq":
            result.update(start_daq(x, max_odts(xcp.dto_budget_frames_per_s, 100.0)))
    sim_out = sim.communicate(timeout=900)[0]
    rt_out = rt.communicate(timeout=300)[0]
    listener.close()
    if sim.returncode != 0 or rt.returncode != 0:
        raise RuntimeError(rt_out[-2000:] + sim_out[-2000:])
    s = json.loads((out / "rt" / "run_summary.json").read_text())
    x = s["calibration"]["xcp"]
    result.update(ticks=s["ticks"], overruns=s["overruns"], dto_frames=x["dto_frames"], dto_rx=listener.dtos,
                  dto_overruns=x["dto_overruns"],
                  dto_bus_load_peak=x["dto_bus_load_peak"], deepest_mode=s["deepest_mode"],
                  # the DAQ thread's CPU per DTO-carrying tick, as a share of a 10 ms tick
                  daq_cpu_share_of_tick=x["dto_thread_cpu_s"] / max(1, x["dto_frames"] / max(1, result.get("odts", 1)))
                  / 0.01)
    acks = listener.acks
    if len(acks) > 10:
        a = acks[len(acks) // 10: len(acks) - len(acks) // 10]
        result["ticks_per_s"] = (len(a) - 1) / (a[-1] - a[0])
        result["dto_per_s"] = listener.dtos / (acks[-1] - acks[0])
    elif args.realtime:
        result["ticks_per_s"] = s["ticks"] / args.duration_s
    return result


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--duration-s", type=float, default=6.0)
    ap.add_argument("--controller", default="pre_nmpc")
    ap.add_argument("--realtime", action="store_true")
    ap.add_argument("--inside", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if not args.inside:
        return in_namespace([a for a in (argv or sys.argv[1:])])
    import numpy as np
    rows = []
    with tempfile.TemporaryDirectory() as d:
        for i in range(args.repeats):
            for mode in ("off", "daq"):
                r = one_run(mode, args, Path(d), i)
                print(json.dumps(r), flush=True)
                rows.append(r)
    med = {m: float(np.median([r["ticks_per_s"] for r in rows if r["mode"] == m])) for m in ("off", "daq")}
    pairs = [d["ticks_per_s"] / o["ticks_per_s"] for o, d in zip(rows[0::2], rows[1::2])]
    cpu = float(np.median([r["daq_cpu_share_of_tick"] for r in rows if r["mode"] == "daq"]))
    print(f"ticks/s median: off {med['off']:.1f}, DAQ at the budget {med['daq']:.1f} "
          f"({100 * med['daq'] / med['off']:.1f} % of off); per pair daq/off: "
          + ", ".join(f"{p:.2f}" for p in pairs)
          + f"; the DAQ thread's CPU per tick: {100 * cpu:.2f} % of a 10 ms tick (median)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
