"""XCP on CAN: the slave's commands answered on a thread of their own, DAQ sent at the event.

The server owns a python-can bus of its own on the runtime's channel (a second socket on the same
interface), so commands are answered while the tick runs, between ticks and while a lockstep run
waits: the tick itself only pays for its DAQ packets (``event``) and the staged values it applies.
"""
from __future__ import annotations

import logging
import queue
import threading

import can

from ..canio.protocol import frame_bits_worst_case
from . import XcpConfig
from .slave import XcpSlave

log = logging.getLogger("hil_runtime.xcp")


class XcpServer:
    def __init__(self, slave: XcpSlave, bus: can.BusABC, cfg: XcpConfig):
        self.slave, self.bus, self.cfg = slave, bus, cfg
        self.commands = 0
        self.dto_frames = 0
        self.dto_bits = 0                 # worst-case stuffed bits of the DTO frames sent
        self.send_errors = 0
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
        """Event ``channel`` occurred: the image is sampled now (one snapshot) and handed to the DAQ
        thread, which builds and sends the DTOs in order; the tick pays for the snapshot only.
        Returns whether a DAQ list sampled it."""
        mem = self.slave.sample(channel)
        if mem is not None:
            self._dto.put((channel, mem))
        return mem is not None

    def _send_daq(self) -> None:
        while (item := self._dto.get()) is not None:
            packets = self.slave.daq_packets(*item)
            for p in packets:
                self._send(p)
            self.dto_frames += len(packets)
            self.dto_bits += sum(frame_bits_worst_case(len(p), False) for p in packets)


__all__ = ["XcpServer"]
