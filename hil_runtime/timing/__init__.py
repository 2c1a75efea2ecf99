"""Deterministic fixed-rate scheduler, its clocks (lockstep / real time) and timing statistics."""
from .clocks import OVERRUN_POLICIES, Clock, LockstepClock, RealtimeClock, TickEnd
from .rt_setup import RealtimeReport, apply_realtime, realtime_process, restore_realtime
from .scheduler import Scheduler, Task
from .stats import JITTER_EDGES_US, Histogram, RingBuffer, SampleStats, SchedulerStats, percentile

__all__ = [
    "Clock", "LockstepClock", "RealtimeClock", "TickEnd", "OVERRUN_POLICIES",
    "Scheduler", "Task",
    "SchedulerStats", "SampleStats", "RingBuffer", "Histogram", "percentile", "JITTER_EDGES_US",
    "RealtimeReport", "apply_realtime", "restore_realtime", "realtime_process",
]
