"""The scheduler's two clocks, behind one interface.

Tick k has nominal time t_s = k * tick_s (an integer index times the tick, never an
accumulated float). A clock decides *when* tick k runs and which tick runs next; it never
changes *what* runs at tick k (that depends on k only).

- LockstepClock: no waiting; ticks follow each other (or are driven one by one by an
  external source such as the simulator's sim-tick frame, via Scheduler.run_tick(k)).
- RealtimeClock: absolute deadlines release_k = t0 + k * tick on a monotonic ns clock (no
  drift); sleeps until spin_margin before the release, then spins to it. On an overrun it
  skips the missed ticks (no catch-up burst, phase preserved).
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, Protocol

OVERRUN_POLICIES = ("skip", "late")


@dataclass(frozen=True)
class TickEnd:
    """What the clock decided after tick k completed."""
    next_tick: int
    slack_ns: int | None     # next release minus completion (signed); None without deadlines
    skipped: int             # tick indices between k and next_tick that will never run

    @property
    def overrun(self) -> bool:
        return self.slack_ns is not None and self.slack_ns < 0


class Clock(Protocol):
    tick_s: float
    tick_ns: int
    realtime: bool

    def t_s(self, tick: int) -> float: ...

    def now_ns(self) -> int: ...

    def start(self, first_tick: int = 0) -> None: ...

    def wait(self, tick: int) -> int | None: ...

    def finish(self, tick: int, done_ns: int) -> TickEnd: ...


def _tick_ns(tick_s: float) -> int:
    if not tick_s > 0:
        raise ValueError(f"tick_s must be > 0, got {tick_s}")
    ns = round(tick_s * 1e9)
    if ns < 1:
        raise ValueError(f"tick_s too small: {tick_s}")
    return ns


class LockstepClock:
    """Simulated time: advances only by ticks; results never depend on wall time.

    measure_ns is used only to measure task execution times for the statistics; it has no
    influence on which tick or task runs, or on t_s.
    """
    realtime = False

    def __init__(self, tick_s: float = 0.01,
                 measure_ns: Callable[[], int] = time.perf_counter_ns):
        self.tick_ns = _tick_ns(tick_s)
        self.tick_s = float(tick_s)
        self._measure_ns = measure_ns

    def t_s(self, tick: int) -> float:
        return tick * self.tick_s

    def now_ns(self) -> int:
        return self._measure_ns()

    def start(self, first_tick: int = 0) -> None:
        pass

    def wait(self, tick: int) -> None:
        return None

    def finish(self, tick: int, done_ns: int) -> TickEnd:
        return TickEnd(tick + 1, None, 0)


class RealtimeClock:
    """Wall clock with absolute deadlines on a monotonic ns source.

    tick_s: base tick, s. spin_margin_s: sleep until this long before the release, then
    busy-wait (0 = sleep only). overrun_policy: "skip" (default) runs next the first tick whose
    release is still in the future; "late" runs the most recent missed tick at once (late) and
    skips the older ones. Both never burst. monotonic_ns / sleep are injectable for tests.
    """
    realtime = True

    def __init__(self, tick_s: float = 0.01, spin_margin_s: float = 200e-6,
                 overrun_policy: str = "skip",
                 monotonic_ns: Callable[[], int] = time.monotonic_ns,
                 sleep: Callable[[float], None] = time.sleep):
        if overrun_policy not in OVERRUN_POLICIES:
            raise ValueError(f"overrun_policy must be one of {OVERRUN_POLICIES}, got {overrun_policy!r}")
        if spin_margin_s < 0:
            raise ValueError(f"spin_margin_s must be >= 0, got {spin_margin_s}")
        self.tick_ns = _tick_ns(tick_s)
        self.tick_s = float(tick_s)
        self.spin_margin_ns = round(spin_margin_s * 1e9)
        self.overrun_policy = overrun_policy
        self._mono = monotonic_ns
        self._sleep = sleep
        self.t0_ns: int | None = None          # release time of tick 0

    def t_s(self, tick: int) -> float:
        return tick * self.tick_s

    def now_ns(self) -> int:
        return self._mono()

    def start(self, first_tick: int = 0) -> None:
        """Anchor the grid so that first_tick is released now."""
        self.t0_ns = self._mono() - first_tick * self.tick_ns

    def release_ns(self, tick: int) -> int:
        if self.t0_ns is None:
            raise RuntimeError("RealtimeClock.start() was not called")
        return self.t0_ns + tick * self.tick_ns

    def wait(self, tick: int) -> int:
        """Block until tick's release time; return the wake-up lateness, ns (>= 0)."""
        target = self.release_ns(tick)
        now = self._mono()
        remaining = target - now - self.spin_margin_ns
        if remaining > 0:
            self._sleep(remaining * 1e-9)
            now = self._mono()
        while now < target:
            now = self._mono()
        return now - target

    def finish(self, tick: int, done_ns: int) -> TickEnd:
        slack = self.release_ns(tick + 1) - done_ns
        if slack >= 0:
            return TickEnd(tick + 1, slack, 0)
        last_released = (done_ns - self.t0_ns) // self.tick_ns      # >= tick + 1 here
        nxt = last_released + 1 if self.overrun_policy == "skip" else last_released
        return TickEnd(nxt, slack, nxt - tick - 1)
