"""Best-effort real-time process settings: SCHED_FIFO, CPU affinity, gc.disable.

``disable_gc``: one full collection, then ``gc.freeze()`` (everything built so far moves to the
permanent generation: never scanned again) and ``gc.disable()``. The loop itself allocates no
reference cycles per tick (``tests/test_streamed_trace.py`` counts them), so nothing piles up
without the collector; ``restore_realtime`` unfreezes and re-enables it.

Everything is optional and reported, never assumed: the report says what is actually in
effect after the call (read back from the OS) and why anything was not applied. Nothing
raises if not permitted. Call from the thread that runs the loop (Linux applies the
scheduling policy per thread).
"""
from __future__ import annotations

import gc
import os
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Iterable, Iterator


@dataclass
class RealtimeReport:
    fifo_priority: int | None = None          # SCHED_FIFO priority in effect (None: not applied)
    cpus: tuple[int, ...] | None = None       # CPU affinity in effect after the call (None: unchanged)
    gc_disabled: bool = False                 # automatic garbage collection switched off by us
    gc_frozen: int = 0                        # objects moved to the permanent generation (gc.freeze)
    notes: list[str] = field(default_factory=list)   # why a request was not (fully) applied
    # previous state, for restore_realtime()
    _prev_sched: tuple[int, int] | None = None
    _prev_cpus: frozenset[int] | None = None

    def as_dict(self) -> dict:
        return {"fifo_priority": self.fifo_priority, "cpus": self.cpus,
                "gc_disabled": self.gc_disabled, "gc_frozen": self.gc_frozen, "notes": list(self.notes)}


def apply_realtime(priority: int | None = None, cpus: Iterable[int] | None = None,
                   disable_gc: bool = False) -> RealtimeReport:
    """Request SCHED_FIFO at `priority` (1..99), affinity to `cpus`, and/or gc.disable()."""
    rep = RealtimeReport()
    if priority is not None:
        if not hasattr(os, "sched_setscheduler") or not hasattr(os, "SCHED_FIFO"):
            rep.notes.append("SCHED_FIFO not available on this OS")
        else:
            try:
                prev = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
                rep._prev_sched = prev
            except (OSError, ValueError) as e:
                rep.notes.append(f"SCHED_FIFO priority {priority} not applied: {e}")
            if os.sched_getscheduler(0) == os.SCHED_FIFO:
                rep.fifo_priority = os.sched_getparam(0).sched_priority
    if cpus is not None:
        want = set(int(c) for c in cpus)
        if not hasattr(os, "sched_setaffinity"):
            rep.notes.append("CPU affinity not available on this OS")
        else:
            try:
                prev_cpus = frozenset(os.sched_getaffinity(0))
                os.sched_setaffinity(0, want)
                rep._prev_cpus = prev_cpus
            except (OSError, ValueError) as e:
                rep.notes.append(f"CPU affinity {sorted(want)} not applied: {e}")
            got = set(os.sched_getaffinity(0))
            rep.cpus = tuple(sorted(got))
            if got != want and rep._prev_cpus is not None:
                rep.notes.append(f"CPU affinity is {sorted(got)}, requested {sorted(want)}")
    if disable_gc:
        if gc.isenabled():
            gc.collect()
            gc.freeze()
            gc.disable()
            rep.gc_disabled = True
            rep.gc_frozen = gc.get_freeze_count()
        else:
            rep.notes.append("gc was already disabled by someone else")
    return rep


def restore_realtime(rep: RealtimeReport) -> None:
    """Undo what apply_realtime() changed (best effort, never raises)."""
    if rep._prev_sched is not None:
        try:
            os.sched_setscheduler(0, rep._prev_sched[0], os.sched_param(rep._prev_sched[1]))
        except (OSError, ValueError):
            pass
        rep._prev_sched = None
    if rep._prev_cpus is not None:
        try:
            os.sched_setaffinity(0, rep._prev_cpus)
        except (OSError, ValueError):
            pass
        rep._prev_cpus = None
    if rep.gc_disabled:
        gc.unfreeze()
        gc.enable()
        rep.gc_disabled = False


@contextmanager
def realtime_process(priority: int | None = None, cpus: Iterable[int] | None = None,
                     disable_gc: bool = False) -> Iterator[RealtimeReport]:
    rep = apply_realtime(priority, cpus, disable_gc)
    try:
        yield rep
    finally:
        restore_realtime(rep)
