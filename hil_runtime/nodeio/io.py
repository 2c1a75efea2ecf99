"""Bus and bus log of a node process, closed on every exit."""
from __future__ import annotations

import contextlib
from pathlib import Path

from ..canio.bus import BusConfig, open_bus, set_socketcan_rcvbuf
from ..canio.buslog import BusLog
from ..canio.resilient import ResilientBus


def open_resilient(bus_cfg: BusConfig | None, ns) -> ResilientBus:
    """The node's bus: opened now (errors propagate), reopened by itself after interface failures."""
    return ResilientBus(lambda: open_bus(bus_cfg, ns), on_open=set_socketcan_rcvbuf)


@contextlib.contextmanager
def node_io(bus_cfg: BusConfig | None, ns, log_path: Path, recorder=None, dbc: str | None = None):
    """(bus, bus log) for a node process; on any exit the log and the recording are flushed and
    closed and the bus is shut down. ``dbc``: attached to an ``.mf4`` log."""
    buslog = BusLog(log_path, dbc=dbc)
    try:
        bus = open_resilient(bus_cfg, ns)
    except BaseException:
        buslog.close()
        raise
    try:
        yield bus, buslog
    finally:
        buslog.close()
        if recorder is not None:
            recorder.close()
        bus.shutdown()
