"""Per-tick traces: named float columns, appended once per tick, streamed to an Arrow IPC stream file.

Values are floats (bools and ints are stored as floats too). A column that appears later or is
missing in some rows is NaN there; the column set is whatever the rows carry (nothing here names a
column). In memory (``Trace()``) the columns are ``array('d')``, 8 bytes per value. Streamed
(``Trace(path)`` or ``stream_to(path)``) only the rows since the last flush are held: a record batch
goes to the file every ``TraceStreaming.flush_rows`` rows or ``flush_s`` of wall time, whichever
comes first, so memory is bounded however long the run and a killed process leaves every flushed
row readable (``load_trace`` reads up to the last complete batch, also while the file is written).
The loop only builds each batch; a background thread writes, flushes and fsyncs it (power loss), so
a slow disk never holds up a tick.

The file is an Arrow IPC *stream* (``.arrows``): one schema message, then one record batch per flush,
no footer; pyarrow (``pyarrow.ipc.open_stream``), polars (``read_ipc_stream``), pandas via pyarrow and
DuckDB read it. When a row brings a column the file's schema lacks, the stream ends and the rows go on
in ``<stem>.1.arrows`` (schema: the old columns + the new ones), then ``<stem>.2.arrows``...;
``load_trace`` joins the parts. Traces are what the determinism tests compare bit for bit (the arrays;
the file's batch boundaries depend on wall time).
"""
from __future__ import annotations

import os
import time
import zipfile
from array import array
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pyarrow as pa
import pyarrow.ipc as ipc

NAN = float("nan")
SUFFIX = ".arrows"                      # Arrow IPC stream format (the registered extension)


@dataclass(frozen=True)
class TraceStreaming:
    """When a streamed trace writes: every ``flush_rows`` rows or ``flush_s`` [s] of wall time since
    the last flush, whichever first; ``fsync``: also sync each flush to the disk (background thread)."""
    flush_rows: int = 100
    flush_s: float = 0.5
    fsync: bool = True


def _warm_ipc() -> None:
    """One record batch through pyarrow's IPC stream writer, in memory: its first use initialises pyarrow's
    IPC code under the GIL (3 ms here), which on the writer thread at the first flush can delay the real-time
    loop's wake-up (docs/long-runs.md); done here, before the loop."""
    schema = pa.schema([("x", pa.float64())])
    with ipc.new_stream(pa.BufferOutputStream(), schema) as w:
        w.write_batch(pa.RecordBatch.from_arrays([pa.array(np.zeros(2))], schema=schema))


class _StreamFile:
    """One part: an IPC stream writer on a file, its schema fixed when it opens. The batches are built
    by the caller; opening, writing, flushing, fsync and closing run in order on ``io``, a one-thread
    executor, so the loop never waits for the disk (a write to a page under writeback can block)."""

    def __init__(self, path: Path, names: list[str], fsync: bool, io: ThreadPoolExecutor):
        self.path, self.names, self.name_set = path, list(names), frozenset(names)
        self.schema = pa.schema([(n, pa.float64()) for n in self.names])
        self._fsync, self._io = fsync, io
        self._file = self._writer = None
        io.submit(self._open)

    def _open(self) -> None:
        self._file = pa.OSFile(str(self.path), "wb")
        self._writer = ipc.new_stream(self._file, self.schema)

    def write(self, cols: dict[str, array], n: int) -> None:
        """Queue rows ``n`` of ``cols`` (copied now: the caller reuses its buffers)."""
        arrays = [pa.array(np.array(cols[name], dtype=float)) if name in cols and len(cols[name])
                  else pa.nulls(n, pa.float64()).fill_null(NAN) for name in self.names]
        self._io.submit(self._write, pa.RecordBatch.from_arrays(arrays, schema=self.schema))

    def _write(self, batch: pa.RecordBatch) -> None:
        self._writer.write_batch(batch)
        self._file.flush()
        if self._fsync:
            os.fsync(self._file.fileno())

    def close(self) -> None:
        self._io.submit(self._close)

    def _close(self) -> None:
        self._writer.close()
        self._file.close()


class Trace:
    """Rows of floats by name; in memory, or streamed to ``path`` (see the module doc).

    ``on_flush()``: called in the loop after each flush is queued (its file work: ``submit``); ``clock``:
    the wall clock of the flush period [s] (injected in tests)."""

    def __init__(self, path: str | Path | None = None, streaming: TraceStreaming = TraceStreaming(),
                 on_flush: Callable[[], None] | None = None, clock: Callable[[], float] = time.monotonic):
        self._cols: dict[str, array] = {}
        self._n = 0                      # rows in memory
        self._flushed = 0                # rows in the file(s)
        self._part: _StreamFile | None = None      # the part being written
        self._n_parts = 0
        self._closed = False
        self._io: ThreadPoolExecutor | None = None   # the file's writes, off the loop
        self.path: Path | None = None
        self.streaming, self.on_flush, self._clock = streaming, on_flush, clock
        self._last_flush = clock()
        if path is not None:
            self.stream_to(path)

    def stream_to(self, path: str | Path, on_flush: Callable[[], None] | None = None) -> Path:
        """From now on, stream to ``path`` (suffix ``.arrows`` added if missing); rows so far go first."""
        p = trace_path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        for old in trace_parts(p):          # a previous run in the same folder
            old.unlink()
        self.path = p
        if self._io is None:
            _warm_ipc()
            self._io = ThreadPoolExecutor(1, thread_name_prefix="trace-io")
        if on_flush is not None:
            self.on_flush = on_flush
        self._last_flush = self._clock()
        return p

    def append(self, row: dict) -> None:
        n = self._n
        cols = self._cols
        for name, value in row.items():
            col = cols.get(name)
            if col is None:
                col = cols[name] = array("d", [NAN]) * n
            col.append(float(value))
        if len(row) != len(cols):          # a column this row does not have
            for col in cols.values():
                if len(col) == n:
                    col.append(NAN)
        self._n = n + 1
        if self.path is not None and (self._n >= self.streaming.flush_rows
                                      or self._clock() - self._last_flush >= self.streaming.flush_s):
            self.flush()

    def flush(self) -> None:
        """Write the rows held to the file (a streamed trace; no-op in memory or with no rows; rows after
        ``close`` stay in memory)."""
        self._last_flush = self._clock()
        if self.path is None or not self._n or self._closed:
            return
        part = self._part
        if part is None or not part.name_set.issuperset(self._cols):
            names = list(part.names) if part is not None else []
            names += [name for name in self._cols if name not in names]
            if part is not None:
                part.close()
            part = self._part = _StreamFile(part_path(self.path, self._n_parts), names, self.streaming.fsync,
                                            self._io)
            self._n_parts += 1
        part.write(self._cols, self._n)
        self._flushed += self._n
        for col in self._cols.values():
            del col[:]
        self._n = 0
        if self.on_flush is not None:
            self.on_flush()

    def close(self) -> Path | None:
        """Flush and end the stream (the file stays readable either way); returns its path."""
        if self._closed:
            return self.path
        self.flush()
        if self.path is not None and not self._n_parts:        # no rows at all: a valid empty stream
            self._part, self._n_parts = _StreamFile(self.path, list(self._cols), False, self._io), 1
        if self._part is not None:
            self._part.close()
        if self._io is not None:
            self._io.shutdown(wait=True)                       # every write done
            self._io = None
        self._part, self._closed = None, self.path is not None
        return self.path

    def submit(self, fn: Callable, *args) -> None:
        """Run ``fn(*args)`` after every write queued so far (on the writer thread; at once if none), e.g.
        the summary that counts the rows just flushed."""
        if self._io is not None:
            self._io.submit(fn, *args)
        else:
            fn(*args)

    def wait_written(self) -> None:
        """Wait until every queued write reached the file."""
        if self._io is not None:
            self._io.submit(lambda: None).result()

    def __len__(self) -> int:
        return self._flushed + self._n

    @property
    def names(self) -> list[str]:
        names = list(self._part.names) if self._part is not None else []
        return names + [name for name in self._cols if name not in names]

    def column(self, name: str) -> np.ndarray:
        """One column over every row (flushed rows first; NaN where a row lacks it)."""
        return self.arrays()[name]

    def arrays(self) -> dict[str, np.ndarray]:
        """Every column over every row, flushed ones read back from the file."""
        self.wait_written()
        head = load_trace(self.path) if self.path is not None and self._flushed else {}
        n_head = self._flushed
        out = {}
        for name in self.names:
            old = head.get(name, np.full(n_head, NAN))
            col = self._cols.get(name)
            new = np.frombuffer(col, dtype=float).copy() if col is not None and len(col) else np.full(self._n, NAN)
            out[name] = np.concatenate((old, new)) if n_head else new
        return out

    def save(self, path: str | Path) -> Path:
        """The trace at ``path``: a streamed trace is closed (its own path returned); one in memory is
        written as ``.npz`` (``np.load`` reads it) when the suffix says so, else as an ``.arrows`` stream."""
        if self.path is not None:
            return self.close()
        p = Path(path)
        if p.suffix == ".npz":
            with zipfile.ZipFile(p, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
                for name in self._cols:
                    with zf.open(f"{name}.npy", "w", force_zip64=True) as fh:
                        np.lib.format.write_array(fh, self.column(name), allow_pickle=False)
            return p
        p = trace_path(p)
        with ThreadPoolExecutor(1) as io:
            part = _StreamFile(p, list(self._cols), False, io)
            if self._n:
                part.write(self._cols, self._n)
            part.close()
        return p


def trace_path(path: str | Path) -> Path:
    """``path`` with the stream suffix (``x`` and ``x.npz`` -> ``x.arrows``)."""
    p = Path(path)
    return p if p.suffix == SUFFIX else p.with_suffix(SUFFIX) if p.suffix == ".npz" else p.with_name(p.name + SUFFIX)


def part_path(path: Path, i: int) -> Path:
    """Part ``i`` of the streamed trace ``path`` (0: ``path`` itself, then ``<stem>.<i>.arrows``)."""
    return path if i == 0 else path.with_name(f"{path.stem}.{i}{SUFFIX}")


def trace_parts(path: Path) -> list[Path]:
    """The part files of the streamed trace ``path`` that exist, in order."""
    parts = []
    while (p := part_path(path, len(parts))).exists():
        parts.append(p)
    return parts


def find_trace(path: str | Path) -> Path:
    """The trace file ``path`` names: itself if it exists, else the same name as ``.arrows`` or ``.npz``
    (a run folder's ``runtime_trace.npz`` of older runs, ``runtime_trace.arrows`` now)."""
    p = Path(path)
    if p.exists():
        return p
    for cand in (trace_path(p), p.with_suffix(".npz")):
        if cand.exists():
            return cand
    raise FileNotFoundError(f"{p}: no such trace (nor {trace_path(p).name})")


def read_stream(path: Path) -> tuple[list[str], list[pa.RecordBatch]]:
    """(column names, complete record batches) of one IPC stream file, also one still being written or
    cut short by a kill (the batches up to the last complete one)."""
    batches: list[pa.RecordBatch] = []
    with pa.memory_map(str(path)) as f:
        try:
            reader = ipc.open_stream(f)
        except (pa.ArrowInvalid, OSError):            # killed before its schema was out
            return [], []
        try:
            for batch in reader:
                batches.append(batch)
        except (pa.ArrowInvalid, OSError):            # a batch half written
            pass
        return list(reader.schema.names), batches


def load_trace(path: str | Path) -> dict[str, np.ndarray]:
    """{column: float64 array} of a trace file: a streamed ``.arrows`` trace (all its parts; NaN where a
    part lacks a column) or an ``.npz``. Reads what was flushed of a trace still being written."""
    p = find_trace(path)
    if p.suffix == ".npz":
        with np.load(p) as f:
            return {k: f[k] for k in f.files}
    names: list[str] = []
    pieces: list[tuple[int, dict]] = []
    for part in trace_parts(p):
        cols, batches = read_stream(part)
        names += [c for c in cols if c not in names]
        rows = sum(b.num_rows for b in batches)
        pieces.append((rows, {c: np.concatenate([b.column(c).to_numpy() for b in batches]) if batches
                              else np.empty(0) for c in cols}))
    return {c: np.concatenate([d.get(c, np.full(rows, NAN)) for rows, d in pieces]) if pieces else np.empty(0)
            for c in names}
