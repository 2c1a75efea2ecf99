"""How often and how long the host takes the CPU away from a busy thread (timer interrupts, a hypervisor's
exits): the gaps a tight loop of clock reads sees. A benchmark prints it beside its p99, because on a VM each
interruption costs tens of µs and a step of duration d is hit with probability about d x the rate."""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

GAP_MIN_NS = 5_000      # a gap between two clock reads longer than this counts as an interruption [ns]


@dataclass(frozen=True)
class HostNoise:
    rate_per_s: float       # interruptions per second of busy time [1/s]
    median_us: float        # their median length [µs]
    p90_us: float           # their 90th percentile [µs]
    max_us: float           # the longest [µs]

    def hit_share(self, step_us: float) -> float:
        """The share of steps of ``step_us`` [µs] that one or more interruptions land in [-] (Poisson)."""
        return float(1.0 - np.exp(-self.rate_per_s * step_us * 1e-6))

    def describe(self) -> str:
        return (f"{self.rate_per_s:.0f} interruptions/s of median {self.median_us:.0f} µs "
                f"(p90 {self.p90_us:.0f}, max {self.max_us:.0f})")


def measure(duration_s: float = 1.0) -> HostNoise:
    """Busy-loop ``duration_s`` [s] on this thread's CPU and collect the gaps between clock reads."""
    clock = time.perf_counter_ns
    gaps = []
    start = last = clock()
    end = start + int(duration_s * 1e9)
    while last < end:
        now = clock()
        if now - last > GAP_MIN_NS:
            gaps.append(now - last)
        last = now
    g = np.asarray(gaps, float) / 1e3
    span_s = (last - start) * 1e-9
    if not g.size:
        return HostNoise(0.0, 0.0, 0.0, 0.0)
    return HostNoise(g.size / span_s, float(np.median(g)), float(np.percentile(g, 90)), float(g.max()))


__all__ = ["GAP_MIN_NS", "HostNoise", "measure"]
