"""XCP on CAN: the slave's commands answered on a thread of their own, DAQ sent at the event.

The server owns a python-can bus of its own on the runtime's channel (a second socket on the same
interface), so commands are answered while the tick runs, between ticks and while a lockstep run
waits: the tick itself only pays for its DAQ packets (``event``) and the staged values it applies.
The DAQ thread keeps the bus load of the DTOs per second of ticks (``dto_bus_load_peak``: the
largest over any ``LOAD_WINDOW_S`` of ticks). It also holds the DTOs to the budget in wall-clock
time (a token bucket of ``dto_budget_frames_per_s``, ``LOAD_WINDOW_S`` deep): in real time the
ALLOC_ODT bound already keeps them within it; a lockstep run faster than real time would otherwise
send ticks/s x ODTs frames/s, so occurrences beyond the bucket are dropped whole and counted
(``dto_overruns``), as are occurrences still waiting after ``MAX_PENDING_S`` of ticks.
"""
from __future__ import annotations

import collections
import logging
import queue
import threading
import time

import can

from ..canio.protocol import BITRATE_BPS, frame_bits_worst_case
from . import XcpConfig
from .slave import XcpSlave

log = logging.getLogger("hil_runtime.xcp")
LOAD_WINDOW_S = 1.0          # the peak DTO bus load is the largest over any window this long of ticks [s]
MAX_PENDING_S = 10.0         # occurrences waiting for the DAQ thread beyond this much tick time are dropped [s]


class XcpServer:
    """``tick_s``: the period of event 0 [s] (the load window counts ticks); ``clock``: the wall
    clock of the DTO token bucket [s] (injectable)."""

    def __init__(self, slave: XcpSlave, bus: can.BusABC, cfg: XcpConfig, tick_s: float = 0.01,
                 clock=time.monotonic):
        self.slave, self.bus, self.cfg, self.tick_s, self.clock = slave, bus, cfg, tick_s, clock
        self.commands = 0
        self.dto_frames = 0
        self.dto_bits = 0                 # worst-case stuffed bits of the DTO frames sent
        self.dto_overruns = 0             # event occurrences dropped: the DAQ thread was behind
        self.dto_cpu_s = 0.0              # the DAQ thread's CPU time building and sending DTOs [s]
        self.send_errors = 0
        self._window = collections.deque()        # (tick, bits) of the last LOAD_WINDOW_S of ticks
        self._window_bits = 0
        self._peak_bits = 0                       # most DTO bits in one window
        self._ticks = 0                           # event 0 occurrences (ticks) seen
        self._max_pending = max(1, round(MAX_PENDING_S / tick_s))
        self._bucket_depth = cfg.dto_budget_frames_per_s * LOAD_WINDOW_S   # DTO frames
        self._tokens, self._refilled = self._bucket_depth, None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="hil-xcp", daemon=True)
        self._dto = queue.SimpleQueue()          # (event, image snapshot) per occurrence, for the DAQ thread
        self._daq_thread = threading.Thread(target=self._send_daq, name="hil-xcp-daq", daemon=True)

    def start(self) -> "XcpServer":
        """Serve from now on. Commands already waiting (a master's CONNECT retries while the runtime was
        still being built) are dropped: answered late, they would pair with the master's later requests."""
        while True:
            try:
                if self.bus.recv(0.0) is None:
                    break
            except (can.CanError, OSError):
                break
        self._thread.start()
        self._daq_thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        self._dto.put(None)
        for t in (self._thread, self._daq_thread):
            if t.is_alive():
                t.join(2.0)

    def _send(self, data: bytes) -> None:
        try:
            self.bus.send(can.Message(arbitration_id=self.cfg.response_id, is_extended_id=False, data=data))
        except (can.CanError, OSError) as exc:
            self.send_errors += 1
            log.warning("XCP: send failed: %s", exc)

    def _serve(self) -> None:
        req = self.cfg.request_id
        failing = False
        while not self._stop.is_set():
            try:
                msg = self.bus.recv(0.05)
            except (can.CanError, OSError) as exc:
                if not failing:               # once per outage, not every retry
                    log.warning("XCP: receive failed: %s (retrying)", exc)
                failing = True
                self._stop.wait(0.1)
                continue
            failing = False
            if msg is None or msg.arbitration_id != req or msg.is_error_frame or msg.is_extended_id:
                continue
            self.commands += 1
            resp = self.slave.request(bytes(msg.data))
            if resp is not None:
                self._send(resp)

    def event(self, channel: int = 0) -> bool:
        """Event ``channel`` occurred: sampled and handed to the DAQ thread at once (``sample_event`` +
        ``dispatch``). Returns whether a DAQ list sampled it and it was handed over."""
        return self.dispatch(self.sample_event(channel))

    def sample_event(self, channel: int = 0):
        """Event ``channel`` occurred: the image is sampled now (one snapshot), None when no DAQ list
        samples it. ``dispatch`` hands it to the DAQ thread, which builds and sends the DTOs in order;
        the tick pays for the snapshot only. The node dispatches at the end of its tick, so the DAQ
        thread sends while the control thread waits for the next tick (not against its tasks)."""
        tick = self._ticks
        self._ticks += 1
        mem = self.slave.sample(channel) if self.slave.connected else None
        return None if mem is None else (tick, channel, mem)

    def dispatch(self, item) -> bool:
        """Hand a ``sample_event`` to the DAQ thread; dropped and counted when it is too far behind."""
        if item is None:
            return False
        if self._dto.qsize() >= self._max_pending:
            self.dto_overruns += 1
            return False
        self._dto.put(item)
        return True

    def _send_daq(self) -> None:
        while (item := self._dto.get()) is not None:
            c0 = time.thread_time()
            tick, channel, mem = item
            packets = self.slave.daq_packets(channel, mem)
            if not self._take_tokens(len(packets)):
                self.dto_overruns += 1
                packets = []
            for p in packets:
                self._send(p)
            self.dto_cpu_s += time.thread_time() - c0
            bits = sum(frame_bits_worst_case(len(p), False) for p in packets)
            self.dto_frames += len(packets)
            self.dto_bits += bits
            self._count_load(tick, bits)

    def _take_tokens(self, n: int) -> bool:
        """Whether ``n`` DTO frames fit the wall-clock budget now (then they are taken from the bucket)."""
        if n == 0:
            return True
        now = self.clock()
        if self._refilled is not None:
            rate = self.cfg.dto_budget_frames_per_s
            self._tokens = min(self._bucket_depth, self._tokens + (now - self._refilled) * rate)
        self._refilled = now
        if n > self._tokens:
            return False
        self._tokens -= n
        return True

    def _count_load(self, tick: int, bits: int) -> None:
        w = self._window
        w.append((tick, bits))
        self._window_bits += bits
        span = max(1, round(LOAD_WINDOW_S / self.tick_s))
        while w and w[0][0] <= tick - span:
            self._window_bits -= w.popleft()[1]
        self._peak_bits = max(self._peak_bits, self._window_bits)

    def peak_bus_load(self) -> float:
        """The largest share of a BITRATE_BPS bus the DTOs took in any LOAD_WINDOW_S of ticks (worst-case
        stuffing); a run shorter than the window counts as one window."""
        return self._peak_bits / (max(1, round(LOAD_WINDOW_S / self.tick_s)) * self.tick_s) / BITRATE_BPS


__all__ = ["XcpServer"]
