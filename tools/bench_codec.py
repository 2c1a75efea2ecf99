"""Micro-benchmark: our checked receive path (length, E2E CRC, counter, decode, range check)
against raw cantools ``decode_message`` on the same frames, in the same run.

    python tools/bench_codec.py [--frames 20000] [--repeats 7]

Prints frames/s (median over repeats) for both and the ratio (target >= 0.5).
"""
from __future__ import annotations

import argparse
import random
import statistics
import time

from hil_runtime.canio.codec import Codec
from hil_runtime.canio.monitor import ReceiveMonitor
from hil_runtime.canio.protocol import Protocol


def make_frames(protocol: Protocol, n: int, seed: int = 1):
    """A realistic stream: the runtime's sensor frames in cycle order with varying values."""
    rng = random.Random(seed)
    codec = Codec(protocol)
    names = [m.name for m in protocol.messages if "HIL_RUNTIME" in m.receivers and m.send_type == "Cyclic"]
    frames = []
    while len(frames) < n:
        for name in names:
            spec = protocol[name]
            values = {}
            for s in spec.payload_signals:
                lo, hi = s.minimum, s.maximum
                values[s.name] = round(rng.uniform(lo, hi) * 0.5 / s.scale) * s.scale if s.choices is None else lo
            frames.append(codec.encode(name, values))
    return frames[:n]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=7)
    args = ap.parse_args(argv)
    protocol = Protocol.load()
    frames = make_frames(protocol, args.frames)
    db = protocol.db
    ours, raw = [], []
    for _ in range(args.repeats):
        # fresh monitor per repeat: the counters are a continuous stream within a repeat
        mon = ReceiveMonitor(protocol)
        t0 = time.perf_counter()
        ok = 0
        for i, m in enumerate(frames):
            if mon.process(m, i * 1e-3) is not None:
                ok += 1
        ours.append(len(frames) / (time.perf_counter() - t0))
        assert ok == len(frames), f"{len(frames) - ok} frames rejected in the benchmark stream"
        t0 = time.perf_counter()
        for m in frames:
            db.decode_message(m.arbitration_id, m.data)
        raw.append(len(frames) / (time.perf_counter() - t0))
    mo, mr = statistics.median(ours), statistics.median(raw)
    print(f"frames per repeat: {len(frames)}, repeats: {args.repeats}")
    print(f"checked decode (hil_runtime ReceiveMonitor.process): {mo:10.0f} frames/s  ({1e6 / mo:.2f} us/frame)")
    print(f"raw cantools decode_message                          : {mr:10.0f} frames/s  ({1e6 / mr:.2f} us/frame)")
    print(f"ratio ours / raw: {mo / mr:.2f}  (target >= 0.5)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
