"""Bus log of a run through python-can's writers, flushed as the run goes.

The default format is candump's ``.log`` (python-can ``CanutilsLogWriter``): both
``python -m can.player`` and ``cantools decode`` read it, and a crash leaves every flushed line
readable. Any other python-can format (``.asc``, ``.blf``, ``.trc``, ``.csv``) is picked by the
file suffix. In lockstep runs the frames are stamped with simulated time, so two runs give
identical logs.
"""
from __future__ import annotations

from pathlib import Path

import can


class BusLog:
    def __init__(self, path: str | Path, channel: str = "can0"):
        self.path = Path(path)
        self.channel = channel
        self._writer = can.Logger(str(self.path))
        self.frames = 0
        self._closed = False

    def write(self, msg: can.Message, t_s: float, rx: bool) -> None:
        m = can.Message(timestamp=t_s, arbitration_id=msg.arbitration_id, is_extended_id=msg.is_extended_id,
                        is_error_frame=msg.is_error_frame, is_remote_frame=msg.is_remote_frame,
                        dlc=msg.dlc, data=bytes(msg.data), is_rx=rx, channel=self.channel)
        self._writer.on_message_received(m)
        self.frames += 1

    def flush(self) -> None:
        f = getattr(self._writer, "file", None)
        if f is not None and not f.closed:
            f.flush()

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._writer.stop()
