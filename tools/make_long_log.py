"""A long bus log for the replay benchmark: the `long_drive` scenario (or another) run in lockstep,
simulator and runtime over a virtual bus, as `hil demo` does, for as long as asked.

    python tools/make_long_log.py [--minutes 60] [--scenario long_drive] [--controller pre_nmpc] [--out DIR]
                                  [--bus-log bus.blf]

Writes DIR/bus.log (candump text, ~5.9 million frames per hour of long_drive with its 500 frames/s
of other ECUs' traffic; ``--bus-log bus.blf``: Vector BLF, or any python-can suffix) with summary.json
and traces beside it, so `hil replay DIR/bus.log --check`
finds the scenario and controller. Takes as long as the closed loop needs (printed at the end).
"""
from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hil_runtime.config.scenario import load_scenario  # noqa: E402
from hil_runtime.plan import RunOptions, resolve  # noqa: E402
from hil_runtime.harness.lockstep import run_lockstep  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--minutes", type=float, default=60.0, help="simulated drive length [min]")
    ap.add_argument("--scenario", default="long_drive")
    ap.add_argument("--controller", default="pre_nmpc")
    ap.add_argument("--out", type=Path, default=Path("runs/long_drive_log"))
    ap.add_argument("--bus-log", default="bus.log", help="log file name; its suffix picks the python-can writer")
    a = ap.parse_args()
    sc = replace(load_scenario(a.scenario), duration_s=60.0 * a.minutes)
    t0 = time.perf_counter()
    res = run_lockstep(resolve(sc, a.controller), a.out, RunOptions(bus_log_name=a.bus_log),
                       progress=lambda k, n: print(f"\r  tick {k}/{n}", end="", file=sys.stderr, flush=True)
                       if k % 30000 == 0 else None)
    s = res.summary
    print(f"\n{res.files['bus_log']}: {s['sim_time_s']:.0f} s simulated in {time.perf_counter() - t0:.0f} s, "
          f"runtime rx {s['runtime']['frames_rx']} tx {s['runtime']['frames_tx']}, deepest mode "
          f"{s['runtime']['deepest_mode']}, solver failures {s['runtime']['solver_failures']}")


if __name__ == "__main__":
    main()
