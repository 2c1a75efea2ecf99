"""Checked receive path vs raw cantools decode (the code lives in hil_runtime.benchmarks; same as `hil bench codec`).

    python tools/bench_codec.py [--frames 20000] [--repeats 7]
"""
import argparse

from hil_runtime.benchmarks import bench_codec

if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=7)
    a = ap.parse_args()
    bench_codec(a.frames, a.repeats)
