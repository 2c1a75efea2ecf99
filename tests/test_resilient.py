"""The proxy buses as python-can buses: ResilientBus (failures counted, reopened with back-off) and FaultyBus
over it are ``can.BusABC`` subclasses that delegate explicitly (recv with filters, send, shutdown once,
channel_info, channel, state, protocol, fileno), and ``bus_stats`` reads failures of any bus."""
import itertools
import logging
import subprocess
import time

import can
import pytest
from can.bus import BusState, CanProtocol
from can.interfaces.virtual import VirtualBus

from hil_runtime.canio.resilient import BusStats, BusWrapper, ResilientBus, bus_stats, filters_in_driver
from hil_runtime.config.loader import ConfigError
from hil_runtime.faults.inject import FaultyBus, parse_faults
from hil_runtime.interface import load_interface
from vcan import vcan_reason

IFACE = load_interface()
_chan = itertools.count()
ONLY_0x100 = [{"can_id": 0x100, "can_mask": 0x7FF, "extended": False}]


def frame(arb_id, data=b"\x01"):
    return can.Message(arbitration_id=arb_id, is_extended_id=False, data=data)


class Opener:
    """Opens virtual buses on one channel; ``fail`` makes the next opens raise."""

    def __init__(self, cls=None, **kw):
        self.channel = f"resilient-{next(_chan)}"
        self.cls, self.kw = cls, kw
        self.opened: list[can.BusABC] = []
        self.fail = False

    def __call__(self):
        if self.fail:
            raise can.CanInitializationError("No such device")
        bus = self.cls(channel=self.channel, **self.kw) if self.cls else \
            can.Bus(interface="virtual", channel=self.channel, **self.kw)
        self.opened.append(bus)
        return bus


class KernelFilteredBus(VirtualBus):
    """A virtual bus that takes its filters "in the driver", as socketcan does with CAN_RAW_FILTER."""
    applied: list = []

    def _apply_filters(self, filters):
        KernelFilteredBus.applied.append(filters)
        self.driver_filters = filters

    def _recv_internal(self, timeout):
        msg, _ = super()._recv_internal(timeout)
        ok = msg is None or not getattr(self, "driver_filters", None) or \
            any(msg.arbitration_id & f["can_mask"] == f["can_id"] & f["can_mask"] for f in self.driver_filters)
        return (msg if ok else None), True


def drain(bus, timeout=0.0):
    got = []
    while (m := bus.recv(timeout)) is not None:
        got.append(m.arbitration_id)
    return got


class FakeTime:
    """Injected for resilient.py's ``time``: monotonic() reads the fake clock, sleep(s) records and advances it."""

    def __init__(self):
        self.t, self.slept = 1000.0, []

    def monotonic(self) -> float:
        return self.t

    def sleep(self, s: float) -> None:
        self.slept.append(s)
        self.t += s


@pytest.fixture
def fake_time(monkeypatch):
    from hil_runtime.canio import resilient
    clock = FakeTime()
    monkeypatch.setattr(resilient, "time", clock)
    return clock


def wait_reopened(rb, limit_s=2.0):
    deadline = time.monotonic() + limit_s
    while rb.bus is None and time.monotonic() < deadline:
        rb.recv(0.05)
    assert rb.bus is not None, rb.last_error


# ------------------------------------------------------------------------------- ResilientBus
def test_resilient_bus_is_a_python_can_bus_that_delegates():
    opener = Opener(receive_own_messages=False)
    with ResilientBus(opener) as rb, can.Bus(interface="virtual", channel=opener.channel) as peer:
        inner = opener.opened[0]
        assert isinstance(rb, can.BusABC) and rb.bus is inner
        assert rb.channel_info == inner.channel_info == str(rb)
        assert rb.channel is inner.channel and rb.protocol is CanProtocol.CAN_20 and rb.state is BusState.ACTIVE
        with pytest.raises(NotImplementedError):
            rb.fileno()                       # changes with every reopen: a Notifier reads in a thread
        peer.send(frame(0x123))
        got = rb.recv(1.0)
        assert got.arbitration_id == 0x123 and got.is_rx
        rb.send(frame(0x321))
        assert peer.recv(1.0).arbitration_id == 0x321
        assert (rb.failures, rb.reopens, rb.last_error) == (0, 0, None)
        assert bus_stats(rb) == BusStats(0, 0, None)
    assert inner._is_shutdown and rb.bus is None and rb.channel_info == "down"
    rb.shutdown()                             # once: nothing happens the second time
    with pytest.raises(can.CanOperationError, match="shut down"):
        rb.send(frame(0x1))                   # a shut-down bus is not reopened
    with pytest.raises(can.CanOperationError, match="shut down"):
        rb.recv(0.0)
    assert len(opener.opened) == 1


def test_resilient_bus_counts_failures_is_down_then_reopens_with_back_off(fake_time):
    opener = Opener()
    rb = ResilientBus(opener, retry_s=0.05, max_retry_s=0.2)
    try:
        opener.opened[0].shutdown()           # the interface is gone under it
        opener.fail = True
        assert rb.recv(1.0) is None           # a receive failure: None at once, the bus is closed
        assert fake_time.slept == []
        assert rb.bus is None and rb.failures == 1 and rb.last_error.startswith("receive: ")
        assert rb.state is BusState.ERROR and rb.channel_info == "down" and rb.channel is not None
        with pytest.raises(can.CanOperationError, match="bus down"):
            rb.send(frame(0x1))               # down: send raises, without trying before the next retry
        assert rb.recv(1.0) is None           # down: waits until the next reopen attempt (retry_s), not the timeout
        assert fake_time.slept == [pytest.approx(0.05)]
        assert rb.recv(1.0) is None           # that attempt fails: counted, back-off doubles
        assert rb.failures == 2 and rb.last_error.startswith("reopen: ") and rb.reopens == 0
        assert fake_time.slept == [pytest.approx(0.05), pytest.approx(0.1)]
        opener.fail = False
        wait_reopened(rb)
        assert rb.bus is opener.opened[-1] and len(opener.opened) == 2 and rb.reopens == 1
        assert bus_stats(rb) == BusStats(2, 1, rb.last_error)
    finally:
        rb.shutdown()


def test_resilient_bus_send_failures_reopen_after_three_in_a_row():
    opener = Opener()
    rb = ResilientBus(opener, retry_s=0.0)
    try:
        opener.opened[0].shutdown()
        for n in (1, 2):
            with pytest.raises(can.CanOperationError):
                rb.send(frame(0x1))
            assert rb.bus is opener.opened[0] and rb.failures == n    # not yet: reopen_after=3
        with pytest.raises(can.CanOperationError):
            rb.send(frame(0x1))
        assert rb.bus is None and rb.failures == 3
        rb.send(frame(0x1))                   # reopened at once (retry_s=0) and sent
        assert rb.reopens == 1 and rb.bus is opener.opened[1]
    finally:
        rb.shutdown()


def test_resilient_bus_software_filters_in_recv_and_after_a_reopen():
    opener = Opener()
    with ResilientBus(opener, retry_s=0.0, can_filters=ONLY_0x100) as rb, \
            can.Bus(interface="virtual", channel=opener.channel) as peer:
        assert not filters_in_driver(opener.opened[0]) and rb.filters == ONLY_0x100
        for i in (0x100, 0x200, 0x100):
            peer.send(frame(i))
        assert drain(rb, 0.2) == [0x100, 0x100]
        opener.opened[0].shutdown()
        assert rb.recv(0.0) is None and rb.bus is None
        wait_reopened(rb)
        assert len(opener.opened) == 2
        peer.send(frame(0x200))
        peer.send(frame(0x100))
        assert drain(rb, 0.2) == [0x100]
        rb.set_filters(None)
        peer.send(frame(0x200))
        assert drain(rb, 0.2) == [0x200]


def test_resilient_bus_passes_filters_to_a_bus_that_filters_in_the_driver():
    KernelFilteredBus.applied = []
    opener = Opener(KernelFilteredBus)
    with ResilientBus(opener, retry_s=0.0) as rb, can.Bus(interface="virtual", channel=opener.channel) as peer:
        assert filters_in_driver(opener.opened[0]) and filters_in_driver(rb)
        assert KernelFilteredBus.applied == [None]       # the bus's own __init__; the wrapper cleared nothing
        rb.set_filters(ONLY_0x100)
        assert opener.opened[0].driver_filters == ONLY_0x100 and rb._filters_below   # recv: no software pass
        for i in (0x200, 0x100):
            peer.send(frame(i))
        assert drain(rb, 0.2) == [0x100]
        opener.opened[0].shutdown()
        assert rb.recv(0.0) is None and rb.bus is None   # fails: down
        wait_reopened(rb)
        assert opener.opened[1].driver_filters == ONLY_0x100    # the reopened bus gets them too
        rb.set_filters(None)
        assert opener.opened[1].driver_filters is None


# ------------------------------------------------------------------------------- FaultyBus
def test_faulty_bus_over_a_resilient_bus_is_a_python_can_bus_with_its_stats():
    opener = Opener()
    rb = ResilientBus(opener, retry_s=0.0)
    fb = FaultyBus(rb, IFACE, parse_faults([{"type": "foreign_traffic", "frames_per_s": 100}], "t.yaml"))
    with fb, can.Bus(interface="virtual", channel=opener.channel) as peer:
        assert isinstance(fb, can.BusABC) and isinstance(fb, BusWrapper) and fb.bus is rb
        assert fb.channel_info == rb.channel_info and fb.channel is rb.channel
        assert fb.state is BusState.ACTIVE and fb.protocol is CanProtocol.CAN_20
        with pytest.raises(NotImplementedError):
            fb.fileno()
        assert (fb.failures, fb.reopens) == (0, 0) and bus_stats(fb) == bus_stats(rb)
        peer.send(frame(0x321))
        assert fb.recv(1.0).arbitration_id == 0x321
        m = frame(0x7A0)
        assert fb.send(m) == [m] and peer.recv(1.0).arbitration_id == 0x7A0
        opener.opened[0].shutdown()           # the interface is gone
        with pytest.raises(can.CanOperationError):
            fb.send(frame(0x7A0))             # the sim's own frame: the error propagates
        assert fb.failures == rb.failures == 1 and bus_stats(fb).last_error == rb.last_error
        fb.on_tick(0.0)
        sent = fb.on_tick(0.5)                # 50 foreign frames: 2 more failures, the reopen, 48 sent
        assert len(sent) == 48 and fb.stats[0]["tx_errors"] == 2
        assert (fb.failures, fb.reopens) == (rb.failures, rb.reopens) == (3, 1)
        assert len(drain(peer, 0.1)) == 48
    assert rb._is_shutdown and rb.bus is None and opener.opened[1]._is_shutdown
    fb.shutdown()                             # once: nothing happens the second time


def test_faulty_bus_recv_returns_none_when_the_wrapped_bus_does(fake_time):
    """No waiting of its own: a down ResilientBus returns None before the timeout, so does the FaultyBus."""
    opener = Opener()
    rb = ResilientBus(opener, retry_s=0.05)
    fb = FaultyBus(rb, IFACE, ())
    try:
        opener.opened[0].shutdown()
        opener.fail = True
        assert fb.recv(2.0) is None and fb.recv(2.0) is None
        assert fake_time.slept == [pytest.approx(0.05)]          # only the ResilientBus's wait for its retry
    finally:
        fb.shutdown()


def test_faulty_bus_filters_act_before_request_drop():
    faults = parse_faults([{"type": "request_drop", "message": "MOTOR_TORQUE_REQUEST", "rate": 0.5, "seed": 1}],
                          "t.yaml", iface=IFACE)
    torque = IFACE.protocol["MOTOR_TORQUE_REQUEST"].frame_id
    ack = IFACE.protocol["RUNTIME_ACK"].frame_id
    ch = f"resilient-{next(_chan)}"
    with can.Bus(interface="virtual", channel=ch) as inner, can.Bus(interface="virtual", channel=ch) as peer:
        fb = FaultyBus(inner, IFACE, faults)
        fb.set_filters([{"can_id": ack, "can_mask": 0x7FF}])
        for _ in range(20):
            peer.send(frame(torque))
            peer.send(frame(ack))
        assert drain(fb, 0.1) == [ack] * 20
        assert fb.stats[0]["seen"] == 0          # filtered out before request_drop: no random number drawn
        fb.set_filters(None)
        for _ in range(20):
            peer.send(frame(torque))
        kept = drain(fb, 0.1)
        assert fb.stats[0]["seen"] == 20 and len(kept) == 20 - fb.stats[0]["dropped"]


def test_faulty_bus_interface_down_looks_through_the_resilient_bus():
    faults = parse_faults([{"type": "interface_down", "start_s": 1.0, "duration_s": 0.5}], "t.yaml")
    rb = ResilientBus(Opener())
    try:
        with pytest.raises(ConfigError, match="needs a socketcan bus; this run's bus is VirtualBus"):
            FaultyBus(rb, IFACE, faults)
    finally:
        rb.shutdown()


def test_faulty_bus_left_to_its_owner_does_not_warn(caplog):
    with can.Bus(interface="virtual", channel=f"resilient-{next(_chan)}") as inner:
        fb = FaultyBus(inner, IFACE, ())
        with caplog.at_level(logging.WARNING):
            del fb
    assert "not properly shut down" not in caplog.text


def test_bus_stats_of_a_plain_bus_or_none_are_zeros():
    with can.Bus(interface="virtual", channel=f"resilient-{next(_chan)}") as bus:
        assert bus_stats(bus) == BusStats(0, 0, None) == bus_stats(None)
        fb = FaultyBus(bus, IFACE, ())
        assert (fb.failures, fb.reopens) == (0, 0)


# ------------------------------------------------------------------------------- SocketCAN
@pytest.mark.socketcan
def test_resilient_bus_puts_filters_in_the_kernel_on_every_socketcan_socket():
    """The filters reach CAN_RAW_FILTER of the first socket and of the one reopened after `ip link set vcan0 down`."""
    reason = vcan_reason()
    if reason:
        pytest.skip(reason)
    opened = []

    def open_vcan0():
        opened.append(can.Bus(interface="socketcan", channel="vcan0"))
        return opened[-1]

    def ip_link(state):
        subprocess.run(["ip", "link", "set", "vcan0", state], check=True, capture_output=True)

    with ResilientBus(open_vcan0, retry_s=0.0, can_filters=ONLY_0x100) as rb:
        assert rb.channel == "vcan0" and rb.channel_info == "socketcan channel 'vcan0'"
        assert opened[0]._is_filtered and rb._filters_below     # in the kernel, not python-can's loop
        with can.Bus(interface="socketcan", channel="vcan0") as peer:
            for i in (0x200, 0x100, 0x200):
                peer.send(frame(i))
        assert drain(rb, 0.2) == [0x100]
        try:
            ip_link("down")
            with pytest.raises(can.CanOperationError):
                rb.send(frame(0x100))          # ENETDOWN: the socket is closed at once
            assert rb.bus is None and rb.failures == 1
        finally:
            ip_link("up")
        rb.send(frame(0x100))                  # reopened (retry_s=0) and sent
        assert rb.reopens == 1 and opened[1]._is_filtered
        with can.Bus(interface="socketcan", channel="vcan0") as peer:
            for i in (0x200, 0x100):
                peer.send(frame(i))
        assert drain(rb, 0.2) == [0x100]
    assert opened[1]._is_shutdown
