"""`hil bench`: every benchmark lives in this package (timing never goes into the tests).

    hil bench loop      lockstep real-time factor of mu_step (simulated s per wall s), passive and pre_nmpc,
                        and where a tick's time goes (the runtime's tasks, the simulated ECU)
    hil bench nmpc      NMPC time per control step (traction N = 10, 50; dt_nmpc N = 17, 34), median/p99,
                        and the QP alone per condensing mode on the same recorded QPs
    hil bench codec     checked decode vs raw cantools decode (frames/s, ratio); SecOC check per V2X frame
    hil bench recorder  recording cost per tick vs --rerun off
"""
from __future__ import annotations

import os
import random
import statistics
import struct
import tempfile
import time
from pathlib import Path

import numpy as np

from ..canio.monitor import ReceiveMonitor
from ..canio.secoc import throwaway_key
from ..config.scenario import load_scenario
from ..harness.lockstep import run_lockstep
from ..interface import load_interface
from ..plan import RunOptions, resolve
from ..xcp import XcpConfig
from ..xcp.image import measurement_entries
from ..xcp.slave import CMD, SELECT, START


def bench_loop(repeats: int = 3) -> None:
    sc = load_scenario("mu_step")
    print(f"lockstep real-time factor, scenario {sc.name} ({sc.duration_s:.1f} s simulated), {repeats} runs each")
    for controller, target in (("passive", 20.0), ("pre_nmpc", 8.0)):     # required real-time factor
        rtf = []
        with tempfile.TemporaryDirectory() as d:
            run_lockstep(resolve(sc, controller), Path(d) / "warmup")        # compile / cache outside the timing
            for i in range(repeats):
                r = run_lockstep(resolve(sc, controller), Path(d) / str(i))
                rtf.append(r.summary["real_time_factor"])
            split = tick_split(run_lockstep, sc, controller, Path(d) / "split")
        print(f"  {controller:<9} median {statistics.median(rtf):5.1f}x  (runs: {', '.join(f'{x:.1f}' for x in rtf)})"
              f"  target >= {target:g}x")
        print("            per tick (us, mean over the run's ticks): " +
              ", ".join(f"{name} {us:.0f}" for name, us in split.items()))
    bench_xcp_cost()


def tick_split(run_lockstep, sc, controller: str, out: Path) -> dict:
    """Where a lockstep tick's wall time goes [us per tick, mean]: the runtime's scheduler tasks as
    the scheduler itself measures them (receive = decode + checks of the tick's frames, estimate,
    control, safety, transmit = encode + send, status, record) and the rest of the tick (the simulated
    ECU: driver, plant, sensors, V2X gateway, its encode/send/receive, and the bus log)."""
    stamps = []
    res = run_lockstep(resolve(sc, controller), out, keep_node=True,
                       between_ticks=lambda k, node: stamps.append(time.perf_counter()))
    stats = res.node.scheduler.stats
    if any(t.count > stats.window for t in stats.tasks.values()):
        raise ValueError(f"tick_split: {sc.name} runs more ticks than the scheduler keeps ({stats.window})")
    ticks = len(stamps) - 1                    # the wall time between the first and the last tick's end
    wall_us = (stamps[-1] - stamps[0]) * 1e6 / ticks
    per_task = {name: float(t.ring.values().sum()) / stats.ticks for name, t in stats.tasks.items()}
    return {"tick": wall_us, **per_task, "simulated ECU + bus": wall_us - sum(per_task.values())}


DAQ_VALUES = 20      # measurements a DAQ list carries in the XCP cost benchmark


def _start_daq(slave, n_values: int) -> None:
    """Dynamic DAQ through the slave's own protocol: one ODT per measurement, event 0, prescaler 1."""
    meas = measurement_entries()[:n_values]
    cmds = [[CMD["CONNECT"], 0], [CMD["FREE_DAQ"]], [CMD["ALLOC_DAQ"], 0, 1, 0], [CMD["ALLOC_ODT"], 0, 0, 0, len(meas)]]
    cmds += [[CMD["ALLOC_ODT_ENTRY"], 0, 0, 0, i, 1] for i in range(len(meas))]
    for i, e in enumerate(meas):
        cmds += [[CMD["SET_DAQ_PTR"], 0, 0, 0, i, 0],
                 [CMD["WRITE_DAQ"], 0xFF, e.size, 0, *struct.pack("<I", e.address)]]
    cmds += [[CMD["SET_DAQ_LIST_MODE"], 0, 0, 0, 0, 0, 1, 0],      # DAQ list 0 on event 0, prescaler 1
             [CMD["START_STOP_DAQ_LIST"], SELECT, 0, 0], [CMD["START_STOP_SYNCH"], START]]
    for c in cmds:
        r = slave.request(bytes(c))
        if r is None or r[0] != 0xFF:
            raise RuntimeError(f"XCP command {bytes(c).hex()} answered {r!r}")


def bench_xcp_cost(controller: str = "pre_nmpc", repeats: int = 3) -> None:
    """Runtime tick cost with the XCP slave off, idle (served, no master) and sending a DAQ list of
    ``DAQ_VALUES`` measurements every tick, in the closed loop paced at 100 Hz as in real time (the DAQ
    thread sends between ticks); interleaved runs, medians and p99 of the node's per-tick time."""
    sc = load_scenario("mu_step")
    modes = ("off", "idle", f"daq{DAQ_VALUES}")
    ticks = {m: [] for m in modes}
    own = {m: [] for m in modes[1:]}          # the control thread's XCP work per tick (sample + hand over)
    load = 0.0
    with tempfile.TemporaryDirectory() as d:
        run_lockstep(resolve(sc, controller), Path(d) / "warmup")
        for i in range(repeats):
            for mode in modes:                      # interleaved: machine load hits every mode alike
                def hook(k, node, mode=mode):
                    if k == 0 and mode.startswith("daq"):
                        _start_daq(node.live.server.slave, DAQ_VALUES)

                xcp = XcpConfig(enabled=True, protected=False, dto_budget_frames_per_s=DAQ_VALUES / sc.tick_s)
                options = RunOptions(pace_s=sc.tick_s, xcp=None if mode == "off" else xcp)
                r = run_lockstep(resolve(sc, controller), Path(d) / f"{mode}{i}", options, keep_node=True,
                                 between_ticks=hook)
                ticks[mode].extend(list(r.node.tick_exec)[1:])
                if mode != "off":
                    own[mode].extend(r.node.live.cost_s[1:])
                if mode.startswith("daq"):
                    load = r.summary["runtime"]["calibration"]["xcp"]["dto_bus_load_peak"]
    print(f"XCP cost per runtime tick, {controller} on mu_step paced at 100 Hz, {repeats} interleaved runs each (us):")
    med = {}
    for mode in modes:
        a = np.asarray(ticks[mode]) * 1e6
        med[mode] = (float(np.median(a)), float(np.percentile(a, 99)))
        print(f"  XCP {mode:<6} median {med[mode][0]:7.1f}  p99 {med[mode][1]:7.1f}")
    base = med["off"][0]
    for mode in modes[1:]:
        extra = med[mode][0] - base
        a = np.asarray(own[mode]) * 1e6
        print(f"  {mode}: tick median {extra:+.1f} us vs off ({100 * extra / base:+.1f} %, machine noise included); "
              f"the tick's own XCP work median {np.median(a):.1f} us, p99 {np.percentile(a, 99):.1f} us = "
              f"{100 * np.median(a) / base:.2f} % of the tick" + ("  (target < 3 %)" if mode.startswith("daq") else ""))
    print(f"  DAQ of {DAQ_VALUES} values at 100 Hz: {DAQ_VALUES * 100} DTO frames/s, "
          f"{100 * load:.1f} % of a 500 kbit/s bus")


def bench_recorder_closed_loop(controller: str = "passive", repeats: int = 2) -> None:
    """Runtime tick cost in the real closed loop paced at 100 Hz, everything recorded vs --rerun off."""
    sc = load_scenario("mu_step")
    res = {"off": [], "save": []}
    with tempfile.TemporaryDirectory() as d:
        run_lockstep(resolve(sc, controller), Path(d) / "warmup")
        for i in range(repeats):
            for mode in ("off", "save"):   # interleaved so machine load hits both alike
                r = run_lockstep(resolve(sc, controller), Path(d) / f"{mode}{i}", RunOptions(rerun=mode, pace_s=0.01),
                                 keep_node=True)
                res[mode].extend(r.node.tick_exec)
    print(f"runtime tick cost, lockstep paced at 100 Hz, {controller} on mu_step, {repeats} interleaved runs each "
          "(us per tick, includes the recorder's calls on the control thread):")
    med = {}
    for mode, xs in res.items():
        a = np.asarray(xs) * 1e6
        med[mode] = (np.median(a), np.percentile(a, 99))
        print(f"  --rerun {mode:<5} median {med[mode][0]:7.1f}  p99 {med[mode][1]:7.1f}")
    extra_med = med["save"][0] - med["off"][0]
    extra_p99 = med["save"][1] - med["off"][1]
    print(f"  recording costs {extra_med:.1f} us median ({100 * extra_med / 1e4:.2f} % of the 10 ms tick), "
          f"{extra_p99:.1f} us at p99 ({100 * extra_p99 / 1e4:.2f} %); target < 5 %")


def make_frames(iface, n: int, seed: int = 1):
    """A realistic stream: the runtime's cyclic input frames in cycle order with varying values."""
    rng = random.Random(seed)
    codec = iface.codec()
    msgs = [m for m in iface.messages.values() if m.role == "input" and m.cycle_s]
    frames = []
    while len(frames) < n:
        for m in msgs:
            values = {s.name: (round(rng.uniform(s.minimum, s.maximum) * 0.5 / s.scale) * s.scale
                               if s.choices is None else s.minimum) for s in m.payload_signals}
            frames.append(codec.encode(m.name, values))
    return frames[:n]


def bench_codec(frames: int = 20000, repeats: int = 7) -> None:
    """Checked receive path (length, E2E CRC, counter, decode, range) vs raw cantools decode, frames/s."""
    iface = load_interface()
    protocol = iface.protocol
    stream = make_frames(iface, frames)
    ours, raw = [], []
    for _ in range(repeats):
        mon = ReceiveMonitor(protocol, iface.rx_rules("runtime"))   # fresh per repeat: counters continue within one
        t0 = time.perf_counter()
        ok = sum(mon.process(m, i * 1e-3) is not None for i, m in enumerate(stream))
        ours.append(len(stream) / (time.perf_counter() - t0))
        if ok != len(stream):
            raise RuntimeError(f"{len(stream) - ok} frames rejected in the benchmark stream")
        t0 = time.perf_counter()
        for m in stream:
            protocol.db.decode_message(m.arbitration_id, m.data)
        raw.append(len(stream) / (time.perf_counter() - t0))
    mo, mr = statistics.median(ours), statistics.median(raw)
    print(f"frames per repeat: {len(stream)}, repeats: {repeats}")
    print(f"checked decode (hil_runtime ReceiveMonitor.process): {mo:10.0f} frames/s  ({1e6 / mo:.2f} us/frame)")
    print(f"raw cantools decode_message                          : {mr:10.0f} frames/s  ({1e6 / mr:.2f} us/frame)")
    print(f"ratio ours / raw: {mo / mr:.2f}  (target >= 0.5)")
    bench_secoc()


def bench_secoc(frames: int = 5000, repeats: int = 5) -> None:
    """SecOC receive check (AES-CMAC over data ID, payload and freshness; freshness rebuilt) per V2X
    frame, through the monitor, vs the same monitor path of an E2E profile-2 frame (CRC only)."""
    iface = load_interface()
    key = throwaway_key()
    codec = iface.codec(key)
    v2x_msg, e2e_msg = iface.message_of("v2x_patch_id"), iface.message_of("motor_torque")
    patch = iface.encode_values(v2x_msg, {"v2x_patch_id": 1, "v2x_start": 10.0, "v2x_length": 5.0, "v2x_mu": 0.3})
    motor = iface.encode_values(e2e_msg, {"motor_fallback": 0, "motor_torque": 10.0, "motor_speed": 10.0})
    v2x = [codec.encode(v2x_msg, patch) for _ in range(frames)]
    e2e = [codec.encode(e2e_msg, motor) for _ in range(frames)]
    per = {"secoc": [], "e2e": []}
    rules = iface.rx_rules("runtime")
    for _ in range(repeats):
        for name, msgs, msg_name in (("secoc", v2x, v2x_msg), ("e2e", e2e, e2e_msg)):
            mon = ReceiveMonitor(iface.protocol, {msg_name: rules[msg_name]}, secoc_key=key)
            t0 = time.perf_counter()
            ok = sum(mon.process(m, 0.0) is not None for m in msgs)
            per[name].append((time.perf_counter() - t0) / len(msgs) * 1e6)
            if ok != len(msgs):
                raise RuntimeError(f"{len(msgs) - ok} {msg_name} frames rejected in the benchmark stream")
    s, e = np.median(per["secoc"]), np.median(per["e2e"])
    print(f"SecOC V2X frame (AES-128-CMAC, freshness): {s:6.1f} us/frame through the monitor; E2E profile-2 frame "
          f"{e:5.1f} us; SecOC costs {s - e:.1f} us more (target: MAC check < 50 us/frame)")


TICK_S = 0.01          # recorder bench: 100 Hz loop
N_SCALARS = 60
HORIZON = 20


def _recorder_block(rec, seconds: float, t_start: float) -> dict:
    """Paced 100 Hz loop: a fixed numpy workload, then 60 scalars + 3 series + 1 pose recorded per tick."""
    n = int(round(seconds / TICK_S))
    names = [f"runtime/rx/MSG{i // 6}/Signal{i}" for i in range(N_SCALARS)]
    x_h = np.linspace(0.0, 0.5, HORIZON)    # horizon time [s]
    x_d = x_h * 20.0                        # distance ahead [m]
    a = np.random.default_rng(0).standard_normal(2000)
    out = {m: np.zeros(n) for m in ("rec", "work", "late")}
    next_wake = time.perf_counter()
    for k in range(n):
        next_wake += TICK_S
        time.sleep(max(0.0, next_wake - time.perf_counter()))
        out["late"][k] = time.perf_counter() - next_wake
        t = t_start + k * TICK_S
        w0 = time.perf_counter()
        for _ in range(20):
            float(np.dot(a, a))
        out["work"][k] = time.perf_counter() - w0
        values = {p: np.sin(t + i) for i, p in enumerate(names)}
        pred = np.cos(x_h + t)
        c0 = time.perf_counter()
        rec.scalars(t, values)
        rec.series(t, "runtime/nmpc/pred/slip", x_h, {"FL": pred, "FR": -pred})
        rec.series(t, "runtime/preview/mu", x_d, {"mu": 0.5 + 0.4 * pred})
        rec.series(t, "runtime/preview/v_max_mps", x_d, {"v_max": 20 + pred})
        rec.pose(t, "world/car", 20 * t, 0.0, 0.01 * t, 4.6, 1.8)
        out["rec"][k] = time.perf_counter() - c0
    return out


def bench_recorder_synthetic(block_s: float = 5.0, blocks: int = 2, out: str | None = None,
                             flush_period_s: float | None = None) -> None:
    """Caller-side recorder cost in a paced 100 Hz loop, blocks alternating --rerun off / save."""
    from ..recorder import RecorderTuning, RerunSink, make_recorder   # deferred: rerun-sdk loads only for this
    out = out or os.path.join(tempfile.mkdtemp(prefix="bench_rec_"), "bench.rrd")
    off = make_recorder("off", "bench")
    tuning = RecorderTuning() if flush_period_s is None else RecorderTuning(flush_period_s=flush_period_s)
    save = make_recorder(RerunSink("save", path=out), "bench", blueprint="traction", tuning=tuning)
    res = {"off": [], "save": []}
    t0, cpu0 = 0.0, save.stats.background_cpu_s
    for _ in range(blocks):
        for name, rec in (("off", off), ("save", save)):
            res[name].append(_recorder_block(rec, block_s, t0))
            t0 += block_s
    save.close()
    st = save.stats
    agg = {k: {m: np.concatenate([b[m] for b in v]) * 1e6 for m in ("rec", "work", "late")} for k, v in res.items()}
    pct = np.percentile
    print(f"synthetic 100 Hz loop, {blocks} x {block_s:.0f} s per recorder, per tick: {N_SCALARS} scalars, "
          f"3 series x {HORIZON} pts, 1 pose (us)")
    print(f"{'recorder':8s} {'calls med':>10s} {'p99':>8s} {'max':>8s} | {'work med':>9s} {'p99':>7s} | "
          f"{'late med':>9s} {'p99':>7s}")
    for k in ("off", "save"):
        r, w, lt = (agg[k][m] for m in ("rec", "work", "late"))
        print(f"{k:8s} {pct(r, 50):10.1f} {pct(r, 99):8.1f} {r.max():8.1f} | {pct(w, 50):9.1f} {pct(w, 99):7.1f} | "
              f"{pct(lt, 50):9.1f} {pct(lt, 99):7.1f}")
    print(f"save sink: {st.samples_dropped} dropped of {st.calls} calls, {st.samples_logged} rows in "
          f"{st.batches_sent} batches; background thread CPU {(st.background_cpu_s - cpu0) / (blocks * block_s):.1%} "
          f"of one core; queue high water {st.queue_high_water}; file {os.path.getsize(out) / 1e6:.1f} MB at {out}")
    share = pct(agg["save"]["rec"], 99) / 1e6 / TICK_S
    print(f"target: recorder p99 per tick < 5 % of the 10 ms tick -> {'met' if share < 0.05 else 'NOT met'} "
          f"({share:.2%})")


def run_bench(what: str, args) -> int:
    t0 = time.perf_counter()
    if what == "loop":
        bench_loop()
    elif what == "nmpc":
        from .nmpc_engine import main as nmpc_main   # deferred: control.traction/braking (~50 ms)
        nmpc_main()
    elif what == "codec":
        bench_codec()
    elif what == "recorder":
        bench_recorder_closed_loop()
        bench_recorder_synthetic()
    print(f"(benchmark took {time.perf_counter() - t0:.0f} s)")
    return 0
