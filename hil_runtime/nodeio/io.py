"""Bus and bus log of a node process, closed on every exit."""
from __future__ import annotations

import contextlib
from pathlib import Path

from ..canio.bus import BusConfig, accept_filters, open_bus, set_socketcan_rcvbuf
from ..canio.buslog import BusLog
from ..canio.resilient import ResilientBus


def open_resilient(bus_cfg: BusConfig | None, ns, can_filters=None) -> ResilientBus:
    """The node's bus: opened now (errors propagate), reopened by itself after interface failures;
    ``can_filters`` (python-can acceptance filters, e.g. ``canio.bus.accept_filters``) are set on every
    bus it opens (in the kernel on SocketCAN, in hardware where the interface has them, else in ``recv``)."""
    return ResilientBus(lambda: open_bus(bus_cfg, ns), on_open=set_socketcan_rcvbuf, can_filters=can_filters)


def receive_filters(messages) -> list[dict]:
    """The acceptance filters of a node that receives exactly these messages (each with ``frame_id`` and
    ``spec.message.is_extended_frame``, e.g. ``Interface.sent_by_vehicle()`` for the runtime)."""
    return accept_filters((m.frame_id, m.spec.message.is_extended_frame) for m in messages)


@contextlib.contextmanager
def node_io(bus_cfg: BusConfig | None, ns, log_path: Path, recorder=None, dbc: str | None = None,
            can_filters=None):
    """(bus, bus log) for a node process; on any exit the log and the recording are flushed and
    closed and the bus is shut down. ``dbc``: attached to an ``.mf4`` log; ``can_filters``: the bus
    receives only those frames (``receive_filters``)."""
    buslog = BusLog(log_path, dbc=dbc)
    try:
        bus = open_resilient(bus_cfg, ns, can_filters)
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
