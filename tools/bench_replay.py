"""Replay throughput and memory on a long bus log (a benchmark; never a pass/fail test).

    python tools/make_long_log.py --minutes 60 --out runs/long_drive_log    # once: ~5.9 M frames
    python tools/bench_replay.py runs/long_drive_log/bus.log [--controller pre_nmpc] [--check]

Reports, from one run: the replay's real-time factor (recorded time / loop wall time, the runtime
build excluded), frames per second, the peak RSS and the RSS sampled along the log (bounded memory
means flat, whatever the log's length), and the baseline on the same file: python-can's
``LogReader`` reading every frame and nothing else (the ratio is the runtime's share of the cost).
"""
from __future__ import annotations

import argparse
import json
import resource
import sys
import time
from pathlib import Path

import can

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hil_runtime.config.scenario import load_scenario  # noqa: E402
from hil_runtime.plan import resolve  # noqa: E402
from hil_runtime.harness.replay import format_report, replay, scenario_of_log  # noqa: E402


def rss_mib() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("log", type=Path)
    ap.add_argument("--controller", default=None)
    ap.add_argument("--scenario", default=None)
    ap.add_argument("--check", action="store_true", help="print the --check result too")
    ap.add_argument("--out", type=Path, default=Path("runs/bench_replay"))
    a = ap.parse_args()
    name, ctrl = scenario_of_log(a.log)
    sc = load_scenario(a.scenario or name or "long_drive")
    ctrl = a.controller or ctrl or sc.controller

    t0 = time.perf_counter()
    n = sum(1 for _ in can.LogReader(str(a.log)))
    parse_s = time.perf_counter() - t0

    samples = []
    report, _ = replay(a.log, resolve(sc, ctrl), a.out,
                       progress=lambda k: samples.append((k, rss_mib())) if k % 30000 == 0 else None)
    loop_s = report.wall_s - report.build_s
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(format_report(report, a.check))
    print(f"log: {a.log} ({a.log.stat().st_size / 2**20:.0f} MiB, {n} frames, {report.recorded_s:.0f} s recorded)")
    print(f"replay with {ctrl}: {loop_s:.1f} s for {report.ticks} ticks = {report.real_time_factor:.2f}x real time, "
          f"{report.frames_read / loop_s:.0f} frames/s, {1e3 * loop_s / max(report.ticks, 1):.2f} ms per tick")
    print(f"baseline, python-can LogReader alone on the same file: {parse_s:.1f} s ({n / parse_s:.0f} frames/s); "
          f"replay / read = {loop_s / parse_s:.1f}")
    print(f"memory: peak RSS {peak:.0f} MiB; RSS along the log (tick: MiB): "
          + ", ".join(f"{k}: {m:.0f}" for k, m in samples))
    (a.out / "bench_replay.json").write_text(json.dumps(
        {"report": report.to_dict(), "parse_s": parse_s, "frames": n, "peak_rss_mib": peak, "rss": samples},
        indent=2, default=str))


if __name__ == "__main__":
    main()
