"""Live calibration and measurement over XCP on CAN: pyXCP (unmodified, from PyPI) as the master
over a python-can virtual bus, against the slave inside a running lockstep runtime. The slave is
protected (seed & key); the masters unlock with pyXCP's own hook (``seed_n_key_function``)."""
from __future__ import annotations

import itertools
import logging
import struct
import time
import zlib

import numpy as np
import pytest
from pyxcp.config import create_application_from_config
from pyxcp.master import Master
from pyxcp.types import XcpResponseError

from hil_runtime.config.scenario import load_scenario
from hil_runtime.plan import RunOptions, resolve
from hil_runtime.harness.lockstep import run_lockstep
from hil_runtime.xcp import XcpConfig
from hil_runtime.xcp.image import CAL_BASE, MEAS_BASE, MemoryImage, calibration_entries, measurement_entries
from hil_runtime.xcp.protection import hmac_key
from hil_runtime.xcp.slave import XcpSlave
from hil_runtime.control.braking import BrakingNMPCConfig
from hil_runtime.runtime.calibration import calibration_groups
from hil_runtime.safety.backup import BackupConfig

XCP = XcpConfig(enabled=True)
KEY = bytes(range(100, 116))               # the XCP secret of these runs (RunOptions.xcp_key)
_channels = itertools.count()
K = 80                                     # the tick after which the master writes


def master(channel: str, policy=None, key: bytes | None = KEY) -> Master:
    """A plain pyXCP master; with ``key``, pyXCP's seed-and-key hook computes the UNLOCK keys."""
    general = {"disable_error_handling": True}
    if key is not None:
        general["seed_n_key_function"] = hmac_key(key)
    app = create_application_from_config(
        {"Transport": {"CAN": {"interface": "virtual", "channel": channel, "can_id_master": XCP.request_id,
                               "can_id_slave": XCP.response_id}},
         "General": general}, log_level=logging.WARNING)
    return Master("can", config=app, policy=policy)


def address(name: str, controller: str = "dt_nmpc") -> int:
    entries = {e.name: e.address for e in [*calibration_entries(calibration_groups(controller)),
                                           *measurement_entries()]}
    return entries[name]


def compared(trace: dict) -> dict:
    """The trace without wall-clock columns (solver time differs between any two runs)."""
    return {k: v for k, v in trace.items() if "solve_time" not in k and "wall" not in k}


def differs(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    same = a == b
    if a.dtype.kind == "f":
        same |= np.isnan(a) & np.isnan(b)
    return ~same


def assert_same(a, b):
    for ta, tb in ((a.runtime, b.runtime), (a.truth, b.truth)):
        ca, cb = compared(ta), compared(tb)
        assert ca.keys() == cb.keys()
        for k in ca:
            assert np.array_equal(ca[k], cb[k], equal_nan=True), k


@pytest.fixture(scope="module")
def u_turn():
    return load_scenario("u_turn", duration_s=2.5)


@pytest.fixture(scope="module")
def calibrated_by_xcp(u_turn, tmp_path_factory):
    """dt_nmpc configured with alpha_R,max = 9 deg; after tick K the master reads it, writes 3 deg and
    tries 45 deg (out of range)."""
    seen = {}
    channel = f"xcp-test-{next(_channels)}"

    def act(k: int, node) -> None:
        if k != K:
            return
        a = address("alpha_R_max_deg")
        with master(channel) as x:
            x.connect()
            x.getCommModeInfo()
            x.cond_unlock()                            # CAL/PAG and DAQ: GET_SEED, UNLOCK
            seen["id"] = x.identifier(1)
            x.setMta(a)
            seen["before"] = struct.unpack("<d", x.fetch(8))[0]
            x.push(a, 0, struct.pack("<d", 3.0))
            with pytest.raises(XcpResponseError) as refused:
                x.push(a, 0, struct.pack("<d", 45.0))
            seen["refused"] = str(refused.value)
            x.setMta(a)
            seen["after"] = struct.unpack("<d", x.fetch(8))[0]
            n = 8 * len(calibration_entries(calibration_groups("dt_nmpc")))
            x.setMta(CAL_BASE)
            seen["checksum"] = x.buildChecksum(n).checksum
            x.setMta(CAL_BASE)
            seen["page"] = x.fetch(n)
            x.disconnect()

    run = run_lockstep(resolve(u_turn, "dt_nmpc", cli_overrides={"alpha_R_max_deg": 9.0}),
                       tmp_path_factory.mktemp("xcp"), RunOptions(xcp=XCP, xcp_key=KEY, channel=channel),
                       between_ticks=act)
    return run, seen


def test_master_reads_and_writes_alpha_R_max_of_a_running_dt_nmpc(calibrated_by_xcp):
    run, seen = calibrated_by_xcp
    assert seen["id"] == "hil_runtime dt_nmpc"
    assert seen["before"] == 9.0 and seen["after"] == 3.0
    assert "ERR_OUT_OF_RANGE" in seen["refused"]                  # the XCP error code of the refused write
    assert seen["checksum"] == zlib.crc32(seen["page"])           # BUILD_CHECKSUM: CRC32 of the page uploaded
    cal = run.summary["runtime"]["calibration"]
    assert cal["xcp"]["refused_writes"] == 1
    assert cal["values"]["alpha_R_max_deg"] == 3.0
    # taken at the next tick boundary, and only once
    assert cal["changes"] == [[pytest.approx((K + 1) * run.scenario.tick_s), "alpha_R_max_deg", 9.0, 3.0]]
    assert any("calibration: alpha_R_max_deg 9 -> 3 deg" in e[2] for e in run.summary["runtime"]["events"])


def test_xcp_change_equals_a_configured_change_at_that_tick(calibrated_by_xcp, u_turn, tmp_path):
    """Determinism survives live calibration: the XCP write equals a scheduled one at tick K + 1, and
    differs from the run without the change only from tick K + 1 on."""
    run, _ = calibrated_by_xcp
    scheduled = run_lockstep(resolve(u_turn, "dt_nmpc", cli_overrides={"alpha_R_max_deg": 9.0}), tmp_path / "s",
                             RunOptions(cal_schedule={K + 1: {"alpha_R_max_deg": 3.0}}))
    assert_same(run, scheduled)
    unchanged = run_lockstep(resolve(u_turn, "dt_nmpc", cli_overrides={"alpha_R_max_deg": 9.0}), tmp_path / "u")
    cols = [k for k, v in compared(run.runtime).items() if v.ndim == 1]
    first = min(int(np.argmax(differs(run.runtime[k], unchanged.runtime[k]))) for k in cols
                if differs(run.runtime[k], unchanged.runtime[k]).any())
    assert first == K + 1          # the tick after the write is the first that differs


class DaqCollector:
    """A pyXCP frame-acquisition policy that keeps the DAQ packets (DTOs) it is fed."""

    def __init__(self):
        self.dtos: list[bytes] = []

    def feed(self, category, counter, timestamp, payload):
        if getattr(category, "name", str(category)).endswith("DAQ"):
            self.dtos.append(bytes(payload))

    def finalize(self):
        pass


def test_daq_delivers_the_estimated_speed_every_control_tick_for_2_s(tmp_path):
    sc = load_scenario("mu_step", duration_s=2.5)
    channel = f"xcp-daq-{next(_channels)}"
    collector = DaqCollector()
    state = {}

    last = round(sc.duration_s / sc.tick_s) - 1

    def act(k: int, node) -> None:
        if k == 0:
            x = state["x"] = master(channel, policy=collector)
            x.__enter__()
            x.connect()
            x.getCommModeInfo()
            x.cond_unlock("daq")
            x.freeDaq()
            x.allocDaq(1)
            x.allocOdt(0, 2)
            x.allocOdtEntry(0, 0, 1)
            x.allocOdtEntry(0, 1, 1)
            x.setDaqPtr(0, 0, 0)
            x.writeDaq(0xFF, 4, 0, address("tick_index", "passive"))
            x.setDaqPtr(0, 1, 0)
            x.writeDaq(0xFF, 4, 0, address("est_speed_mps", "passive"))
            x.setDaqListMode(0x00, 0, 0, 1, 0)
            x.startStopDaqList(2, 0)           # select
            x.startStopSynch(1)                # start selected
        elif k == last:                        # still running: every DTO sent; stop and disconnect
            deadline = time.monotonic() + 5.0
            while len(collector.dtos) < 2 * last and time.monotonic() < deadline:
                time.sleep(0.02)
            x = state["x"]
            x.startStopSynch(0)
            x.disconnect()
            x.__exit__(None, None, None)

    run = run_lockstep(resolve(sc, "passive"), tmp_path / "daq", RunOptions(xcp=XCP, xcp_key=KEY, channel=channel),
                       between_ticks=act)
    ticks = [struct.unpack("<f", d[1:5])[0] for d in collector.dtos if d[0] == 0]
    speeds = [struct.unpack("<f", d[1:5])[0] for d in collector.dtos if d[0] == 1]
    n = last                                           # every tick after the one that started DAQ
    assert n * sc.tick_s >= 2.0
    assert ticks == [float(k) for k in range(1, n + 1)]  # one ODT per tick, none lost
    assert len(speeds) == n
    est = run.runtime["speed_mps"]
    assert np.array_equal(np.float32(speeds), est[1:n + 1].astype(np.float32))
    x = run.summary["runtime"]["calibration"]["xcp"]
    assert x["dto_frames"] == 2 * n
    # peak: 2 DTOs of 5 bytes (105 bit worst case) per 10 ms tick = 21 kbit/s = 4.2 % of 500 kbit/s
    assert x["dto_bus_load_peak"] == pytest.approx(2 * 105 / 0.01 / 500_000)
    assert x["dto_bus_load_mean"] < x["dto_bus_load_peak"]         # the tick that started DAQ sent none


def image():
    return MemoryImage({"controller": BrakingNMPCConfig(), "backup": BackupConfig()})


def test_slave_error_packets():
    s = XcpSlave(image(), XcpConfig(protected=False))
    assert s.request(bytes([0xF5, 4])) is None                      # not connected: silent
    assert s.request(bytes([0xFF, 0]))[0] == 0xFF
    assert s.request(bytes([0xC8])) == bytes([0xFE, 0x20])          # unknown command: ERR_CMD_UNKNOWN
    assert s.request(bytes([0xFC])) == bytes([0xFE, 0x00])          # SYNCH: ERR_CMD_SYNCH
    assert s.request(bytes([0xF4, 4, 0, 0]) + struct.pack("<I", 0x0009_0000)) == bytes([0xFE, 0x24])  # no memory
    # measurements are read-only
    assert s.request(bytes([0xF6, 0, 0, 0]) + struct.pack("<I", MEAS_BASE)) == bytes([0xFF])
    assert s.request(bytes([0xF0, 4, 0, 0, 0, 0])) == bytes([0xFE, 0x23])
    # an ODT's entries must fit one DTO (7 bytes)
    for cmd in ([0xD5, 0, 1, 0], [0xD4, 0, 0, 0, 1], [0xD3, 0, 0, 0, 0, 2], [0xE2, 0, 0, 0, 0, 0]):
        assert s.request(bytes(cmd)) == bytes([0xFF])
    assert s.request(bytes([0xE1, 0xFF, 4, 0]) + struct.pack("<I", MEAS_BASE)) == bytes([0xFF])
    assert s.request(bytes([0xE1, 0xFF, 4, 0]) + struct.pack("<I", MEAS_BASE + 4)) == bytes([0xFE, 0x2A])


def test_a_write_stages_whole_values_only():
    im = image()
    a = next(e.address for e in im.cal if e.name == "alpha_R_max_deg")
    raw = struct.pack("<d", 4.5)
    with pytest.raises(ValueError, match="not whole calibration values"):
        im.write(a, raw[:6])
    assert im.take_staged() == {} and im.value("alpha_R_max_deg") == 6.0
    assert im.write(a, raw) == ["alpha_R_max_deg"]
    assert im.take_staged() == {"alpha_R_max_deg": 4.5}
    with pytest.raises(ValueError, match=r"alpha_R_max_deg = 45 deg: outside \[0.5, 29.5\] deg"):
        im.stage("alpha_R_max_deg", 45.0)
    assert im.value("alpha_R_max_deg") == 4.5                       # the refused value reverted
    with pytest.raises(ValueError, match="no_such: not a calibration value"):
        im.stage("no_such", 1.0)


def test_hil_cal_sets_and_gets_over_the_bus_and_refuses_out_of_range(u_turn, tmp_path, capsys, monkeypatch):
    """`hil cal` (pyXCP underneath, unlocking with the key of $HIL_XCP_KEY_FILE) against a running
    dt_nmpc: set, get, watch, a refused set."""
    from hil_runtime.cli import main
    from hil_runtime.xcp.protection import key_from_environment
    assert main(["key", "new", str(tmp_path / "xcp.key")]) == 0           # the `hil key new` format
    monkeypatch.setenv("HIL_XCP_KEY_FILE", str(tmp_path / "xcp.key"))
    key = key_from_environment()
    channel = f"xcp-cli-{next(_channels)}"
    codes = {}
    bus = ["-i", "virtual", "-c", channel, "--controller", "dt_nmpc"]

    def act(k: int, node) -> None:
        if k == 20:
            codes["set"] = main(["cal", "set", "alpha_R_max_deg", "4.5", *bus])
            codes["bad"] = main(["cal", "set", "alpha_R_max_deg", "40", *bus])
        if k == 30:
            codes["get"] = main(["cal", "get", "alpha_R_max_deg", "est_speed_mps", *bus])
            codes["watch"] = main(["cal", "watch", "tick_index", "--count", "2", "--period-s", "0", *bus])

    sc = load_scenario("u_turn", duration_s=0.4)
    run = run_lockstep(resolve(sc, "dt_nmpc"), tmp_path / "r", RunOptions(xcp=XCP, xcp_key=key, channel=channel),
                       between_ticks=act)
    cap = capsys.readouterr()
    out = cap.out
    assert codes == {"set": 0, "bad": 1, "get": 0, "watch": 0}, cap.out + cap.err
    assert "alpha_R_max_deg = 4.5 deg (taken at the runtime's next tick)" in out
    assert "refused by the slave: ERR_OUT_OF_RANGE (range [0.5, 29.5] deg)" in out
    assert "alpha_R_max_deg = 4.5 deg" in out.split("refused")[1]
    speed = float(np.float32(run.runtime["speed_mps"][30]))
    assert f"est_speed_mps = {speed:g} m/s" in out
    assert out.count("tick_index=30") == 2                    # the run waits between ticks: the same tick
    assert run.summary["runtime"]["calibration"]["changes"][0][1:] == ["alpha_R_max_deg", 6.0, 4.5]


def test_demo_takes_a_calibration_file_and_saves_the_values_it_ended_with(tmp_path, capsys):
    from hil_runtime.cli import main
    cal = tmp_path / "in.cal.yaml"
    cal.write_text("alpha_R_max_deg: 3.5\nbackup_grip_margin: 0.7\n")
    out = tmp_path / "run"
    assert main(["demo", "u_turn", "--controller", "dt_nmpc", "--duration-s", "0.3", "--rerun", "off",
                 "--no-baseline", "--out", str(out), "--cal", str(cal), "--save-cal", str(tmp_path / "end.yaml")]) == 0
    import json
    changes = json.loads((out / "summary.json").read_text())["runtime"]["calibration"]["changes"]
    assert sorted(c[1:] for c in changes) == [["alpha_R_max_deg", 6.0, 3.5], ["backup_grip_margin", 0.8, 0.7]]
    assert {c[0] for c in changes} == {0.0}                       # both at the first tick
    saved = (tmp_path / "end.yaml").read_text()
    assert "alpha_R_max_deg: 3.5    # [deg]" in saved and "backup_grip_margin: 0.7" in saved
    assert "safety_factor: 0.8" in saved                           # every value, not only the changed ones
    # the saved file loads again and gives the same start
    assert main(["demo", "u_turn", "--controller", "dt_nmpc", "--duration-s", "0.3", "--rerun", "off",
                 "--no-baseline", "--out", str(tmp_path / "again"), "--cal", str(tmp_path / "end.yaml")]) == 0
    again = json.loads((tmp_path / "again" / "summary.json").read_text())["runtime"]["calibration"]["values"]
    assert again == json.loads((out / "summary.json").read_text())["runtime"]["calibration"]["values"]
    capsys.readouterr()


@pytest.mark.parametrize("text, message", [
    ("alpha_R_max: 3\n", "in.cal.yaml: alpha_R_max: alpha_R_max: not a calibration value of this controller"),
    ("alpha_R_max_deg: 45\n", r"in.cal.yaml: alpha_R_max_deg: alpha_R_max_deg = 45 deg: outside \[0.5, 29.5\] deg"),
    ("alpha_R_max_deg: fast\n", "in.cal.yaml: alpha_R_max_deg: could not convert"),
])
def test_a_bad_calibration_file_is_refused_naming_file_and_key(tmp_path, text, message):
    from hil_runtime.config.loader import ConfigError
    from hil_runtime.runtime.calibration import Calibration

    class Holder:
        cfg = BrakingNMPCConfig()

    (tmp_path / "in.cal.yaml").write_text(text)
    with pytest.raises(ConfigError, match=message):
        Calibration({"controller": Holder()}).stage_file(tmp_path / "in.cal.yaml")


@pytest.mark.parametrize("section, key, message", [
    ("{request_id: 0x100, response_id: 0x7F1}", "xcp.request_id", "0x100 is message"),
    ("{request_id: 0x900, response_id: 0x7F1}", "xcp.request_id", "expected an 11-bit CAN ID"),
    ("{request_id: 0x7F1, response_id: 0x7F1}", "xcp.response_id", "must differ from xcp.request_id"),
    ("{enabled: true}", "xcp.enabled", "not a map key"),
    ("{protected: false}", "xcp.protected", "not a map key: `hil run --xcp-unprotected`"),
])
def test_the_maps_xcp_ids_are_checked_against_its_dbc(tmp_path, section, key, message):
    from hil_runtime.config.loader import ConfigError
    from hil_runtime.interface import load_interface
    from hil_runtime.paths import dbc_dir, resolve_config
    src = resolve_config("hil_vehicle", "interfaces").read_text()
    text = src[:src.index("\nxcp:")] + f"\nxcp: {section}\n"
    m = tmp_path / "m.yaml"
    m.write_text(text.replace("dbc: hil_vehicle.dbc", f"dbc: {dbc_dir() / 'hil_vehicle.dbc'}"))
    with pytest.raises(ConfigError, match=f"m.yaml: {key}: .*{message}"):
        load_interface(m)
