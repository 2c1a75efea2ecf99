"""The optional parts of a run and how a node is attached: ``RunOptions`` (recording, bus log, XCP,
calibration, the V2X key, pacing), ``NodeWiring`` (its bus, bus log, recorder, clock) and
``ProcessOptions`` (a node as its own process: lockstep or real time, the real-time set-up)."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from ..xcp import XcpConfig


@dataclass(frozen=True)
class RunOptions:
    """The optional parts of a run; none of it changes what the run computes."""
    rerun: str = "off"                            # recorder sink spec (recorder.sinks.RerunSink.parse)
    bus_log_name: str = "bus.log"
    xcp: XcpConfig | None = None                  # serve XCP from the runtime (enabled=True)
    xcp_key: bytes | None = field(default=None, repr=False)   # XCP seed & key secret (default: $HIL_XCP_KEY_FILE)
    cal_file: str | Path | None = None            # calibration file applied at the first tick
    cal_schedule: dict | None = None              # {tick: {name: value}} staged at those ticks
    secoc_key: bytes | None = None                # the V2X key (default: $HIL_V2X_KEY, else one per run)
    pace_s: float | None = None                   # hold each lockstep tick to this wall period [s]
    channel: str | None = None                    # the virtual bus channel of a one-process run


@dataclass
class NodeWiring:
    """What a node is attached to: its bus, bus log, recorder and clock (None: lockstep), and the XCP bus."""
    bus: object = None
    buslog: object = None
    recorder: object = None
    clock: object = None
    xcp_bus: object = None
    lockstep: bool = True
    extras: dict = field(default_factory=dict)


@dataclass(frozen=True)
class ProcessOptions:
    """A node process's clock and its real-time set-up (reported, not assumed: the OS may refuse)."""
    realtime: bool = False                  # wall-clock ticks (else lockstep with the other node)
    wait_s: float = 60.0                    # lockstep: wait this long for the other node [s]
    rt_priority: int | None = None          # SCHED_FIFO priority 1-99
    rt_cpus: tuple[int, ...] | None = None  # CPUs to pin the loop to
    rt_no_gc: bool = False                  # no automatic garbage collection during the run


__all__ = ["NodeWiring", "ProcessOptions", "RunOptions"]
