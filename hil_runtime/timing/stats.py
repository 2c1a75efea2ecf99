"""Bounded-memory timing statistics of the scheduler. All figures are in microseconds (us).

Percentiles (median, p99) are computed over the last `window` samples (a ring buffer);
counts, min and max are all-time; the jitter histogram is all-time with fixed bins.
Memory does not grow with run length.
"""
from __future__ import annotations

import bisect
import math

import numpy as np

# wake-up lateness histogram bin edges, us: bin i is [edges[i], edges[i+1]), the last is open
JITTER_EDGES_US = (0, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000)


def percentile(values, q: float) -> float:
    """q-th percentile (0..100) with numpy's default linear interpolation; NaN if empty."""
    a = np.asarray(values, dtype=float)
    return float(np.percentile(a, q)) if a.size else math.nan


class RingBuffer:
    """The last `capacity` float samples, in a preallocated array."""

    def __init__(self, capacity: int):
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self._buf = np.zeros(int(capacity))
        self.total = 0                       # samples pushed, all-time

    def __len__(self) -> int:
        return min(self.total, self._buf.size)

    def push(self, x: float) -> None:
        self._buf[self.total % self._buf.size] = x
        self.total += 1

    def values(self) -> np.ndarray:
        """A copy of the held samples, oldest first."""
        n, cap = self.total, self._buf.size
        if n <= cap:
            return self._buf[:n].copy()
        i = n % cap
        return np.concatenate((self._buf[i:], self._buf[:i]))


class Histogram:
    """Fixed-bin counting histogram; values below edges[0] go to `underflow`."""

    def __init__(self, edges=JITTER_EDGES_US):
        edges = tuple(float(e) for e in edges)
        if len(edges) < 1 or any(b <= a for a, b in zip(edges, edges[1:])):
            raise ValueError(f"histogram edges must be strictly increasing, got {edges}")
        self.edges = edges
        self.counts = [0] * len(edges)
        self.underflow = 0

    def add(self, x: float) -> None:
        if x < self.edges[0]:
            self.underflow += 1
        else:
            self.counts[bisect.bisect_right(self.edges, x) - 1] += 1

    def labels(self) -> list[str]:
        e = [f"{v:g}" for v in self.edges]
        return [f"{a}-{b}" for a, b in zip(e, e[1:])] + [f">={e[-1]}"]


class SampleStats:
    """Streaming count/min/max/last plus a ring buffer for percentiles."""

    def __init__(self, window: int):
        self.ring = RingBuffer(window)
        self.count = 0
        self.min = math.inf
        self.max = -math.inf
        self.last = math.nan

    def push(self, x: float) -> None:
        self.ring.push(x)
        self.count += 1
        self.last = x
        if x < self.min:
            self.min = x
        if x > self.max:
            self.max = x

    def percentile(self, q: float) -> float:
        return percentile(self.ring.values(), q)

    def percentiles(self, qs: tuple[float, ...]) -> list[float]:
        """Several percentiles (0..100) from one copy and one numpy call (the live summary builds these in the
        loop: one call each cost ~40-140 us); NaN if empty."""
        a = self.ring.values()
        return [float(v) for v in np.percentile(a, qs)] if a.size else [math.nan] * len(qs)

    def median(self) -> float:
        return self.percentile(50.0)

    def min_or_nan(self) -> float:
        return self.min if self.count else math.nan

    def max_or_nan(self) -> float:
        return self.max if self.count else math.nan


class SchedulerStats:
    """What the scheduler measured. Attributes are live (read them from a status/record task).

    ticks: executed ticks; overruns: ticks that finished after the next tick's release
    (slack < 0); skipped_ticks: tick indices never run (overrun skips, or gaps given to
    run_tick); consecutive_overruns: the current overrun streak (for the safety gate).
    slack (us) = next tick's release time minus this tick's completion, signed;
    lateness (us) = wake-up time minus the tick's release time (>= 0).
    """

    def __init__(self, window: int = 4096, jitter_edges_us=JITTER_EDGES_US):
        self.window = int(window)
        self.ticks = 0
        self.overruns = 0
        self.skipped_ticks = 0
        self.consecutive_overruns = 0
        self.max_consecutive_overruns = 0
        self.last_tick: int | None = None
        self.slack_us = SampleStats(self.window)
        self.lateness_us = SampleStats(self.window)
        self.jitter = Histogram(jitter_edges_us)
        self.tasks: dict[str, SampleStats] = {}
        self.overrun_longest_task: dict[str, int] = {}    # task name -> overrun ticks it was the longest task of
        self.worst_overrun: dict | None = None            # the overrun tick with the least slack, its task times

    def add_task(self, name: str) -> None:
        self.tasks.setdefault(name, SampleStats(self.window))

    def record_task(self, name: str, exec_us: float) -> None:
        s = self.tasks.get(name)
        if s is None:
            s = self.tasks[name] = SampleStats(self.window)
        s.push(exec_us)

    def record_tick(self, tick: int, slack_us: float | None = None,
                    lateness_us: float | None = None, skipped: int = 0, ran: tuple[str, ...] = ()) -> None:
        """One executed tick. slack/lateness are None where the clock has no deadlines; ``ran``: the tasks it
        ran (their times are in an overrun's report)."""
        self.ticks += 1
        self.last_tick = tick
        self.skipped_ticks += skipped
        if lateness_us is not None:
            self.lateness_us.push(lateness_us)
            self.jitter.add(lateness_us)
        if slack_us is not None:
            self.slack_us.push(slack_us)
            if slack_us < 0:
                self.overruns += 1
                self.consecutive_overruns += 1
                self.max_consecutive_overruns = max(self.max_consecutive_overruns,
                                                    self.consecutive_overruns)
                self._note_overrun(tick, slack_us, lateness_us, ran)
            else:
                self.consecutive_overruns = 0

    def tick_tasks(self, ran: tuple[str, ...]) -> list[tuple[str, float]]:
        """(task, exec us) of the tick that just ran the tasks ``ran`` (each one's last sample), longest first."""
        return sorted(((n, self.tasks[n].last) for n in ran), key=lambda t: -t[1])

    def _note_overrun(self, tick: int, slack_us: float, lateness_us: float | None, ran: tuple[str, ...]) -> None:
        """Which task was the longest in this overrun tick (counted), and the worst overrun's task times: where
        a tick's 10 ms went, without a profiler."""
        longest = self.tick_tasks(ran)
        if longest:
            name = longest[0][0]
            self.overrun_longest_task[name] = self.overrun_longest_task.get(name, 0) + 1
        if self.worst_overrun is None or slack_us < self.worst_overrun["slack_us"]:
            self.worst_overrun = {"tick": tick, "slack_us": slack_us, "wake_up_late_us": lateness_us,
                                  "tasks_us": {n: round(us, 1) for n, us in longest}}

    def summary(self) -> dict:
        """Flat dict of figures (us). Percentiles over the last `window` ticks; NaN if no samples.

        slack_p99_us is the worst-side 99th percentile: 99 % of ticks had at least this much
        slack (the 1st percentile of the signed slack). lateness_p99_us is the usual 99th.
        """
        s, w = self.slack_us, self.lateness_us
        slack_median, slack_p1 = s.percentiles((50.0, 1.0))
        late_median, late_p99 = w.percentiles((50.0, 99.0))
        tasks = {name: (t, *t.percentiles((50.0, 99.0))) for name, t in self.tasks.items()}
        return {
            "ticks": self.ticks,
            "overruns": self.overruns,
            "skipped_ticks": self.skipped_ticks,
            "consecutive_overruns": self.consecutive_overruns,
            "max_consecutive_overruns": self.max_consecutive_overruns,
            "last_tick": self.last_tick,
            "window": self.window,
            "slack_median_us": slack_median,
            "slack_p99_us": slack_p1,
            "slack_min_us": s.min_or_nan(),
            "lateness_median_us": late_median,
            "lateness_p99_us": late_p99,
            "lateness_max_us": w.max_or_nan(),
            "jitter_hist": {"edges_us": list(self.jitter.edges), "counts": list(self.jitter.counts),
                            "underflow": self.jitter.underflow},
            "tasks": {name: {"runs": t.count, "median_us": med, "p99_us": p99, "max_us": t.max_or_nan()}
                      for name, (t, med, p99) in tasks.items()},
            "overrun_longest_task": dict(self.overrun_longest_task),
            "worst_overrun": self.worst_overrun,
        }

    def format(self) -> str:
        """Short human-readable table."""
        d = self.summary()
        lines = [f"ticks {d['ticks']}  overruns {d['overruns']}  skipped {d['skipped_ticks']}  "
                 f"max overrun streak {d['max_consecutive_overruns']}  (percentiles over last "
                 f"{min(self.window, max(d['ticks'], 1))} ticks)",
                 f"{'':14s}{'median':>10s}{'p99':>10s}{'worst':>10s}",
                 f"{'slack_us':14s}{d['slack_median_us']:10.1f}{d['slack_p99_us']:10.1f}"
                 f"{d['slack_min_us']:10.1f}",
                 f"{'wake_late_us':14s}{d['lateness_median_us']:10.1f}{d['lateness_p99_us']:10.1f}"
                 f"{d['lateness_max_us']:10.1f}",
                 f"{'task':14s}{'median':>10s}{'p99':>10s}{'max':>10s}{'runs':>9s}  (exec us)"]
        for name, t in d["tasks"].items():
            lines.append(f"{name[:14]:14s}{t['median_us']:10.1f}{t['p99_us']:10.1f}"
                         f"{t['max_us']:10.1f}{t['runs']:9d}")
        if self.lateness_us.count:
            bins = "  ".join(f"{lab}:{c}" for lab, c in zip(self.jitter.labels(), self.jitter.counts) if c)
            lines.append(f"wake-up lateness histogram (us): {bins}")
        return "\n".join(lines)
