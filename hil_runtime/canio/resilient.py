"""A python-can bus that survives its interface: errors are counted, the bus is reopened with back-off.

python-can raises ``CanOperationError`` (``Network is down`` when ``ip link set can0 down``,
``No buffer space available`` when the TX queue is full, ``No such device`` when a USB adapter
is unplugged). A node must not die of that: ``ResilientBus`` wraps the bus a node uses, counts
every failure, and after ``reopen_after`` send failures in a row (at once for a receive failure or
a vanished or downed interface) shuts the bus down and reopens it through the same opener, with exponential back-off.
While it is down ``recv`` returns None (after waiting out its timeout) and ``send`` raises
``can.CanOperationError``; the node reports the bus_error fault and keeps ticking. Bus error frames
are not failures here: they arrive as messages and the receive monitor counts them.
"""
from __future__ import annotations

import errno
import logging
import time
from typing import Callable

import can

log = logging.getLogger("hil_runtime.canio")

_FATAL_ERRNOS = {errno.ENETDOWN, errno.ENODEV, errno.ENXIO, errno.EBADF, errno.ENETUNREACH}


def _errno_of(exc: BaseException) -> int | None:
    for e in (exc, exc.__cause__, exc.__context__):
        code = getattr(e, "errno", None) or getattr(e, "error_code", None)
        if isinstance(code, int):
            return code
    return None


class ResilientBus:
    """Duck-types the parts of ``can.BusABC`` the nodes use: ``send``, ``recv``, ``shutdown``."""

    def __init__(self, opener: Callable[[], can.BusABC], *, reopen_after: int = 3, retry_s: float = 0.05,
                 max_retry_s: float = 1.0, on_open: Callable[[can.BusABC], object] | None = None):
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
        self.bus: can.BusABC | None = opener()      # the first open fails loudly: the user must see it
        if on_open:
            on_open(self.bus)

    # -- state ---------------------------------------------------------------------------
    @property
    def channel_info(self) -> str:
        return getattr(self.bus, "channel_info", "") if self.bus is not None else "down"

    def __getattr__(self, name):            # socket, channel, ... of the current bus
        bus = self.__dict__.get("bus")
        if bus is None:
            raise AttributeError(name)
        return getattr(bus, name)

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
        self.bus = bus
        self.reopens += 1
        if self._on_open:
            self._on_open(bus)
        log.warning("CAN bus reopened (%d failures so far)", self.failures)
        return True

    # -- bus API -------------------------------------------------------------------------
    def recv(self, timeout: float | None = None) -> can.Message | None:
        if not self._ensure_open():
            wait = max(0.0, min(timeout if timeout is not None else 0.05, self._next_try - time.monotonic()))
            if wait:
                time.sleep(wait)
            return None
        try:
            msg = self.bus.recv(timeout)
        except (can.CanError, OSError) as exc:
            self._failed(exc, "receive")
            return None
        if msg is not None:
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
        if self.bus is not None:
            self.bus.shutdown()
            self.bus = None
