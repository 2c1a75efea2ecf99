"""The lockstep handshake on the bus (SIM_TICK / RUNTIME_ACK, see the DBC) and the bounded drain both
nodes use around it: no start-up loop waits for the bus to fall silent (a busy bus never does)."""
from __future__ import annotations

import time
from typing import Callable

READY_TICK = 0xFFFFFFFF   # RUNTIME_ACK with this TickIndex: "runtime up, waiting for SIM_TICK 0"
DRAIN_QUIET_S = 0.05      # a drain ends when nothing came for this long [s] ...
DRAIN_MAX_S = 0.2         # ... and at the latest after this long, however busy the bus [s]


def drain(bus, max_s: float = DRAIN_MAX_S, quiet_s: float = DRAIN_QUIET_S,
          clock: Callable[[], float] = time.monotonic) -> int:
    """Read and drop what ``bus`` receives until nothing came for ``quiet_s`` or ``max_s`` passed on
    ``clock``, whichever is first; returns the number of frames dropped. Bounded in time by design:
    every ``recv`` waits at most the time left, and the loop ends when none is left."""
    deadline = clock() + max_s
    n = 0
    while (left := deadline - clock()) > 0:
        if bus.recv(min(quiet_s, left)) is None:
            break
        n += 1
    return n
