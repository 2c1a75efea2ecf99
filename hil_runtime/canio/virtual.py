"""python-can's ``virtual`` bus for one-process lockstep runs: a cheap copy per receiver, and acceptance filters
at the sender (a CAN controller's filter: a filtered receiver's thread is not woken by other frames)."""
from __future__ import annotations

import queue
import time

import can
from can.interfaces.virtual import VirtualBus
from can.interfaces.virtual import channels_lock as virtual_channels_lock


class LockstepVirtualBus(VirtualBus):
    """python-can's ``virtual`` bus with a plain copy per receiver instead of ``copy.deepcopy``.

    The copy is what deepcopy gives for a CAN frame (a new Message with its own ``bytearray``; the
    channel is overwritten by the receiver's anyway), at a fraction of the cost: deepcopy was a
    tenth of a lockstep run. Timestamps, ``is_rx``, ordering and the shared channel queues are
    python-can's; both nodes of a run use this class."""

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._check_if_open()
        timestamp = msg.timestamp if self.preserve_timestamps else time.time()
        all_sent = True
        for bus_queue in self.channel:
            if bus_queue is self.queue and not self.receive_own_messages:
                continue
            accepted = getattr(bus_queue, "ids", None)        # an acceptance filter (accept_only)
            if accepted is not None and msg.arbitration_id not in accepted:
                continue
            copy = can.Message(timestamp=timestamp, arbitration_id=msg.arbitration_id,
                               is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
                               is_error_frame=msg.is_error_frame, channel=self.channel_id, dlc=msg.dlc,
                               data=bytearray(msg.data), is_fd=msg.is_fd, is_rx=bus_queue is not self.queue,
                               bitrate_switch=msg.bitrate_switch, error_state_indicator=msg.error_state_indicator)
            try:
                bus_queue.put(copy, block=True, timeout=timeout)
            except queue.Full:
                all_sent = False
        if not all_sent:
            raise can.CanOperationError("Could not send message to one or more recipients")


class _AcceptQueue(queue.Queue):
    """A receive queue that keeps only frames of the given IDs (a filter at the sender, as a CAN
    controller's acceptance filter would: the XCP server's thread is not woken by sensor frames)."""

    def __init__(self, ids):
        super().__init__()
        self.ids = frozenset(ids)

    def put(self, item, block=True, timeout=None):
        if item.arbitration_id in self.ids:
            super().put(item, block, timeout)


def accept_only(bus: VirtualBus, ids) -> VirtualBus:
    """``bus`` (a virtual bus) receives only frames with these arbitration IDs from now on."""
    q = _AcceptQueue(ids)
    with virtual_channels_lock:
        bus.channel[bus.channel.index(bus.queue)] = q
    bus.queue = q
    return bus


__all__ = ["LockstepVirtualBus", "accept_only"]
