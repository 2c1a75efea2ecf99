"""A run's summary JSON written while the run goes: atomically replaced (temporary file + ``os.replace``)
at most every ``period_s`` of wall time, so a killed process leaves the last complete one
(``exit_reason: "running"``: the process never reached its exit) and a reader never sees half a file.
Written on one line while the run goes (no reference cycles: see ``write_json_atomic``), indented at
the exit."""
from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import Callable

RUNNING = "running"                 # exit_reason of a summary written while the run went on


def write_json_atomic(path: str | Path, data: dict, default: Callable = None, indent: int | None = 2) -> Path:
    """``data`` as JSON at ``path``, replacing the old file in one step; ``default``: json's fallback for
    other types (None: a float if it converts, else its text). ``indent=None``: one line, by json's C
    encoder (the indenting one is pure Python and leaves reference cycles: not in a loop without gc)."""
    return write_text_atomic(path, json.dumps(data, indent=indent, default=default or _jsonable))


def write_text_atomic(path: str | Path, text: str) -> Path:
    """``text`` at ``path``, replacing the old file in one step (temporary file + ``os.replace``)."""
    p = Path(path)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, p)
    return p


class LiveSummary:
    """``write()`` (e.g. a trace's ``on_flush``) puts ``build()`` at ``path`` if ``period_s`` [s] passed
    since the last write. The summary is built and encoded by the caller; the file is written by
    ``io(fn, *args)`` (a trace's ``submit``: after its rows, off the loop; default: at once). ``clock``:
    the wall clock [s] (injected in tests)."""

    def __init__(self, path: str | Path, build: Callable[[], dict], period_s: float = 0.5,
                 clock: Callable[[], float] = time.monotonic, default: Callable = None, io: Callable = None):
        self.path, self.build, self.period_s, self._clock = Path(path), build, float(period_s), clock
        self.default, self.io = default, io or (lambda fn, *args: fn(*args))
        self._last = -float("inf")
        self.writes = 0

    def write(self) -> None:
        now = self._clock()
        if now - self._last < self.period_s:
            return
        self._last = now
        summary = self.build()
        summary["exit_reason"] = RUNNING
        summary["exit_code"] = None
        summary["written_unix_s"] = time.time()      # when (a reader tells how fresh it is)
        self.io(write_text_atomic, self.path, json.dumps(summary, default=self.default or _jsonable))
        self.writes += 1


def _jsonable(x):
    try:
        return float(x)
    except (TypeError, ValueError):
        return str(x)


__all__ = ["LiveSummary", "RUNNING", "write_json_atomic", "write_text_atomic"]
