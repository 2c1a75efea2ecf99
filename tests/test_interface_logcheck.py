"""`hil interface check MAP --log FILE`: a recorded bus log checked against an interface map.

The logs are real: a lockstep run with the Tesla map writes its bus log through python-can, and the
variants (foreign IDs, swapped frames, a value that means "no value") are written with python-can's own
writers; checksums are opendbc's and cantools'. No mocks.
"""
from __future__ import annotations

import re
import shutil
from pathlib import Path

import can
import pytest
import yaml
from cantools.autosar.end_to_end import compute_profile2_crc

from hil_runtime.canio.secoc import run_key_beside
from hil_runtime.cli import main
from hil_runtime.config.scenario import load_scenario
from hil_runtime.config.vehicle import load_vehicle
from hil_runtime.interface import vehicle_interface
from hil_runtime.interface.logcheck import (check_log, counter_finding, cycle_check, iter_log, length_finding,
                                            median_periods)
from hil_runtime.paths import dbc_dir, resolve_config
from hil_runtime.plan import resolve
from hil_runtime.harness.lockstep import run_lockstep

pytest.importorskip("opendbc")
TESLA = "tesla_model3"


@pytest.fixture(scope="module")
def tesla_log(tmp_path_factory) -> Path:
    """A 1 s passive run on the Tesla map: its bus.log (python-can candump) and v2x_key.hex beside it."""
    out = tmp_path_factory.mktemp("tesla_run")
    run_lockstep(resolve(load_scenario("mu_step", duration_s=1.0), "passive", interface=TESLA), out)
    return out / "bus.log"


@pytest.fixture(scope="module")
def tesla():
    """The Tesla map resolved for the scenario's vehicle (TELL EV)."""
    return vehicle_interface(TESLA, None, load_vehicle(resolve_config("tell_ev", "vehicles")))


def _frames(path) -> list[can.Message]:
    return list(can.LogReader(str(path)))


def _write_log(path: Path, frames) -> Path:
    with can.Logger(str(path)) as writer:
        for m in frames:
            writer.on_message_received(m)
    return path


def _tesla_map_copy(tmp_path: Path, edit) -> Path:
    """The Tesla map's YAML, edited by ``edit(raw)``, in tmp_path; its DBCs stay the real files."""
    raw = yaml.safe_load(resolve_config(TESLA, "interfaces").read_text())
    raw["dbc"] = ["opendbc:tesla_model3_party.dbc", str(dbc_dir() / "tesla_model3_party_hil_addon.dbc")]
    edit(raw)
    path = tmp_path / "tesla_copy.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return path


def _check(capsys, *argv) -> tuple[int, dict[str, str], str]:
    """(exit code, message name -> its report line, the whole output) of `hil interface check ...`."""
    code = main(["interface", "check", *map(str, argv)])
    captured = capsys.readouterr()
    lines = {}
    for line in captured.out.splitlines():
        parts = line.split()
        if len(parts) > 2 and re.fullmatch(r"0x[0-9A-F]+", parts[1]):
            lines[parts[2]] = line
    return code, lines, captured.out + captured.err


def _first(frames, frame_id: int) -> tuple[int, can.Message]:
    """(1-based position in the log, frame) of the first frame with ``frame_id``."""
    return next((i, m) for i, m in enumerate(frames, 1) if m.arbitration_id == frame_id)


# ---------------------------------------------------------------------------- 1. the good log
def test_a_log_of_the_tesla_map_passes_with_every_checksum_verified(tesla_log, tesla, capsys):
    code, lines, out = _check(capsys, TESLA, "--log", tesla_log)
    assert code == 0, out
    assert set(lines) == set(tesla.messages)
    for name, m in tesla.messages.items():
        assert " ok [" in lines[name], lines[name]
        if m.protection.kind == "tesla":
            assert "tesla checksum" in lines[name] and f"counter mod {m.protection.counter_modulo}" in lines[name]
    assert "SecOC MAC" in lines["HIL_v2xFrictionPatch"]            # the run's key lies beside the log
    assert "other traffic: 0 frames of 0 IDs" in out
    assert "\nverdict: ok: all 16 mapped messages in the log pass\n" in out
    report = check_log(tesla, iter_log(tesla_log), run_key_beside(tesla_log))
    assert report.passed
    assert all(r.present and r.ok == r.frames and not r.failed for r in report.messages)


# ---------------------------------------------------------------------------- 2. a wrong protection
def test_a_wrong_protection_fails_naming_the_first_frame_and_both_checksums(tesla_log, tesla, tmp_path, capsys):
    def profile2(raw):
        raw["inputs"]["DI_torque"]["protection"] = {"kind": "e2e_profile2", "counter": "DI_torqueCounter",
                                                    "crc": "DI_torqueChecksum", "data_id": 0}
    code, lines, out = _check(capsys, _tesla_map_copy(tmp_path, profile2), "--log", tesla_log)
    assert code == 1, out
    index, frame = _first(_frames(tesla_log), tesla.messages["DI_torque"].frame_id)
    expected, found = compute_profile2_crc(bytes(frame.data), 0), frame.data[0]
    line = lines["DI_torque"]
    assert "FAILED E2E CRC x100" in line
    assert f"first: bus.log frame {index} at t = {frame.timestamp:.6f} s: " \
           f"E2E CRC expected 0x{expected:02X} found 0x{found:02X}" in line
    assert all(" ok [" in text for name, text in lines.items() if name != "DI_torque")
    assert "verdict: FAILED: 1 of 16 mapped messages in the log (DI_torque)" in out


# ---------------------------------------------------------------------------- 3. other traffic
def test_foreign_ids_count_as_other_traffic_and_an_absent_message_is_no_failure(tesla_log, tesla, tmp_path, capsys):
    gnss = tesla.messages["HIL_gnssPosition"].frame_id
    frames = []
    for m in _frames(tesla_log):
        if m.arbitration_id == gnss:
            continue                                   # a mapped message that is not in this log
        frames.append(m)
        if m.arbitration_id == tesla.tick.frame_id:    # per tick: an unmapped DBC message and an unknown ID
            frames += [can.Message(timestamp=m.timestamp, arbitration_id=i, data=bytes(3), is_extended_id=False)
                       for i in (0x249, 0x7E0)]
    log = _write_log(tmp_path / "mixed.asc", frames)   # another python-can format
    shutil.copy(tesla_log.parent / "v2x_key.hex", tmp_path)
    code, lines, out = _check(capsys, TESLA, "--log", log)
    assert code == 0, out
    assert "other traffic: 200 frames of 2 IDs (0x249, 0x7E0)" in out
    assert lines["HIL_gnssPosition"].endswith("not in the log")
    assert "verdict: ok: all 15 mapped messages in the log pass, 1 not in the log" in out


# ---------------------------------------------------------------------------- 4. cycle times
def test_a_cycle_time_off_by_two_is_a_finding(tesla_log, tmp_path, capsys):
    def halve(raw):
        raw["inputs"]["DI_systemStatus"]["cycle_s"] = 0.01          # the log sends it every 20 ms
    code, lines, out = _check(capsys, _tesla_map_copy(tmp_path, halve), "--log", tesla_log)
    assert code == 1, out
    assert "FAILED cycle 20.0 ms in the log vs 10 ms in the map (+100 %)" in lines["DI_systemStatus"]
    assert cycle_check([0.0, 0.01, 0.02], 0.01, event=False).finding is None
    assert cycle_check([0.0, 0.012, 0.024], 0.01, event=False).finding is None          # 20 % is tolerated
    assert "-50 %" in cycle_check([0.0, 0.01, 0.02], 0.02, event=False).finding
    assert cycle_check([0.0, 0.5, 3.0], None, event=True).finding is None                # event frames are exempt


def test_a_cyclic_input_with_a_timeout_but_no_cycle_time_is_a_finding(tesla_log, tmp_path, capsys):
    def no_cycle(raw):
        entry = raw["inputs"]["ESP_wheelSpeeds"]
        del entry["cycle_s"]
        entry["timeout_s"] = 0.05                      # loads: the DBC has no GenMsgCycleTime for it
    code, lines, out = _check(capsys, _tesla_map_copy(tmp_path, no_cycle), "--log", tesla_log)
    assert code == 1, out
    assert "FAILED cyclic (10.0 ms in the log) but no cycle time in the DBC or the map" in lines["ESP_wheelSpeeds"]


def test_write_cycles_fills_a_missing_cycle_time_from_the_log(tesla_log, tmp_path, capsys):
    def no_cycle(raw):
        del raw["inputs"]["ESP_wheelSpeeds"]["cycle_s"]           # neither the map nor the DBC has one now
    path = _tesla_map_copy(tmp_path, no_cycle)
    code, _, out = _check(capsys, path, "--log", tesla_log)
    assert code == 2 and "inputs.ESP_wheelSpeeds.cycle_s" in out     # cannot load: a config error
    written = tmp_path / "out" / "filled.yaml"
    code, lines, out = _check(capsys, path, "--log", tesla_log, "--write-cycles", written)
    assert code == 0, out
    assert f"{written}: inputs.ESP_wheelSpeeds.cycle_s = 0.01 (median period of {tesla_log}" in out
    iface = vehicle_interface(written, None, load_vehicle(resolve_config("tell_ev", "vehicles")))
    period = median_periods(iter_log(tesla_log))[iface.messages["ESP_wheelSpeeds"].frame_id]
    assert iface.messages["ESP_wheelSpeeds"].cycle_s == round(period, 3) == 0.01
    assert "10.0 ms (map 10 ms)" in lines["ESP_wheelSpeeds"]
    assert list(yaml.safe_load(written.read_text())["inputs"]["ESP_wheelSpeeds"])[0] == "cycle_s"


def test_write_cycles_needs_a_log(capsys):
    code, _, out = _check(capsys, TESLA, "--write-cycles", "x.yaml")
    assert code == 2 and "--write-cycles: needs --log FILE" in out


# ---------------------------------------------------------------------------- 5. counters and values
def test_two_swapped_frames_are_a_counter_finding(tesla_log, tesla, tmp_path, capsys):
    m = tesla.messages["ESP_wheelSpeeds"]
    frames = _frames(tesla_log)
    at = [i for i, f in enumerate(frames) if f.arbitration_id == m.frame_id][10:12]
    a, b = frames[at[0]], frames[at[1]]
    a.data, b.data = b.data, a.data                   # the 11th and 12th frame arrive in each other's place
    log = _write_log(tmp_path / "swapped.log", frames)
    code, lines, out = _check(capsys, TESLA, "--log", log)
    assert code == 1, out
    read = m.protection.counter_reader()
    first = f"first: swapped.log frame {at[0] + 1} at t = {a.timestamp:.6f} s: counter jump: {read(a.data)} after " \
            f"{(read(a.data) - 2) % 16} (step 2, expected 1)"
    assert "FAILED counter x3" in lines["ESP_wheelSpeeds"] and first in lines["ESP_wheelSpeeds"]
    assert all(" ok [" in text for name, text in lines.items() if name != "ESP_wheelSpeeds")
    result = {r.name: r for r in check_log(tesla, _frames(log)).messages}["ESP_wheelSpeeds"]
    assert result.failed == {"counter": 3} and result.ok == result.frames - 3


def test_counter_steps_other_than_one_are_named():
    assert counter_finding(5, 4, 16) is None and counter_finding(0, 15, 16) is None
    assert counter_finding(4, 4, 16).detail == "repeat: 4 again"
    assert counter_finding(3, 4, 16).detail == "jump: 3 after 4 (step 15, expected 1)"
    assert counter_finding(7, None, 16) is None


def test_a_value_that_means_no_value_and_a_short_frame_are_findings(tesla_log, tesla, tmp_path):
    m = tesla.messages["DI_torque"]
    frames = _frames(tesla_log)
    i, frame = _first(frames, m.frame_id)
    values = m.spec.message.decode(bytes(frame.data), decode_choices=False)
    data = bytearray(m.spec.message.encode({**values, "DI_torqueActual": -8192}, scaling=True, strict=False))
    frame.data = m.protection.seal(data, m.protection.counter_reader()(frame.data))    # a valid checksum again
    j, short = _first(frames, tesla.messages["DI_systemStatus"].frame_id)
    short.data, short.dlc = short.data[:6], 6
    results = {r.name: r for r in check_log(tesla, frames).messages}
    torque = results["DI_torque"]
    assert torque.failed == {"no value": 1}                        # SNA lies outside the range: not reported twice
    assert torque.first.index == i and torque.first.findings[0].detail == "DI_torqueActual = -8192 means no value"
    assert results["DI_systemStatus"].failed == {"length": 1} and results["DI_systemStatus"].first.index == j
    assert length_finding(8, can.Message(data=bytes(8))) is None
    assert length_finding(8, can.Message(is_remote_frame=True, dlc=8)).detail == "remote frame, expected 8 data bytes"
