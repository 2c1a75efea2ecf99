"""XCP resource protection (seed & key) with three nodes on the run's bus: a master with the key
(pyXCP, unlocking with its own ``seed_n_key_function`` hook), a raw python-can node without it and a
plain pyXCP master without it, against the protected slave of a running pre_nmpc."""
from __future__ import annotations

import contextlib
import io
import itertools
import logging
import os
import struct

import can
import pytest
from pyxcp.config import create_application_from_config
from pyxcp.master import Master
from pyxcp.types import XcpResponseError

from hil_runtime.config.scenario import load_scenario
from hil_runtime.control.braking import BrakingNMPCConfig
from hil_runtime.harness.lockstep import run_lockstep
from hil_runtime.plan import RunOptions, resolve
from hil_runtime.runtime.calibration import calibration_groups
from hil_runtime.safety.backup import BackupConfig
from hil_runtime.xcp import XcpConfig
from hil_runtime.xcp.image import MemoryImage, calibration_entries, measurement_entries
from hil_runtime.xcp.protection import (KEY_BYTES, RES_CALPAG, RES_DAQ, ResourceLock, XcpKeyError, hmac_key,
                                        required_key)
from hil_runtime.xcp.slave import CMD, ERR, XcpSlave

XCP = XcpConfig(enabled=True)
KEY = bytes(range(200, 216))
_channels = itertools.count()
NAME = {v: k for k, v in ERR.items()}


def pyxcp_master(channel: str, key: bytes | None, policy=None) -> Master:
    general = {"disable_error_handling": True}
    if key is not None:
        general["seed_n_key_function"] = hmac_key(key)
    app = create_application_from_config(
        {"Transport": {"CAN": {"interface": "virtual", "channel": channel, "can_id_master": XCP.request_id,
                               "can_id_slave": XCP.response_id}}, "General": general}, log_level=logging.ERROR)
    return Master("can", config=app, policy=policy)


class RawNode:
    """A node on the bus that speaks XCP by hand (python-can only): one command, its answer."""

    def __init__(self, channel: str):
        self.bus = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
        self.bus.set_filters([{"can_id": XCP.response_id, "can_mask": 0x7FF, "extended": False}])

    def send(self, *data: int) -> None:
        self.bus.send(can.Message(arbitration_id=XCP.request_id, is_extended_id=False, data=bytes(data)))

    def ask(self, *data: int) -> str:
        """The answer's name: "RES" or the error's name (DTOs of a running DAQ are skipped)."""
        self.send(*data)
        while (msg := self.bus.recv(2.0)) is not None:
            if msg.data[0] == 0xFF:
                return "RES"
            if msg.data[0] == 0xFE:
                return NAME.get(msg.data[1], hex(msg.data[1]))
        return "no answer"

    def close(self) -> None:
        self.bus.shutdown()


@contextlib.contextmanager
def _no_key_in_environment():
    saved = {k: os.environ.pop(k) for k in ("HIL_XCP_KEY", "HIL_XCP_KEY_FILE") if k in os.environ}
    try:
        yield
    finally:
        os.environ.update(saved)


def address(name: str, controller: str) -> int:
    return next(e.address for e in calibration_entries(calibration_groups(controller)) if e.name == name)


@pytest.fixture(scope="module")
def three_nodes(tmp_path_factory):
    """pre_nmpc on mu_step; tick 0: master A (key) unlocks, starts DAQ of tick_index and leaves its
    session; tick 20: a raw node and a plain pyXCP master, both without the key, try to write
    map_offset_m = -20 (inside its limits), stop and reconfigure the DAQ and disconnect; tick 40:
    master A' (key) reconnects, unlocks, writes map_offset_m = 0.5; last tick: A' stops DAQ, leaves."""
    sc = load_scenario("mu_step", duration_s=0.6)
    last = round(sc.duration_s / sc.tick_s) - 1
    channel = f"xcp-prot-{next(_channels)}"
    a = address("map_offset_m", "pre_nmpc")
    tick_a = next(e.address for e in measurement_entries() if e.name == "tick_index")
    seen: dict = {}
    listener = can.Bus(interface="virtual", channel=channel)     # counts the DTOs on the bus
    listener.set_filters([{"can_id": XCP.response_id, "can_mask": 0x7FF, "extended": False}])

    def act(k: int, node) -> None:
        if k == 0:
            with pyxcp_master(channel, KEY) as x:
                x.connect()
                x.getCommModeInfo()
                seen["status_at_connect"] = x.getStatus().resourceProtectionStatus
                x.cond_unlock()                                  # pyXCP's seed & key: CAL/PAG and DAQ
                seen["status_unlocked"] = x.getStatus().resourceProtectionStatus
                x.freeDaq()
                x.allocDaq(1)
                x.allocOdt(0, 1)
                x.allocOdtEntry(0, 0, 1)
                x.setDaqPtr(0, 0, 0)
                x.writeDaq(0xFF, 4, 0, tick_a)
                x.setDaqListMode(0x00, 0, 0, 1, 0)
                x.startStopDaqList(2, 0)
                x.startStopSynch(1)
        elif k == 20:
            raw = RawNode(channel)
            block = struct.pack("<d", -20.0)
            seen["raw"] = r = {"CONNECT": raw.ask(CMD["CONNECT"], 0),
                               "SET_MTA": raw.ask(CMD["SET_MTA"], 0, 0, 0, *struct.pack("<I", a))}
            # an 8-byte master block, DOWNLOAD (6 bytes) + DOWNLOAD_NEXT (2): one answer for both
            raw.send(CMD["DOWNLOAD"], 8, *block[:6])
            r["DOWNLOAD"] = raw.ask(CMD["DOWNLOAD_NEXT"], 2, *block[6:])
            r["STOP_ALL_DAQ"] = raw.ask(CMD["START_STOP_SYNCH"], 0)
            r["FREE_DAQ"] = raw.ask(CMD["FREE_DAQ"])
            r["ALLOC_ODT"] = raw.ask(CMD["ALLOC_ODT"], 0, 0, 0, 252)
            r["DISCONNECT"] = raw.ask(CMD["DISCONNECT"])
            r["GET_SEED"] = raw.ask(CMD["GET_SEED"], 0, RES_CALPAG)
            r["GET_SEED_REST"] = raw.ask(CMD["GET_SEED"], 1, RES_CALPAG)
            r["UNLOCK_1"] = raw.ask(CMD["UNLOCK"], KEY_BYTES, 1, 2, 3, 4, 5, 6)     # a made-up key, in 3 packets
            r["UNLOCK_2"] = raw.ask(CMD["UNLOCK"], KEY_BYTES - 6, 1, 2, 3, 4, 5, 6)
            r["UNLOCK_3"] = raw.ask(CMD["UNLOCK"], KEY_BYTES - 12, 1, 2, 3, 4)
            r["GET_STATUS"] = raw.ask(CMD["GET_STATUS"])
            raw.close()
            with pyxcp_master(channel, None) as x:              # a plain pyXCP master without the key
                x.connect()
                x.getCommModeInfo()
                with pytest.raises(XcpResponseError) as e1:
                    x.push(a, 0, block)
                with pytest.raises(XcpResponseError) as e2:
                    x.startStopSynch(0)
                with pytest.raises(RuntimeError, match="Neither seed-and-key"):
                    x.cond_unlock()
                with pytest.raises(XcpResponseError) as e3:
                    x.disconnect()
                seen["pyxcp_no_key"] = [str(e1.value), str(e2.value), str(e3.value)]
        elif k == 30:                                           # `hil cal` without a key: reads, cannot write
            from hil_runtime.cli import main
            bus = ["-i", "virtual", "-c", channel, "--controller", "pre_nmpc"]
            out = io.StringIO()
            with contextlib.redirect_stdout(out), _no_key_in_environment():
                seen["cal_codes"] = (main(["cal", "set", "map_offset_m", "-20", *bus]),
                                     main(["cal", "get", "map_offset_m", *bus]))
            seen["cal_out"] = out.getvalue()
        elif k == 40:
            x = seen["a2"] = pyxcp_master(channel, KEY)
            x.__enter__()
            x.connect()
            x.getCommModeInfo()
            with pytest.raises(XcpResponseError) as e:
                x.push(a, 0, struct.pack("<d", 0.5))            # locked since its CONNECT
            seen["a2_before_unlock"] = str(e.value)
            x.getStatus()
            x.cond_unlock()
            x.push(a, 0, struct.pack("<d", 0.5))
            x.setMta(a)
            seen["a2_read"] = struct.unpack("<d", x.fetch(8))[0]
        elif k == last:
            x = seen["a2"]
            x.startStopSynch(0)
            x.disconnect()
            x.__exit__(None, None, None)

    run = run_lockstep(resolve(sc, "pre_nmpc"), tmp_path_factory.mktemp("prot"),
                       RunOptions(xcp=XCP, xcp_key=KEY, channel=channel), between_ticks=act)
    dtos = []
    while (msg := listener.recv(0.5)) is not None:
        if msg.data[0] < 0xFC:
            dtos.append(struct.unpack("<f", bytes(msg.data[1:5]))[0])
    listener.shutdown()
    return run, seen, dtos, last


def test_locked_at_connect_and_unlocked_by_pyxcps_seed_and_key_hook(three_nodes):
    _, seen, _, _ = three_nodes
    assert seen["status_at_connect"].calpag and seen["status_at_connect"].daq
    assert not seen["status_unlocked"].calpag and not seen["status_unlocked"].daq


def test_a_node_without_the_key_cannot_write_stop_daq_or_disconnect(three_nodes):
    run, seen, _, _ = three_nodes
    assert seen["raw"] == {
        "CONNECT": "RES",                       # answered (a master must be able to reconnect) ...
        "SET_MTA": "RES",
        "DOWNLOAD": "ERR_ACCESS_LOCKED",        # ... but every resource is locked again (one answer per block)
        "STOP_ALL_DAQ": "ERR_ACCESS_LOCKED",
        "FREE_DAQ": "ERR_ACCESS_LOCKED",
        "ALLOC_ODT": "ERR_ACCESS_LOCKED",
        "DISCONNECT": "ERR_ACCESS_LOCKED",      # it would stop the key holder's DAQ
        "GET_SEED": "RES",
        "GET_SEED_REST": "RES",
        "UNLOCK_1": "RES",                      # 6 of 16 key bytes: the status, still locked
        "UNLOCK_2": "RES",
        "UNLOCK_3": "ERR_ACCESS_LOCKED",        # wrong key: locked (the session and its DAQ go on)
        "GET_STATUS": "RES",
    }
    assert seen["pyxcp_no_key"] == ["ERR_ACCESS_LOCKED"] * 3
    assert seen["cal_codes"] == (1, 0), seen["cal_out"]
    assert "hil cal: the slave's calibration is locked (seed & key) and no key is set: $HIL_XCP_KEY_FILE" \
        in seen["cal_out"]
    assert "map_offset_m = 0.884 m" in seen["cal_out"]                # reads stay open
    cal = run.summary["runtime"]["calibration"]
    # only the key holder's write was taken (at the tick after 40); -20 never reached the controller
    assert cal["changes"] == [[pytest.approx(41 * run.scenario.tick_s), "map_offset_m", 0.884, 0.5]]
    assert cal["xcp"]["locked_refusals"] >= 9


def test_the_key_holders_daq_runs_on_through_the_other_nodes(three_nodes):
    run, seen, dtos, last = three_nodes
    # one DTO per tick, none lost or repeated on the way; the last tick's may race the key holder's STOP (the DAQ
    # thread sends it after the tick; a clean-clone CI run under load missed it once)
    assert dtos == [float(k) for k in range(1, len(dtos) + 1)] and len(dtos) >= last - 1, (len(dtos), last)
    assert seen["a2_before_unlock"] == "ERR_ACCESS_LOCKED"   # a reconnecting master takes over with the key
    assert seen["a2_read"] == 0.5


def test_seed_and_key_state_machine():
    lock = ResourceLock(hmac_key(KEY))
    algo = hmac_key(KEY)
    assert lock.locked == RES_CALPAG | RES_DAQ
    assert lock.unlock(16, b"\0" * 6) == "ERR_SEQUENCE"                 # no seed asked for
    assert lock.get_seed(1, RES_CALPAG) == "ERR_SEQUENCE"
    assert lock.get_seed(0, 0x10) == "ERR_OUT_OF_RANGE"                  # PGM: not a resource of this slave

    def seed(resource):
        n, part = lock.get_seed(0, resource)
        rest = lock.get_seed(1, resource)
        assert n == 12 and len(part) == 6 and rest[0] == 6
        return part + rest[1]

    def send_key(key):
        out, left = None, len(key)
        while key:
            out, key, left = lock.unlock(left, key[:6]), key[6:], left - len(key[:6])
        return out

    s1 = seed(RES_DAQ)
    assert send_key(algo(RES_CALPAG, s1)) == "ERR_ACCESS_LOCKED"         # a CAL/PAG key does not open DAQ
    assert lock.failed_unlocks == 1 and lock.locked == RES_CALPAG | RES_DAQ
    s2 = seed(RES_DAQ)
    assert s2 != s1                                                     # a fresh seed every time
    assert send_key(algo(RES_DAQ, s1)) == "ERR_ACCESS_LOCKED"            # a replayed key (old seed)
    s3 = seed(RES_DAQ)
    assert send_key(algo(RES_DAQ, s3)) == RES_CALPAG                     # DAQ unlocked, CAL/PAG still locked
    assert lock.get_seed(0, RES_DAQ) == (0, b"")                         # seed length 0: not locked
    s4 = seed(RES_CALPAG)
    assert send_key(hmac_key(bytes(16))(RES_CALPAG, s4)) == "ERR_ACCESS_LOCKED"   # another secret
    assert lock.locked == RES_CALPAG | RES_DAQ                           # a wrong key locks everything again


def test_protection_needs_a_key_and_says_where_to_put_it(monkeypatch, tmp_path):
    monkeypatch.delenv("HIL_XCP_KEY", raising=False)
    monkeypatch.delenv("HIL_XCP_KEY_FILE", raising=False)
    image = MemoryImage({"controller": BrakingNMPCConfig(), "backup": BackupConfig()})
    with pytest.raises(XcpKeyError, match=r"\$HIL_XCP_KEY_FILE names a key file \(`hil key new FILE`"):
        XcpSlave(image, XcpConfig())
    monkeypatch.setenv("HIL_XCP_KEY_FILE", str(tmp_path / "missing.key"))
    with pytest.raises(XcpKeyError, match="missing.key: No such file"):
        required_key(None)
    (tmp_path / "short.key").write_text("abcd\n")
    monkeypatch.setenv("HIL_XCP_KEY_FILE", str(tmp_path / "short.key"))
    with pytest.raises(XcpKeyError, match="short.key: 16-bit key, expected 128 bits"):
        required_key(None)
    unprotected = XcpSlave(image, XcpConfig(protected=False))
    assert unprotected.request(bytes([CMD["CONNECT"], 0]))[0] == 0xFF
    assert unprotected.request(bytes([CMD["GET_STATUS"]]))[2] == 0       # nothing locked


def test_hil_run_xcp_without_a_key_is_refused_in_one_line(monkeypatch, capsys):
    from hil_runtime.cli import main
    monkeypatch.delenv("HIL_XCP_KEY", raising=False)
    monkeypatch.delenv("HIL_XCP_KEY_FILE", raising=False)
    assert main(["run", "mu_step", "--xcp", "-i", "virtual", "-c", "nobody"]) != 0
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "XCP is protected (seed & key) and no key is set" in err[0]
    assert "--xcp-unprotected" in err[0]


def test_the_a2l_states_the_protection_and_holds_no_key():
    from hil_runtime.xcp.a2l import a2l_text
    from hil_runtime.xcp.image import measurement_entries
    text = a2l_text("pre_nmpc", calibration_entries(calibration_groups("pre_nmpc")), measurement_entries(), XCP)
    assert 'SEED_AND_KEY_EXTERNAL_FUNCTION "hil_xcp_hmac_sha256"' in text
    assert "OPTIONAL_CMD GET_SEED" in text and "OPTIONAL_CMD UNLOCK" in text
    assert "XCP_WRITE_ACCESS_DONT_CARE /end PAGE" not in text
    assert KEY.hex() not in text.lower()
    open_text = a2l_text("pre_nmpc", [], measurement_entries(), XcpConfig(protected=False))
    assert "SEED_AND_KEY_EXTERNAL_FUNCTION \"" not in open_text
