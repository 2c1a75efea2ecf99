"""How a run ends: SIGINT and SIGTERM end the run loop (not the program) at the loop's next check,
the run files are still written, and the exit code says why (0 done, 1 fatal error, 130 SIGINT,
143 SIGTERM)."""
from __future__ import annotations

import contextlib
import logging
import signal
import threading
from dataclasses import dataclass, field
from typing import Callable

EXIT_CODES = {"completed": 0, "error": 1, "interrupted": 130, "terminated": 143}


class Terminated(BaseException):
    """SIGTERM arrived (raised in the main thread by ``handle_signals``). A BaseException, like
    KeyboardInterrupt: the guarded ``except Exception`` of a task or a bus retry must not swallow it."""


@dataclass
class RunEnd:
    """Why a run loop ended: ``completed``, ``interrupted``, ``terminated`` or ``error`` (+ text).

    While a loop runs, a signal only sets ``requested`` (and calls ``on_stop``, e.g. a real-time
    scheduler's stop): the loop calls ``check()`` once per iteration and stops there, at a point of
    its own, never inside a library call holding a lock."""
    reason: str = "completed"
    detail: str = ""
    requested: str = ""                       # "interrupted" | "terminated" once a signal came
    on_stop: Callable[[], None] | None = field(default=None, repr=False, compare=False)

    def __str__(self) -> str:
        return self.reason + (f": {self.detail}" if self.detail else "")

    def check(self) -> None:
        """Raise KeyboardInterrupt (SIGINT) or Terminated (SIGTERM) if a signal asked the loop to stop."""
        if self.requested == "interrupted":
            raise KeyboardInterrupt
        if self.requested == "terminated":
            raise Terminated("SIGTERM")


def exit_code(end: RunEnd) -> int:
    return EXIT_CODES.get(end.reason, 1)


@contextlib.contextmanager
def handle_signals(end: RunEnd):
    """Inside: SIGINT and SIGTERM set ``end.requested`` (a second one of the same kind raises at once),
    also when the process inherited SIGINT ignored (a background job of a shell); outside the main
    thread: no-op."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def on_signal(signum, frame):
        kind = "interrupted" if signum == signal.SIGINT else "terminated"
        if end.requested == kind:             # asked twice: the loop does not answer, stop now
            end.check()
        end.requested = kind
        if end.on_stop is not None:
            end.on_stop()

    old_term = signal.signal(signal.SIGTERM, on_signal)
    old_int = signal.signal(signal.SIGINT, on_signal)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old_term)
        signal.signal(signal.SIGINT, old_int)


@contextlib.contextmanager
def run_loop(end: RunEnd):
    """Turns the ways a run loop can stop into ``end`` instead of an exception."""
    try:
        with handle_signals(end):
            yield end
            end.check()                       # a stop asked for during the last iteration
    except KeyboardInterrupt:
        end.reason, end.detail = "interrupted", "SIGINT"
    except Terminated:
        end.reason, end.detail = "terminated", "SIGTERM"
    except Exception as exc:  # noqa: BLE001 - a fatal error still writes the run files
        log = logging.getLogger("hil_runtime")
        log.error("run loop ended by %s: %s", type(exc).__name__, exc, exc_info=log.isEnabledFor(logging.DEBUG))
        end.reason, end.detail = "error", str(exc) if isinstance(exc, TimeoutError) else f"{type(exc).__name__}: {exc}"
