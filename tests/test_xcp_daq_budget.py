"""Bounded DAQ: the slave refuses DAQ configurations above its DTO budget (frames/s), the frames it
sends per second of ticks stay within it, and the summary's load is the peak second, not the run's mean."""
from __future__ import annotations

import struct
import time

import can
import pytest

from hil_runtime.canio.protocol import BITRATE_BPS, frame_bits_worst_case
from hil_runtime.control.braking import BrakingNMPCConfig
from hil_runtime.safety.backup import BackupConfig
from hil_runtime.xcp import XcpConfig
from hil_runtime.xcp.image import MemoryImage, measurement_entries
from hil_runtime.xcp.server import XcpServer
from hil_runtime.xcp.slave import CMD, ERR, SELECT, START, STOP, XcpSlave, max_odts

NAME = {v: k for k, v in ERR.items()}


def slave(budget: float = XcpConfig().dto_budget_frames_per_s, rate_hz: float = 100.0) -> XcpSlave:
    s = XcpSlave(MemoryImage({"controller": BrakingNMPCConfig(), "backup": BackupConfig()}),
                 XcpConfig(protected=False, dto_budget_frames_per_s=budget), event_rate_hz=rate_hz)
    s.request(bytes([CMD["CONNECT"], 0]))
    return s


def ask(s: XcpSlave, *cmd: int) -> str:
    r = s.request(bytes(cmd))
    return "RES" if r[0] == 0xFF else NAME[r[1]]


def configure(s: XcpSlave, n_odts: int, daq: int = 0) -> None:
    """``n_odts`` ODTs of one float32 measurement each in DAQ list ``daq`` (allocated already), event 0."""
    meas = measurement_entries()
    for i in range(n_odts):
        assert ask(s, CMD["ALLOC_ODT_ENTRY"], 0, daq, 0, i, 1) == "RES"
    for i in range(n_odts):
        assert ask(s, CMD["SET_DAQ_PTR"], 0, daq, 0, i, 0) == "RES"
        assert ask(s, CMD["WRITE_DAQ"], 0xFF, 4, 0, *struct.pack("<I", meas[i % len(meas)].address)) == "RES"
    assert ask(s, CMD["SET_DAQ_LIST_MODE"], 0, daq, 0, 0, 0, 1, 0) == "RES"
    assert ask(s, CMD["START_STOP_DAQ_LIST"], SELECT, daq, 0) == "RES"


def test_the_issues_flood_is_refused_and_the_budget_is_granted():
    s = slave()                                   # default budget 1000 frames/s, event at 100 Hz: 10 ODTs
    assert ask(s, CMD["ALLOC_DAQ"], 0, 2, 0) == "RES"
    assert ask(s, CMD["ALLOC_ODT"], 0, 0, 0, 252) == "ERR_MEMORY_OVERFLOW"    # 25,200 DTOs/s asked
    assert ask(s, CMD["ALLOC_ODT"], 0, 0, 0, 11) == "ERR_MEMORY_OVERFLOW"
    assert ask(s, CMD["ALLOC_ODT"], 0, 0, 0, 6) == "RES"
    assert ask(s, CMD["ALLOC_ODT"], 0, 1, 0, 5) == "ERR_MEMORY_OVERFLOW"      # the budget is for all lists
    assert ask(s, CMD["ALLOC_ODT"], 0, 1, 0, 4) == "RES"
    configure(s, 6, 0)
    configure(s, 4, 1)
    assert ask(s, CMD["START_STOP_SYNCH"], START) == "RES"
    frames = sum(len(s.daq_packets(0)) for _ in range(100))          # one second of ticks
    assert frames == 1000 <= XcpConfig().dto_budget_frames_per_s


@pytest.mark.parametrize("budget, rate_hz, odts", [(1000, 100, 10), (500, 100, 5), (1000, 50, 20), (999, 100, 9),
                                                   (50, 100, 0), (1e6, 100, 0xFC)])
def test_the_budget_bounds_the_frames_per_second(budget, rate_hz, odts):
    assert max_odts(budget, rate_hz) == odts
    assert odts * rate_hz <= budget or odts == 0
    s = slave(budget, rate_hz)
    assert ask(s, CMD["ALLOC_DAQ"], 0, 1, 0) == "RES"
    if odts < 0xFC:
        assert ask(s, CMD["ALLOC_ODT"], 0, 0, 0, odts + 1) == "ERR_MEMORY_OVERFLOW"
    if odts:
        assert ask(s, CMD["ALLOC_ODT"], 0, 0, 0, odts) == "RES"


def test_the_summary_load_is_the_peak_second(tmp_path):
    """DAQ of 10 ODTs during ticks 100-199 of 300: the peak second carries 10 DTOs (5 bytes, 105 bit
    worst case) per 10 ms tick = 21 % of 500 kbit/s; the run's mean is a third of it."""
    s = slave()
    assert ask(s, CMD["ALLOC_DAQ"], 0, 1, 0) == "RES"
    assert ask(s, CMD["ALLOC_ODT"], 0, 0, 0, 10) == "RES"
    configure(s, 10)
    now = [0.0]
    with can.Bus(interface="virtual", channel="xcp-budget-load") as bus:
        srv = XcpServer(s, bus, XcpConfig(), tick_s=0.01, clock=lambda: now[0]).start()
        for k in range(300):
            now[0] = k * 0.01                                 # real time: one tick per 10 ms
            if k == 100:
                assert ask(s, CMD["START_STOP_SYNCH"], START) == "RES"
            if k == 200:
                assert ask(s, CMD["START_STOP_SYNCH"], STOP) == "RES"
            srv.event(0)
            deadline = time.monotonic() + 10.0              # let the DAQ thread send this tick's DTOs first
            while 100 <= k < 200 and srv.dto_frames < 10 * (k - 99) and time.monotonic() < deadline:
                time.sleep(0.001)
        srv.close()
    assert srv.dto_frames == 1000 and srv.dto_overruns == 0
    peak = 10 * frame_bits_worst_case(5) / 0.01 / BITRATE_BPS
    assert frame_bits_worst_case(5) == 105 and peak == pytest.approx(0.21)
    assert srv.peak_bus_load() == pytest.approx(peak)
    assert srv.dto_bits / 3.0 / BITRATE_BPS == pytest.approx(peak / 3)


@pytest.mark.parametrize("wall_s_per_tick, sent_ticks", [(0.01, 300), (0.0025, 174), (0.0, 100)])
def test_a_run_faster_than_real_time_is_held_to_the_budget_in_wall_clock_time(wall_s_per_tick, sent_ticks):
    """10 ODTs (the budget's 1000 frames/s at 100 Hz) for 300 ticks: in real time every tick is sent; a
    lockstep run 4x faster than real time (2.5 ms per tick, 0.7475 s) gets the bucket's 1000 frames and
    1000 frames per wall second: floor((1000 + 747.5) / 10) = 174 ticks; all at one instant: the bucket."""
    s = slave()
    assert ask(s, CMD["ALLOC_DAQ"], 0, 1, 0) == "RES"
    assert ask(s, CMD["ALLOC_ODT"], 0, 0, 0, 10) == "RES"
    configure(s, 10)
    assert ask(s, CMD["START_STOP_SYNCH"], START) == "RES"
    now = [0.0]
    with can.Bus(interface="virtual", channel=f"xcp-budget-wall-{wall_s_per_tick}") as bus:
        srv = XcpServer(s, bus, XcpConfig(), tick_s=0.01, clock=lambda: now[0]).start()
        for k in range(300):
            now[0] = k * wall_s_per_tick
            srv.event(0)
            deadline = time.monotonic() + 10.0              # the DAQ thread takes each tick before the next
            while srv.dto_frames + 10 * srv.dto_overruns < 10 * (k + 1) and time.monotonic() < deadline:
                time.sleep(0.001)
        srv.close()
    assert srv.dto_frames == 10 * sent_ticks and srv.dto_overruns == 300 - sent_ticks
    assert srv.dto_frames <= 1000 + 1000 * 299 * wall_s_per_tick          # never above the budget
