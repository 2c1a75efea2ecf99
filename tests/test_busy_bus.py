"""Both nodes on a busy bus: receive filters from the interface map (the frames a node decodes), start-up
and drain loops bounded in time by design (no loop waits for the bus to fall silent), error frames
through the filters, filters kept over a ResilientBus reopen and a FaultyBus on top; on vcan0 the
kernel drops the foreign frames (socketcan, in the vcan VM)."""
import itertools
import threading
import time
from pathlib import Path

import can
import pytest

from hil_runtime.canio.bus import BusConfig, accept_filters
from hil_runtime.canio.resilient import ResilientBus
from hil_runtime.config.scenario import load_scenario
from hil_runtime.faults.inject import FaultyBus
from hil_runtime.config.vehicle import load_vehicle
from hil_runtime.interface import load_interface, vehicle_interface
from hil_runtime.nodeio import DRAIN_MAX_S, ProcessOptions, RunOptions, drain, open_resilient, receive_filters
from hil_runtime.plan import resolve
from hil_runtime.runtime.app import main_run
from vcan import vcan_reason

ROOT = Path(__file__).resolve().parents[1]
IFACE = load_interface()
KEY = bytes(range(16))
FOREIGN = [(0x600 + i, False) for i in range(8)] + [(0x100, True), (0x18DAF100, True)]   # 0x100 extended: not ours
_chan = itertools.count()


def frame(arb_id, extended=False, data=b"\x01"):
    return can.Message(arbitration_id=arb_id, is_extended_id=extended, data=data)


class ForeignTraffic(threading.Thread):
    """``rate_hz`` frames/s of IDs no node of the map uses, in bursts every 10 ms (gaps far below 50 ms), on
    its own bus, until stopped."""

    def __init__(self, bus_cfg: BusConfig, rate_hz: int = 1000):
        super().__init__(daemon=True)
        self.bus = can.Bus(interface=bus_cfg.interface, channel=bus_cfg.channel)
        self.per_burst = max(1, rate_hz // 100)
        self.sent = 0
        self.stop = threading.Event()

    def run(self):
        ids = itertools.cycle(FOREIGN)
        t_next = time.monotonic()
        while not self.stop.is_set():
            for _ in range(self.per_burst):
                i, ext = next(ids)
                self.bus.send(frame(i, ext, bytes(8)))
                self.sent += 1
            t_next += 0.01
            self.stop.wait(max(0.0, t_next - time.monotonic()))
        self.bus.shutdown()


def test_receive_filters_are_the_frames_each_node_decodes():
    rt = receive_filters(IFACE.sent_by_vehicle())
    sim = receive_filters(IFACE.sent_by_runtime())
    assert {f["can_id"] for f in rt} == {m.frame_id for m in IFACE.messages.values() if m.role in ("input", "tick")}
    # the map loaded whole (no vehicle) keeps the awd rear motor's request 0x82; a one-motor car's leaves it out
    assert {f["can_id"] for f in sim} == {0x80, 0x81, 0x82, 0x300, 0x2}
    fwd = vehicle_interface(None, None, load_vehicle(ROOT / "configs/vehicles/tell_ev.yaml"))
    assert {f["can_id"] for f in receive_filters(fwd.sent_by_runtime())} == {0x80, 0x81, 0x300, 0x2}
    assert all(f["can_mask"] == 0x7FF and f["extended"] is False for f in rt + sim)
    assert accept_filters([(0x18DAF100, True), (0x5, False), (0x5, False)]) == [
        {"can_id": 0x5, "can_mask": 0x7FF, "extended": False},
        {"can_id": 0x18DAF100, "can_mask": 0x1FFFFFFF, "extended": True}]


def test_filters_pass_error_frames_and_survive_a_reopen_and_a_faulty_bus_on_top():
    """Software filtering (virtual bus): foreign data frames are dropped in recv before any decode, error
    frames pass (as SocketCAN's filter lets them); the filters hold on the bus reopened after a receive
    failure, and a FaultyBus over the ResilientBus (the simulator with faults) does not clear them."""
    cfg = BusConfig(interface="virtual", channel=f"busy-filter-{next(_chan)}")
    ours = {m.frame_id for m in IFACE.sent_by_runtime()}
    with ResilientBus(lambda: can.Bus(interface="virtual", channel=cfg.channel), retry_s=0.0,
                      can_filters=receive_filters(IFACE.sent_by_runtime())) as rb, \
            can.Bus(interface="virtual", channel=cfg.channel) as peer:
        fb = FaultyBus(rb, IFACE, [])
        for bus in (rb, fb, rb):
            for i, ext in FOREIGN:
                peer.send(frame(i, ext))
            peer.send(can.Message(arbitration_id=0x8, is_error_frame=True, is_extended_id=False, data=bytes(8)))
            peer.send(frame(0x80, data=bytes(8)))
            got = [(m.arbitration_id, m.is_error_frame) for m in iter(lambda b=bus: b.recv(0.05), None)]
            assert got == [(0x8, True), (0x80, False)]
            if bus is fb:                     # the interface fails: the next recv fails, the one after reopens
                rb.bus.shutdown()
                assert rb.recv(0.0) is None and rb.bus is None and rb.failures == 1
                assert rb.recv(0.0) is None and rb.bus is not None
        assert rb.reopens == 1 and {f["can_id"] for f in rb.filters} == ours
        fb.shutdown()


def test_a_non_blocking_drain_reads_past_the_frames_the_filter_drops():
    """recv(0) on a software-filtered bus (the runtime's real-time drain): 30 foreign frames around each of
    the map's come out as the map's frames alone, all in one pass (python-can's recv(0) would stop at the
    first foreign frame)."""
    ch = f"busy-drain0-{next(_chan)}"
    with open_resilient(BusConfig(interface="virtual", channel=ch), None, receive_filters(IFACE.sent_by_vehicle())) \
            as rb, can.Bus(interface="virtual", channel=ch) as peer:
        ours = [m.frame_id for m in IFACE.sent_by_vehicle()]
        for i in ours:
            for n in range(30):
                peer.send(frame(*FOREIGN[n % len(FOREIGN)]))
            peer.send(frame(i))
        assert [m.arbitration_id for m in iter(lambda: rb.recv(0.0), None)] == ours


def test_drain_is_bounded_in_time_by_design_on_a_bus_that_never_goes_quiet():
    """A bus with frames of the node's own IDs always waiting (the filter cannot drop those): the drain stops
    after ``max_s`` of its clock, not when the bus falls silent. Injected clock: 10 ms per reading."""
    ch = f"busy-drain-{next(_chan)}"
    with can.Bus(interface="virtual", channel=ch) as bus, can.Bus(interface="virtual", channel=ch) as peer:
        for _ in range(500):
            peer.send(frame(0x2, data=bytes(8)))
        ticks = itertools.count()
        clock = lambda: next(ticks) * 0.01       # noqa: E731
        n = drain(bus, max_s=DRAIN_MAX_S, clock=clock)
        assert n == round(DRAIN_MAX_S / 0.01) - 1        # one reading for the deadline, one per pass
        assert sum(1 for _ in iter(lambda: bus.recv(0.0), None)) == 500 - n    # the rest still waiting
        assert drain(bus, max_s=1.0) == 0                 # an empty bus: done after one quiet wait


def test_hil_sim_and_hil_run_start_and_finish_on_a_bus_with_1000_foreign_frames_per_s(tmp_path):
    """`hil sim` and `hil run` (their main functions, each in a thread) on a virtual bus that carries
    1000 frames/s of foreign traffic from before either starts to after both end: the handshake completes
    (the sim's drain is bounded, the foreign frames never reach either node), the run runs every tick and
    neither node's bus log holds a foreign frame. The only time bound is the generous wait_s."""
    from sim_ecu.app import main_sim   # the composition point of `hil sim`
    plan = resolve(load_scenario("mu_step", duration_s=0.5), "passive")
    cfg = BusConfig(interface="virtual", channel=f"busy-run-{next(_chan)}")
    traffic = ForeignTraffic(cfg)
    traffic.start()
    time.sleep(0.2)
    before = traffic.sent                                    # the bus is busy before either node opens it
    process = ProcessOptions(wait_s=60.0)
    res: dict = {}

    def node(name, fn, *args):
        try:
            res[name] = fn(*args)
        except BaseException as exc:  # noqa: BLE001 - reported by the assertion below
            res[name] = exc

    t_sim = threading.Thread(target=node, args=("sim", main_sim, plan.sim, cfg, None, tmp_path / "sim",
                                                 RunOptions(secoc_key=KEY), process))
    t_rt = threading.Thread(target=node, args=("rt", main_run, plan, cfg, None, tmp_path / "rt",
                                                RunOptions(secoc_key=KEY), process))
    (tmp_path / "sim").mkdir()
    (tmp_path / "rt").mkdir()
    try:
        t_sim.start()
        t_rt.start()
        t_rt.join(120)
        t_sim.join(120)
    finally:
        traffic.stop.set()
        traffic.join(5)
    assert not t_rt.is_alive() and not t_sim.is_alive()
    sim, rt = res["sim"], res["rt"]
    assert isinstance(sim, dict) and isinstance(rt, dict), res
    assert sim["exit_reason"] == "completed" and rt["exit_reason"] == "completed"
    assert sim["ticks"] == plan.n_ticks == rt["ticks"] and sim["lost_acks"] == []
    assert 0.0 <= sim["handshake_s"] <= DRAIN_MAX_S + 0.5    # by design: one bounded drain (0.5 s: a loaded machine)
    assert before >= 100 and traffic.sent > before           # ... and while they ran
    for log in (tmp_path / "rt" / "bus.log", tmp_path / "sim" / "sim_bus.log"):
        heads = {line.split()[2].split("#")[0] for line in Path(log).read_text().splitlines() if line}
        ids = {(int(h, 16), len(h) == 8) for h in heads}          # candump: 8 hex digits = an extended ID
        assert ids and not ids & set(FOREIGN), log


@pytest.mark.socketcan
def test_the_kernel_filter_drops_the_foreign_frames_on_vcan0():
    """The runtime's bus as `hil run` opens it on vcan0: the filters are in the kernel (CAN_RAW_FILTER, python-can
    does not look at the frames again), 1000 foreign frames and 20 of the map go by, only the map's arrive."""
    reason = vcan_reason()
    if reason:
        pytest.skip(reason)
    cfg = BusConfig(interface="socketcan", channel="vcan0")
    with open_resilient(cfg, None, receive_filters(IFACE.sent_by_vehicle())) as rb, \
            can.Bus(interface="socketcan", channel="vcan0") as peer:
        assert rb.bus._is_filtered and rb._filters_below       # in the kernel, not python-can's loop
        ours = [m.frame_id for m in IFACE.sent_by_vehicle()]
        for n in range(1000):
            i, ext = FOREIGN[n % len(FOREIGN)]
            peer.send(frame(i, ext, bytes(8)))
            if n % 50 == 0:
                peer.send(frame(ours[n // 50 % len(ours)], data=bytes(8)))
        got = [m.arbitration_id for m in iter(lambda: rb.recv(0.2), None)]
        assert len(got) == 20 and set(got) <= set(ours)
        assert isinstance(rb, ResilientBus)
