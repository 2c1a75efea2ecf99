"""A python-can bus that survives its interface: errors are counted, the bus is reopened with back-off.

python-can raises ``CanOperationError`` (``Network is down`` when ``ip link set can0 down``,
``No buffer space available`` when the TX queue is full, ``No such device`` when a USB adapter
is unplugged). A node must not die of that: ``ResilientBus`` wraps the bus a node uses, counts
every failure, and after ``reopen_after`` send failures in a row (at once for a receive failure or
a vanished or downed interface) shuts the bus down and reopens it through the same opener, with exponential back-off.
While it is down ``recv`` returns None (after waiting out its timeout) and ``send`` raises
``can.CanOperationError``; the node reports the bus_error fault and keeps ticking. Bus error frames
are not failures here: they arrive as messages and the receive monitor counts them.

``BusWrapper`` is the python-can bus over another bus that ``ResilientBus`` and the fault-injecting bus
(``faults.inject.FaultyBus``) are; ``bus_stats(bus)`` gives failures, reopens and the last error of any
bus a node may get (a wrapper, or a plain python-can bus: zeros).
"""
from __future__ import annotations

import errno
import logging
import time
from typing import Callable, NamedTuple

import can
from can.bus import BusState, CanProtocol

log = logging.getLogger("hil_runtime.canio")

SKIP_MAX = 10_000          # frames a filtered recv skips at most in one call (then: no frame)
_FATAL_ERRNOS = {errno.ENETDOWN, errno.ENODEV, errno.ENXIO, errno.EBADF, errno.ENETUNREACH}


def _errno_of(exc: BaseException) -> int | None:
    for e in (exc, exc.__cause__, exc.__context__):
        code = getattr(e, "errno", None) or getattr(e, "error_code", None)
        if isinstance(code, int):
            return code
    return None


def filters_in_driver(bus) -> bool:
    """Does ``bus`` take acceptance filters itself (kernel, hardware, or a wrapper that passes them on)?
    True when its class overrides python-can's ``_apply_filters`` hook (socketcan: ``CAN_RAW_FILTER``)."""
    return isinstance(bus, can.BusABC) and type(bus)._apply_filters is not can.BusABC._apply_filters


def _exact_ids(filters) -> frozenset | None:
    """{(ID, extended)} when every filter matches exactly one ID of a stated kind (``canio.bus.accept_filters``):
    a set lookup instead of python-can's loop over the filters; None otherwise."""
    if not filters:
        return None
    ids = set()
    for f in filters:
        ext = f.get("extended")
        if ext is None or f["can_mask"] != (0x1FFFFFFF if ext else 0x7FF):
            return None
        ids.add((f["can_id"], bool(ext)))
    return frozenset(ids)


class _NoFrame(Exception):
    """Inside BusWrapper.recv: the wrapped bus gave no frame (timeout, or it failed): recv returns None now."""


class BusWrapper(can.BusABC):
    """A python-can bus over another bus ``self.bus`` (None while a ResilientBus is down); explicit delegation.

    ``recv`` is python-can's (``_recv_internal`` reads the wrapped bus) and returns None as soon as the
    wrapped bus's ``recv`` does: a wrapper adds no waiting of its own. Filters: when the wrapped bus filters
    itself (:func:`filters_in_driver`) ``set_filters`` is passed down and its frames come back filtered;
    otherwise they are applied here, in software before anything is decoded, to data frames only: error frames
    always pass (as SocketCAN's ``CAN_RAW_FILTER`` lets them through; the receive monitor counts them), and
    ``recv(0)`` skips the frames filtered out while more are waiting (python-can's own loop would return None
    at the first one: a non-blocking drain would stop there). ``shutdown`` shuts the wrapped bus down, once.
    ``channel_info``, ``channel``, ``state``, ``protocol``, ``fileno`` and ``flush_tx_buffer`` are the
    wrapped bus's."""

    def __init__(self, bus, can_filters=None, **kwargs):
        self.bus = bus
        self._filters_below = False            # our filters are applied by the wrapped bus
        super().__init__(channel=self.channel, can_filters=can_filters, **kwargs)

    # -- what the wrapped bus is --------------------------------------------------------------
    @property
    def channel_info(self) -> str:
        return getattr(self.bus, "channel_info", "") if self.bus is not None else "down"

    @property
    def channel(self):
        """The wrapped bus's channel (socketcan: ``'vcan0'``); None if it has none."""
        return getattr(self.bus, "channel", None)

    @property
    def state(self) -> BusState:
        """The wrapped bus's state (python-can's default ACTIVE); ERROR while there is no bus."""
        return getattr(self.bus, "state", BusState.ACTIVE) if self.bus is not None else BusState.ERROR

    @state.setter
    def state(self, new_state: BusState) -> None:
        if self.bus is None:
            raise can.CanOperationError(f"bus down: cannot set its state to {new_state.name}")
        self.bus.state = new_state

    @property
    def protocol(self) -> CanProtocol:
        bus = self.bus
        return bus.protocol if isinstance(bus, can.BusABC) else self._can_protocol

    def fileno(self) -> int:
        fileno = getattr(self.bus, "fileno", None)
        if fileno is None:
            raise NotImplementedError(f"{type(self).__name__}: the wrapped bus has no file descriptor")
        return fileno()

    def flush_tx_buffer(self) -> None:
        if self.bus is None:
            raise can.CanOperationError("bus down")
        self.bus.flush_tx_buffer()

    # -- filters ---------------------------------------------------------------------------
    def _apply_filters(self, filters) -> None:
        self._exact = _exact_ids(filters)
        bus = self.bus
        if not filters_in_driver(bus):
            self._filters_below = False        # python-can's software filter in recv
            return
        if filters is not None or self._filters_below:   # never clear filters the bus's owner set
            bus.set_filters(filters)
        self._filters_below = filters is not None

    # -- bus API ---------------------------------------------------------------------------
    def recv(self, timeout: float | None = None) -> can.Message | None:
        try:
            return super().recv(timeout)
        except _NoFrame:
            return None

    def _recv_wrapped(self, timeout: float | None) -> can.Message:
        """The wrapped bus's next frame; no frame ends this wrapper's ``recv`` with None."""
        msg = self.bus.recv(timeout)
        if msg is None:
            raise _NoFrame
        return msg

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        """The next frame the filters pass. Filtered here (not in python-can's ``recv``, whose ``recv(0)`` gives
        up at the first frame it filters out): frames that do not pass are skipped for as long as more are
        waiting (``recv(0)`` drains past them), at most ``SKIP_MAX`` per call; error frames always pass."""
        if self._filters_below or self._filters is None:
            return self._recv_wrapped(timeout), True
        deadline = None if timeout is None else time.monotonic() + timeout
        remaining, exact = timeout, self.__dict__.get("_exact")
        for _ in range(SKIP_MAX):
            msg = self._recv_wrapped(remaining)
            if msg.is_error_frame or ((msg.arbitration_id, msg.is_extended_id) in exact if exact is not None
                                      else self._matches_filters(msg)):
                return msg, True
            if deadline is not None:
                remaining = max(0.0, deadline - time.monotonic())
        raise _NoFrame

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.bus.send(msg, timeout)

    def shutdown(self) -> None:
        """Shut the wrapped bus down (once: later calls do nothing)."""
        if self._is_shutdown:
            return
        super().shutdown()                     # python-can: periodic tasks stop
        if self.bus is not None:
            self.bus.shutdown()


class BusStats(NamedTuple):
    failures: int = 0                 # send/recv/reopen failures since start
    reopens: int = 0
    last_error: str | None = None


def bus_stats(bus) -> BusStats:
    """Failures, reopens and the last error of any bus a node gets: a ResilientBus's own, a wrapper's
    (e.g. ``FaultyBus``) those of the bus it wraps; zeros for a plain python-can bus or None."""
    while isinstance(bus, BusWrapper) and not isinstance(bus, ResilientBus):
        bus = bus.bus
    if isinstance(bus, ResilientBus):
        return BusStats(bus.failures, bus.reopens, bus.last_error)
    return _NO_STATS


_NO_STATS = BusStats()


class ResilientBus(BusWrapper):
    """A python-can bus over whatever ``opener()`` opens, reopened by itself after interface failures.

    ``bus`` is the open bus (None while down); ``failures``, ``reopens``, ``last_error``, ``down_since``
    say how it went. Filters given to ``set_filters`` are applied to every bus it (re)opens. ``fileno``
    is not offered: the descriptor changes with every reopen (a python-can Notifier reads in a thread)."""

    def __init__(self, opener: Callable[[], can.BusABC], *, reopen_after: int = 3, retry_s: float = 0.05,
                 max_retry_s: float = 1.0, on_open: Callable[[can.BusABC], object] | None = None,
                 can_filters=None):
        self._opener = opener
        self._on_open = on_open
        self.reopen_after = reopen_after
        self._retry0, self._retry_max = retry_s, max_retry_s
        self._retry = retry_s
        self._next_try = 0.0
        self._in_a_row = 0
        self.failures = 0          # send/recv/reopen failures since start
        self.reopens = 0
        self.last_error: str | None = None
        self.down_since: float | None = None
        self._channel = None
        bus = opener()             # the first open fails loudly: the user must see it
        self._adopt(bus)
        super().__init__(bus, can_filters=can_filters)

    def _adopt(self, bus: can.BusABC) -> None:
        """A newly opened bus: the on_open hook, then this bus's filters (``_filters`` unset during __init__)."""
        self.bus = bus
        self._channel = getattr(bus, "channel", None)
        if isinstance(bus, can.BusABC):
            self._can_protocol = bus.protocol
        if self._on_open:
            self._on_open(bus)
        self._filters_below = False
        filters = self.__dict__.get("_filters")
        if filters is not None:
            self._apply_filters(filters)

    # -- state ---------------------------------------------------------------------------
    @property
    def channel(self):
        """The open bus's channel; while down, the last one's."""
        return self._channel

    def fileno(self) -> int:
        raise NotImplementedError("ResilientBus: the file descriptor changes with every reopen")

    def _failed(self, exc: BaseException, what: str) -> None:
        self.failures += 1
        self._in_a_row += 1
        self.last_error = f"{what}: {exc}"
        if self.down_since is None:
            self.down_since = time.monotonic()
            log.warning("CAN %s failed: %s", what, exc)
        if self.bus is not None and (what == "receive" or self._in_a_row >= self.reopen_after
                                     or _errno_of(exc) in _FATAL_ERRNOS):
            try:
                self.bus.shutdown()
            except Exception as shut_exc:  # noqa: BLE001 - a broken interface may fail to close too
                log.debug("shutdown after failure: %s", shut_exc)
            self.bus = None
            self._next_try = time.monotonic() + self._retry

    def _ok(self) -> None:
        if self.down_since is not None:
            log.warning("CAN bus back after %.2f s", time.monotonic() - self.down_since)
        self._in_a_row = 0
        self.down_since = None
        self._retry = self._retry0

    def _ensure_open(self) -> bool:
        if self._is_shutdown:
            raise can.CanOperationError("ResilientBus is shut down (it is not reopened)")
        if self.bus is not None:
            return True
        now = time.monotonic()
        if now < self._next_try:
            return False
        try:
            bus = self._opener()
        except Exception as exc:  # noqa: BLE001 - any interface error: try again later
            self.failures += 1
            self.last_error = f"reopen: {exc}"
            self._retry = min(2.0 * self._retry, self._retry_max)
            self._next_try = now + self._retry
            return False
        self.reopens += 1
        self._adopt(bus)
        log.warning("CAN bus reopened (%d failures so far)", self.failures)
        return True

    # -- bus API -------------------------------------------------------------------------
    def recv(self, timeout: float | None = None) -> can.Message | None:
        """python-can's recv (software filters included) while the bus is up. While it is down: None, after
        waiting until the next reopen attempt, at most ``timeout`` (None: 0.05 s); after a receive failure:
        None at once."""
        if not self._ensure_open():
            wait = max(0.0, min(timeout if timeout is not None else 0.05, self._next_try - time.monotonic()))
            if wait:
                time.sleep(wait)
            return None
        return super().recv(timeout)

    def _recv_wrapped(self, timeout: float | None) -> can.Message:
        if self.bus is None:                 # a send failure (another thread) closed it
            raise _NoFrame
        try:
            msg = super()._recv_wrapped(timeout)
        except (can.CanError, OSError) as exc:
            self._failed(exc, "receive")
            raise _NoFrame from exc
        self._ok()
        return msg

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if not self._ensure_open():
            raise can.CanOperationError(f"bus down ({self.last_error})")
        try:
            self.bus.send(msg, timeout)
        except (can.CanError, OSError) as exc:
            self._failed(exc, "send")
            raise can.CanOperationError(str(exc)) from exc
        self._ok()

    def shutdown(self) -> None:
        """Shut the open bus down, once; a shut-down ResilientBus is not reopened (send/recv raise)."""
        super().shutdown()
        self.bus = None


__all__ = ["ResilientBus", "BusWrapper", "BusStats", "bus_stats", "filters_in_driver"]
