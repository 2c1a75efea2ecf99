"""Recorder cost in a synthetic paced 100 Hz loop (the code lives in hil_runtime.benchmarks; `hil bench recorder`
runs it after the closed-loop measurement).

    python tools/bench_recorder.py [--block-s 5] [--blocks 2] [--out /tmp/bench.rrd] [--flush-period-s S]
"""
import argparse

from hil_runtime.benchmarks import bench_recorder_synthetic

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--block-s", type=float, default=5.0, help="seconds per block")
    ap.add_argument("--blocks", type=int, default=2, help="off/save block pairs")
    ap.add_argument("--flush-period-s", type=float, default=None, help="Recorder flush_period_s")
    ap.add_argument("--out", default=None, help=".rrd path for the save sink (default: temp file)")
    a = ap.parse_args()
    bench_recorder_synthetic(a.block_s, a.blocks, a.out, a.flush_period_s)
