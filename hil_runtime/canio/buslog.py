"""Bus log of a run through python-can's writers; the file suffix picks the format.

What a crash leaves (the run calls ``flush()`` once per status tick and ``close()`` in ``finally``,
so an exception or Ctrl-C still closes the log; "crash" here means the process is killed):

- ``.log`` (default, candump: ``python -m can.player`` and ``cantools decode`` read it), ``.asc``,
  ``.trc``, ``.csv``, ``.txt``: text, every flushed line is readable after a crash;
  ``.log.gz`` etc.: the same through gzip (the flushed prefix decompresses).
- ``.blf``: frames go into 128 kB compressed containers; a crash loses the open container and the
  header's final sizes.
- ``.db``: sqlite, committed in batches by python-can's writer thread (appends to an existing file).
- ``.txt``: python-can's printer format, for people: nothing reads it back.
- ``.mf4`` (ASAM MDF 4.10, needs asammdf): asammdf collects the frames in a temporary file and
  the ``.mf4`` is written whole on ``close()``; a killed process leaves an empty ``.mf4``. The
  shipped DBC is attached, and the timestamps are the run's clock as in the text formats (header
  start time = Unix epoch), so ``can.LogReader`` gives the same timestamps as for ``.log``. The run's
  DBC is attached (``dbc=``; default the project's).

In lockstep runs the frames are stamped with simulated time, so two runs give identical text logs.
An unknown suffix is a one-line ``ValueError`` naming the file and the known suffixes.
"""
from __future__ import annotations

from datetime import datetime, timezone
from pathlib import Path

import can
from can.io.logger import MESSAGE_WRITERS

from .protocol import default_dbc_path


class _MF4Writer(can.MF4Writer):
    """python-can's MF4Writer with the run's clock as channel time (it stamps the header with
    the wall time and stores t - wall time, i.e. -1.7e9 s for simulated time)."""

    def __init__(self, file, **kwargs):
        super().__init__(file, **kwargs)
        if hasattr(self, "_mdf") and hasattr(self, "_start_time"):
            self._mdf.header.start_time = datetime.fromtimestamp(0, timezone.utc)
            self._start_time = self.last_timestamp = 0.0


_NO_GZIP = (".blf", ".db", ".mf4")      # binary containers that need seeking or their own file


def log_formats() -> list[str]:
    """The suffixes python-can can write (the text ones also with ``.gz``)."""
    return sorted(MESSAGE_WRITERS)


def _open_writer(path: Path, dbc: str | Path | None = None):
    suffixes = [s.lower() for s in path.suffixes]
    fmt = suffixes[-2] if len(suffixes) >= 2 and suffixes[-1] == ".gz" else (suffixes[-1] if suffixes else "")
    if fmt not in MESSAGE_WRITERS:
        raise ValueError(f"bus log {path}: unknown format {''.join(path.suffixes[-2:]) or '(no suffix)'!r}; "
                         f"use one of {' '.join(log_formats())} (text formats also with .gz)")
    if suffixes[-1] == ".gz" and fmt in _NO_GZIP:
        raise ValueError(f"bus log {path}: {fmt} cannot be gzipped; use {fmt} or a text format with .gz")
    try:
        if fmt == ".mf4":
            try:
                dbc = str(dbc or default_dbc_path())
            except FileNotFoundError:
                dbc = None
            return _MF4Writer(str(path), database=dbc)
        return can.Logger(str(path))
    except NotImplementedError as exc:           # python-can's message when asammdf is missing
        raise ValueError(f"bus log {path}: {fmt} needs the asammdf package (pip install asammdf)") from exc
    except ValueError as exc:                    # e.g. .blf.gz: python-can's own one-line reason
        raise ValueError(f"bus log {path}: {exc}") from None


class BusLog:
    """``log_rx=False``: only the frames the node sent (a replay: what it received is the input log)."""

    def __init__(self, path: str | Path, channel: str = "can0", log_rx: bool = True, dbc: str | Path | None = None):
        self.path = Path(path)
        self.channel = channel
        self.log_rx = log_rx
        self._writer = _open_writer(self.path, dbc)
        self.frames = 0
        self._closed = False

    def write(self, msg: can.Message, t_s: float, rx: bool) -> None:
        """Log ``msg`` stamped ``t_s`` [s] (a copy with its own data bytes: the writer may keep it)."""
        if rx and not self.log_rx:
            return
        m = can.Message(timestamp=t_s, arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
                        is_error_frame=msg.is_error_frame, is_remote_frame=msg.is_remote_frame,
                        dlc=msg.dlc, data=bytearray(msg.data), is_rx=rx, channel=self.channel,
                        is_fd=msg.is_fd, bitrate_switch=msg.bitrate_switch)   # CAN FD (the V2X patch) stays FD
        self._writer.on_message_received(m)
        self.frames += 1

    def flush(self) -> None:
        """Push written lines to the OS (text formats; a no-op for .mf4, see the module doc)."""
        f = getattr(self._writer, "file", None)
        if f is not None and not f.closed:
            f.flush()

    def close(self) -> None:
        """Finish the file (writes the whole .mf4, the .blf header); idempotent."""
        if not self._closed:
            self._closed = True
            self._writer.stop()
