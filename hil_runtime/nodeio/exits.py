"""How a run ends: SIGINT and SIGTERM end the run loop (not the program), the run files are still
written, and the exit code says why (0 done, 1 fatal error, 130 SIGINT, 143 SIGTERM)."""
from __future__ import annotations

import contextlib
import signal
import threading
from dataclasses import dataclass

EXIT_CODES = {"completed": 0, "error": 1, "interrupted": 130, "terminated": 143}


class Terminated(Exception):
    """SIGTERM arrived (raised in the main thread by ``handle_signals``)."""


@dataclass
class RunEnd:
    """Why a run loop ended: ``completed``, ``interrupted``, ``terminated`` or ``error`` (+ text)."""
    reason: str = "completed"
    detail: str = ""

    def __str__(self) -> str:
        return self.reason + (f": {self.detail}" if self.detail else "")


def exit_code(end: RunEnd) -> int:
    return EXIT_CODES.get(end.reason, 1)


@contextlib.contextmanager
def handle_signals():
    """Inside: SIGTERM raises ``Terminated`` and SIGINT ``KeyboardInterrupt`` in the main thread, also
    when the process inherited SIGINT ignored (a background job of a shell); outside the main thread: no-op."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def _raise(signum, frame):
        raise Terminated("SIGTERM")

    old_term = signal.signal(signal.SIGTERM, _raise)
    old_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old_term)
        signal.signal(signal.SIGINT, old_int)


@contextlib.contextmanager
def run_loop(end: RunEnd):
    """Turns the ways a run loop can stop into ``end`` instead of an exception."""
    import logging
    try:
        with handle_signals():
            yield end
    except KeyboardInterrupt:
        end.reason, end.detail = "interrupted", "SIGINT"
    except Terminated:
        end.reason, end.detail = "terminated", "SIGTERM"
    except Exception as exc:  # noqa: BLE001 - a fatal error still writes the run files
        log = logging.getLogger("hil_runtime")
        log.error("run loop ended by %s: %s", type(exc).__name__, exc, exc_info=log.isEnabledFor(logging.DEBUG))
        end.reason, end.detail = "error", str(exc) if isinstance(exc, TimeoutError) else f"{type(exc).__name__}: {exc}"
