"""Atomic calibration over XCP: partial, misaligned and mixed downloads are refused, and then the page,
the values the controller holds and BUILD_CHECKSUM are what they were; accepted ones change all
their values at one tick boundary. The real slave and image, the node's own LiveCalibration, the
pre_nmpc and backup config dataclasses."""
from __future__ import annotations

import math
import struct
import zlib

import pytest

from hil_runtime.control.traction import TractionNMPCConfig
from hil_runtime.runtime.calibration import Calibration, LiveCalibration
from hil_runtime.safety.backup import BackupConfig
from hil_runtime.xcp import XcpConfig
from hil_runtime.xcp.image import CAL_BASE
from hil_runtime.xcp.slave import CMD, ERR, XcpSlave

NAME = {v: k for k, v in ERR.items()}
MAP, GRIP = CAL_BASE, CAL_BASE + 0x10          # map_offset_m, backup_grip_margin (8 bytes each)


class Holder:
    """What the node's controller and backup are to calibration: an object with a ``cfg``."""

    def __init__(self, cfg):
        self.cfg = cfg


class Node:
    """The slave over a pre_nmpc node's calibration, applied at tick boundaries as the node does."""

    def __init__(self, cfg: XcpConfig = XcpConfig(protected=False)):
        self.controller, self.backup = Holder(TractionNMPCConfig(name="pre_nmpc", preview=True)), Holder(BackupConfig())
        self.cal = Calibration({"controller": self.controller, "backup": self.backup})
        self.live = LiveCalibration(self.cal)
        self.slave = XcpSlave(self.cal.image, cfg)
        self.k = 0
        self.events: list[str] = []
        assert self.ask(CMD["CONNECT"], 0) == "RES"

    def ask(self, *cmd: int) -> str | None:
        r = self.slave.request(bytes(cmd))
        return None if r is None else "RES" if r[0] == 0xFF else NAME[r[1]]

    def tick(self) -> None:
        self.live.at_tick(self.k, self.k * 0.01, lambda t, level, text: self.events.append(text))
        self.k += 1

    def download(self, address: int, data: bytes) -> str | None:
        """One master block (DOWNLOAD + DOWNLOAD_NEXT packets) at ``address``; the answer of its last packet."""
        self.ask(CMD["SET_MTA"], 0, 0, 0, *struct.pack("<I", address))
        answers = [self.ask(CMD["DOWNLOAD"], len(data), *data[:6])]
        for i in range(6, len(data), 6):
            answers.append(self.ask(CMD["DOWNLOAD_NEXT"], len(data) - i, *data[i:i + 6]))
        assert all(a is None for a in answers[:-1]) or answers[0] is not None
        return next(a for a in answers if a is not None)

    def checksum(self) -> int:
        self.ask(CMD["SET_MTA"], 0, 0, 0, *struct.pack("<I", CAL_BASE))
        r = self.slave.request(bytes([CMD["BUILD_CHECKSUM"], 0, 0, 0]) + struct.pack("<I", 8 * len(self.cal.image.cal)))
        return struct.unpack_from("<I", r, 4)[0]

    def state(self) -> tuple:
        """(page bytes, the values the controller and backup hold, BUILD_CHECKSUM)."""
        page = self.cal.image.read(CAL_BASE, 8 * len(self.cal.image.cal))
        return page, self.cal.values(), self.checksum()


def assert_page_is_what_runs(node: Node) -> None:
    page, values, crc = node.state()
    assert crc == zlib.crc32(page)
    assert [struct.unpack_from("<d", page, 8 * i)[0] for i in range(len(values))] == list(values.values())


@pytest.mark.parametrize("case, address, data, answer", [
    # the cases: 4 bytes into an 8-byte value; the same value misaligned; 16 bytes from +4 (two
    # halves of two values, which put NaN in the page and an assembled value in the controller)
    ("4 of 8 bytes", GRIP, struct.pack("<d", 0.7)[:4], "ERR_ACCESS_DENIED"),
    ("8 bytes at +4", GRIP + 4, struct.pack("<d", 0.7), "ERR_ACCESS_DENIED"),
    ("16 bytes at +4", MAP + 4, struct.pack("<dd", -20.0, 2.0), "ERR_ACCESS_DENIED"),
    ("12 bytes: one value and a half", MAP, struct.pack("<dd", -20.0, 2.0)[:12], "ERR_ACCESS_DENIED"),
    # mixed: one value inside its range, the next outside it / not finite
    ("in range + out of range", MAP, struct.pack("<dd", -20.0, 25.0), "ERR_OUT_OF_RANGE"),
    ("in range + NaN", MAP, struct.pack("<dd", -20.0, math.nan), "ERR_OUT_OF_RANGE"),
    ("in range + 1e308", GRIP, struct.pack("<dd", 0.7, 1e308), "ERR_OUT_OF_RANGE"),
    ("beyond the last value", CAL_BASE + 0x28, struct.pack("<dd", 0.5, 0.5), "ERR_WRITE_PROTECTED"),
])
def test_a_refused_download_changes_nothing(case, address, data, answer):
    node = Node()
    node.tick()
    before = node.state()
    assert node.download(address, data) == answer, case
    node.tick()
    assert node.state() == before                        # page, controller values, checksum
    assert node.live.changes == [] and node.slave.refused == 1
    assert_page_is_what_runs(node)


def test_no_bytes_carry_over_from_a_refused_write():
    """Two halves of one value in two DOWNLOADs are two refused partial writes, not one value; a
    misaligned write leaves nothing that a later write completes."""
    node = Node()
    before = node.state()
    raw = struct.pack("<d", 0.7)
    assert node.download(GRIP, raw[:4]) == "ERR_ACCESS_DENIED"
    assert node.download(GRIP + 4, raw[4:]) == "ERR_ACCESS_DENIED"
    assert node.download(MAP + 4, struct.pack("<d", 1.0)) == "ERR_ACCESS_DENIED"
    assert node.download(MAP, struct.pack("<d", 1.5)[:4]) == "ERR_ACCESS_DENIED"
    node.tick()
    assert node.state() == before
    # then a whole, aligned 16-byte block: exactly its two values, applied together at the next tick
    assert node.download(MAP, struct.pack("<dd", -2.0, 3.0)) == "RES"
    node.tick()
    assert node.controller.cfg.map_offset_m == -2.0 and node.controller.cfg.localisation_margin_m == 3.0
    assert node.backup.cfg.grip_margin == 0.8
    assert [list(c[1:]) for c in node.live.changes] == [["map_offset_m", 0.0, -2.0],
                                                        ["localisation_margin_m", 2.0, 3.0]]
    assert {c[0] for c in node.live.changes} == {0.01}
    assert_page_is_what_runs(node)


def test_a_block_broken_by_another_command_writes_nothing():
    node = Node()
    before = node.state()
    node.ask(CMD["SET_MTA"], 0, 0, 0, *struct.pack("<I", MAP))
    data = struct.pack("<dd", -2.0, 3.0)
    assert node.ask(CMD["DOWNLOAD"], 16, *data[:6]) is None
    assert node.ask(CMD["GET_STATUS"]) == "RES"                                     # the block is dropped
    assert node.ask(CMD["DOWNLOAD_NEXT"], 10, *data[6:12]) == "ERR_SEQUENCE"
    assert node.ask(CMD["DOWNLOAD_NEXT"], 4, *data[12:]) is None                     # the rest: no second answer
    assert node.ask(CMD["DOWNLOAD"], 16, *data[:6]) is None
    assert node.ask(CMD["DOWNLOAD_NEXT"], 9, *data[6:12]) == "ERR_SEQUENCE"         # wrong remaining count
    node.tick()
    assert node.state() == before


def test_pyxcp_push_of_one_value_continues_its_block():
    """pyXCP 0.29's push of 8 bytes sends DOWNLOAD(8, 6 bytes) then DOWNLOAD(2, 2 bytes): one value."""
    node = Node()
    node.ask(CMD["SET_MTA"], 0, 0, 0, *struct.pack("<I", GRIP))
    raw = struct.pack("<d", 0.7)
    assert node.ask(CMD["DOWNLOAD"], 8, *raw[:6]) is None
    assert node.ask(CMD["DOWNLOAD"], 2, *raw[6:]) == "RES"
    node.tick()
    assert node.backup.cfg.grip_margin == 0.7
    assert_page_is_what_runs(node)


def test_writes_only_below_the_configured_speed():
    node = Node(XcpConfig(protected=False, write_max_speed_mps=1.0))
    speed = node.cal.image.by_name["est_speed_mps"]
    values = [0.0] * len(node.cal.image.meas)
    busy = "ERR_RESOURCE_TEMPORARY_NOT_ACCESSIBLE"
    for v, answer in ((5.0, busy), (math.nan, busy), (-0.5, "RES")):
        values[node.cal.image.meas.index(speed)] = v
        node.cal.image.measure(values)
        assert node.download(MAP, struct.pack("<d", 1.0)) == answer, v
    node.tick()
    assert node.controller.cfg.map_offset_m == 1.0


def test_a_value_the_controller_refuses_leaves_the_page_at_what_runs():
    """The config object may refuse a set at the tick boundary: nothing of it applies, the page follows."""

    class Strict:
        def __init__(self):
            self.cfg = BackupConfig()

        def retuned(self, values):
            if values["grip_margin"] != BackupConfig().grip_margin:
                raise ValueError("grip_margin and slip_limit: not together")

    strict = Strict()
    cal = Calibration({"backup": strict})
    live = LiveCalibration(cal)
    slave = XcpSlave(cal.image, XcpConfig(protected=False))
    slave.request(bytes([CMD["CONNECT"], 0]))
    events = []
    cal.image.stage("backup_grip_margin", 0.6)
    live.at_tick(0, 0.0, lambda t, level, text: events.append((level, text)))
    assert events == [("WARN", "calibration refused by the controller: grip_margin and slip_limit: not together")]
    assert strict.cfg.grip_margin == 0.8 and live.changes == []
    assert cal.image.value("backup_grip_margin") == 0.8             # the page: what runs
