"""Deterministic fixed-rate scheduler: tasks at integer multiples of a base tick, fixed order.

A task is a plain callable fn(tick_index: int, t_s: float) -> None with a period (in ticks)
and a phase: it runs at tick k iff k % period_ticks == phase_ticks. Due tasks run in the
scheduler's order (registration order unless set_order() says otherwise). Which tasks run at
tick k depends only on k; the clock only decides when tick k runs and which tick comes next.
"""
from __future__ import annotations

import logging
import math
import signal
import threading
from dataclasses import dataclass
from typing import Callable, Sequence

from .clocks import Clock, TickEnd
from .stats import SchedulerStats

log = logging.getLogger("hil_runtime.timing")

TaskFn = Callable[[int, float], None]


@dataclass(frozen=True)
class Task:
    name: str
    fn: TaskFn
    period_ticks: int = 1
    phase_ticks: int = 0

    def due(self, tick: int) -> bool:
        return tick % self.period_ticks == self.phase_ticks


class Scheduler:
    """Runs registered tasks tick by tick on a LockstepClock or a RealtimeClock.

    stats_window: samples kept for percentiles. warn_interval_s: overrun warnings (logger
    "hil_runtime.timing") are emitted at most once per this interval of the clock's time.
    on_error: called as on_error(task_name, tick, exception) when a task raises; the other tasks
    of the tick still run (None: the exception propagates).
    """

    def __init__(self, clock: Clock, stats_window: int = 4096, warn_interval_s: float = 1.0,
                 on_error: Callable[[str, int, Exception], None] | None = None):
        self.clock = clock
        self.on_error = on_error
        self.stats = SchedulerStats(stats_window)
        self.warn_interval_ns = round(warn_interval_s * 1e9)
        self._tasks: list[Task] = []
        self._stop = False
        self._running = False
        self._sigint = False
        self.last_tick: int | None = None      # last executed tick index
        self._last_warn_ns: int | None = None
        self._overruns_since_warn = 0
        self._skipped_since_warn = 0

    # -- registration --------------------------------------------------------------------
    def add_task(self, name: str, fn: TaskFn, period_ticks: int = 1, phase_ticks: int = 0) -> Task:
        if self._running:
            raise RuntimeError("cannot add tasks while the scheduler runs")
        if any(t.name == name for t in self._tasks):
            raise ValueError(f"task {name!r} already registered")
        if not callable(fn):
            raise TypeError(f"task {name!r}: fn is not callable")
        if not (isinstance(period_ticks, int) and period_ticks >= 1):
            raise ValueError(f"task {name!r}: period_ticks must be an int >= 1, got {period_ticks!r}")
        if not (isinstance(phase_ticks, int) and 0 <= phase_ticks < period_ticks):
            raise ValueError(f"task {name!r}: phase_ticks must be an int in [0, {period_ticks}), "
                             f"got {phase_ticks!r}")
        task = Task(name, fn, period_ticks, phase_ticks)
        self._tasks.append(task)
        self.stats.add_task(name)
        return task

    def set_order(self, names: Sequence[str]) -> None:
        """Explicit run order: a permutation of the registered task names."""
        by_name = {t.name: t for t in self._tasks}
        if sorted(names) != sorted(by_name):
            raise ValueError(f"order {list(names)} must list exactly the registered tasks {list(by_name)}")
        self._tasks = [by_name[n] for n in names]

    @property
    def tasks(self) -> tuple[Task, ...]:
        return tuple(self._tasks)

    def due_tasks(self, tick: int) -> tuple[str, ...]:
        """Names of the tasks that run at tick, in run order."""
        return tuple(t.name for t in self._tasks if t.due(tick))

    # -- running -------------------------------------------------------------------------
    def stop(self) -> None:
        """Ask the loop to stop after the current tick (callable from a task or a thread)."""
        self._stop = True

    def run_tick(self, tick: int) -> tuple[str, ...]:
        """Run exactly tick `tick` now, without waiting (lockstep driven by e.g. the sim-tick
        frame). Tick indices must increase; a gap is counted as skipped ticks."""
        if self.last_tick is not None and tick <= self.last_tick:
            raise ValueError(f"tick {tick} is not after the last executed tick {self.last_tick}")
        skipped = 0 if self.last_tick is None else tick - self.last_tick - 1
        ran = self._execute(tick)
        self.stats.record_tick(tick, skipped=skipped)
        self.last_tick = tick
        return ran

    def run(self, max_ticks: int | None = None, duration_s: float | None = None,
            first_tick: int | None = None, catch_sigint: bool = True) -> SchedulerStats:
        """Loop until stop(), max_ticks executed ticks, or duration_s of schedule time (tick
        indices first_tick .. first_tick + ceil(duration_s / tick_s) - 1, run or skipped).

        first_tick defaults to the tick after the last executed one (0 at first). With
        catch_sigint (main thread only), a first Ctrl-C finishes the current tick, records it,
        then raises KeyboardInterrupt; a second Ctrl-C interrupts at once.
        """
        clock, stats = self.clock, self.stats
        k = first_tick if first_tick is not None else (0 if self.last_tick is None else self.last_tick + 1)
        end_tick = None
        if duration_s is not None:
            end_tick = k + math.ceil(duration_s / clock.tick_s - 1e-9)
        self._stop = False
        self._sigint = False
        self._running = True
        old_handler = None
        if catch_sigint and threading.current_thread() is threading.main_thread():
            old_handler = signal.signal(signal.SIGINT, self._on_sigint)
        executed = 0
        try:
            clock.start(k)
            while not self._stop:
                if end_tick is not None and k >= end_tick:
                    break
                if max_ticks is not None and executed >= max_ticks:
                    break
                late_ns = clock.wait(k)
                ran = self._execute(k)
                done_ns = clock.now_ns()
                end = clock.finish(k, done_ns)
                skipped = end.skipped
                if end_tick is not None and end.next_tick > end_tick:
                    skipped = max(0, end_tick - k - 1)
                stats.record_tick(k, None if end.slack_ns is None else end.slack_ns / 1e3,
                                  None if late_ns is None else late_ns / 1e3, skipped, ran)
                self.last_tick = k
                executed += 1
                if end.overrun:
                    self._warn_overrun(k, end, done_ns, ran)
                if self._sigint:
                    raise KeyboardInterrupt
                k = end.next_tick
        finally:
            self._running = False
            if old_handler is not None:
                signal.signal(signal.SIGINT, old_handler)
        return stats

    # -- internals -----------------------------------------------------------------------
    def _execute(self, tick: int) -> tuple[str, ...]:
        t_s = self.clock.t_s(tick)
        now = self.clock.now_ns
        record = self.stats.record_task
        ran = []
        for task in self._tasks:
            if tick % task.period_ticks != task.phase_ticks:
                continue
            t0 = now()
            if self.on_error is None:
                task.fn(tick, t_s)
            else:
                try:
                    task.fn(tick, t_s)
                except Exception as exc:  # noqa: BLE001 - a guarded task: reported, the loop goes on
                    self.on_error(task.name, tick, exc)
            record(task.name, (now() - t0) / 1e3)
            ran.append(task.name)
        return tuple(ran)

    def _on_sigint(self, signum, frame) -> None:
        if self._sigint:                    # second Ctrl-C: do not wait for the tick
            raise KeyboardInterrupt
        self._sigint = True
        self._stop = True

    def _warn_overrun(self, tick: int, end: TickEnd, done_ns: int, ran: tuple[str, ...]) -> None:
        self._overruns_since_warn += 1
        self._skipped_since_warn += end.skipped
        if self._last_warn_ns is not None and done_ns - self._last_warn_ns < self.warn_interval_ns:
            return
        longest = ", ".join(f"{n} {us / 1e3:.2f} ms" for n, us in self.stats.tick_tasks(ran)[:3])
        log.warning("overrun at tick %d: finished %.3f ms after the next tick's release, "
                    "missed %d tick(s), next tick %d (%d overrun(s), %d skipped tick(s) since "
                    "the last warning); longest tasks: %s", tick, -end.slack_ns / 1e6, end.skipped, end.next_tick,
                    self._overruns_since_warn, self._skipped_since_warn, longest or "none")
        self._last_warn_ns = done_ns
        self._overruns_since_warn = 0
        self._skipped_since_warn = 0
