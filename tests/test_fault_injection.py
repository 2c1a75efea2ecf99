"""Fault injection: each sensor-side fault on real encoded frames over a python-can virtual bus,
determinism, parse errors, the controller wrapper and interface_down (with a stand-in `ip`)."""
import itertools
import math
import os
import stat
import sys
import time

import can
import pytest
from cantools.autosar.end_to_end import check_profile2_crc

from hil_runtime.canio.e2e import crc_cantools
from hil_runtime.config.loader import ConfigError
from hil_runtime.control.base import SOLVER_FALLBACK, SOLVER_OK, ControlInput, ControlOutput
from hil_runtime.estimation.estimate import DriverDemand, Estimate
from hil_runtime.faults.controller import FaultyController
from hil_runtime.faults.inject import (DEFAULT_FOREIGN_IDS, FaultyBus, interface_down, parse_faults,
                                       runtime_side, sim_side)
from hil_runtime.interface import load_interface

IFACE = load_interface()            # the default map of dbc/hil_vehicle.dbc
P = IFACE.protocol
WSF = P["WHEEL_SPEEDS_FRONT"]
TICK = 0.01
_chan = itertools.count()


def parse(*items):
    return parse_faults(list(items), source="faults_test.yaml")


def run_stream(faults, n=400, name="WHEEL_SPEEDS_FRONT", extra_ticks=20):
    """Send frame k (WheelSpeedFL = 0.01 k) at t = k * TICK through a FaultyBus; return (received, bus)."""
    ch = f"faults-{next(_chan)}"
    codec = IFACE.codec()
    with can.Bus(interface="virtual", channel=ch, preserve_timestamps=True) as tx, \
            can.Bus(interface="virtual", channel=ch) as rx:
        fb = FaultyBus(tx, IFACE, faults)
        for k in range(n + extra_ticks):
            t = k * TICK
            fb.on_tick(t)
            if k < n:
                fb.send(codec.encode(name, {"WheelSpeedFL": 0.01 * k, "WheelSpeedFR": 1.0}, timestamp=t))
        got = []
        while (m := rx.recv(0.0)) is not None:
            got.append(m)
    return got, fb


def sensor(frames):
    return [m for m in frames if m.arbitration_id == WSF.frame_id]


def index_of(m):
    """Which frame k this is (from its WheelSpeedFL payload)."""
    return round(WSF.message.decode(bytes(m.data), decode_choices=False)["WheelSpeedFL"] / 0.01)


def in_window(m, lo, hi):
    return lo - 1e-9 <= m.timestamp < hi - 1e-9


def crc_ok(m):
    return check_profile2_crc(bytes(m.data), WSF.e2e_data_id)


def binomial_bounds(n, p, tail=1e-6):
    """Smallest/largest k with P(X < k) and P(X > k) above ``tail``."""
    pmf = [math.comb(n, k) * p ** k * (1 - p) ** (n - k) for k in range(n + 1)]
    cdf = list(itertools.accumulate(pmf))
    lo = next(k for k in range(n + 1) if cdf[k] > tail)
    hi = next(k for k in range(n + 1) if 1 - cdf[k] < tail)
    return lo, hi


def test_no_faults_passes_every_frame_unchanged():
    clean, _ = run_stream(())
    assert len(clean) == 400
    assert [index_of(m) for m in clean] == list(range(400))
    assert all(crc_ok(m) and m.dlc == 8 for m in clean)


def test_drop_rate_within_binomial_bounds_only_inside_the_window():
    faults = parse({"type": "drop", "message": "WHEEL_SPEEDS_FRONT", "start_s": 1.0, "end_s": 3.0,
                    "rate": 0.1, "seed": 3})
    got, fb = run_stream(faults)
    ks = {index_of(m) for m in got}
    lost = set(range(400)) - ks
    assert all(100 <= k < 300 for k in lost)                   # nothing outside [1, 3) s
    lo, hi = binomial_bounds(200, 0.1)
    assert lo <= len(lost) <= hi and len(lost) > 0
    assert fb.stats[0]["dropped"] == len(lost) and fb.stats[0]["seen"] == 200
    for m in got:                                              # the frames that arrive are untouched
        assert crc_ok(m) and (m.data[1] & 0x0F) == index_of(m) % 16


def test_drop_count_limits_the_number_of_frames():
    got, fb = run_stream(parse({"type": "drop", "message": "WHEEL_SPEEDS_FRONT", "rate": 1.0, "start_s": 1.0,
                                "count": 3}))
    assert sorted(set(range(400)) - {index_of(m) for m in got}) == [100, 101, 102]


def test_silence_removes_every_frame_of_the_window():
    got, fb = run_stream(parse({"type": "silence", "message": "WHEEL_SPEEDS_FRONT", "start_s": 1.5, "end_s": 2.0}))
    assert sorted(set(range(400)) - {index_of(m) for m in got}) == list(range(150, 200))
    assert fb.stats[0]["dropped"] == 50


def test_delay_holds_frames_in_order_and_releases_them_on_tick():
    got, fb = run_stream(parse({"type": "delay", "message": "WHEEL_SPEEDS_FRONT", "start_s": 1.0, "end_s": 2.0,
                                "delay_s": 0.05}))
    ks = [index_of(m) for m in got]
    assert ks == list(range(400))                              # nothing lost, nothing overtakes
    for m in got:
        k = index_of(m)
        late = m.timestamp - k * TICK
        if 100 <= k < 200:
            assert late == pytest.approx(0.05)
        elif k < 100 or k >= 205:
            assert late == pytest.approx(0.0)
        else:                                                  # queued behind the last delayed frame
            assert late == pytest.approx(1.99 + 0.05 - k * TICK)
        assert m.dlc == len(m.data) == 8 and not m.is_extended_id and crc_ok(m)
    assert fb.stats[0]["delayed"] == 100


def test_one_duplicated_frame():
    got, fb = run_stream(parse({"type": "duplicate", "message": "WHEEL_SPEEDS_FRONT", "start_s": 2.0,
                                "count": 1}))
    ks = [index_of(m) for m in got]
    assert len(got) == 401 and ks.count(200) == 2 and ks[200] == ks[201] == 200
    assert bytes(got[200].data) == bytes(got[201].data)        # same counter: the receiver sees REPEATED
    assert got[201].dlc == 8 and not got[201].is_extended_id
    assert fb.stats[0]["duplicated"] == 1


def test_stale_payload_freezes_values_with_live_counter_and_crc():
    got, _ = run_stream(parse({"type": "stale_payload", "message": "WHEEL_SPEEDS_FRONT", "start_s": 1.0,
                               "end_s": 2.0}))
    assert len(got) == 400
    for i, m in enumerate(got):
        assert crc_ok(m)
        assert m.data[1] & 0x0F == i % 16                      # the alive counter keeps counting
        assert index_of(m) == (100 if 100 <= i < 200 else i)  # values stuck at the window's first frame


def test_counter_skip_jumps_once_and_continues():
    got, _ = run_stream(parse({"type": "counter_skip", "message": "WHEEL_SPEEDS_FRONT", "start_s": 1.0, "by": 2}))
    ctr = [m.data[1] & 0x0F for m in got]
    steps = [(b - a) % 16 for a, b in zip(ctr, ctr[1:])]
    assert steps[99] == 3 and all(s == 1 for i, s in enumerate(steps) if i != 99)
    assert all(crc_ok(m) for m in got) and [index_of(m) for m in got] == list(range(400))


def test_counter_freeze_repeats_the_counter_with_a_valid_crc():
    got, _ = run_stream(parse({"type": "counter_freeze", "message": "WHEEL_SPEEDS_FRONT", "start_s": 1.0,
                               "end_s": 1.5}))
    ctr = [m.data[1] & 0x0F for m in got]
    assert set(ctr[100:150]) == {100 % 16}
    assert ctr[150] == (100 + 1) % 16                          # continues from the frozen value
    assert all((b - a) % 16 == 1 for a, b in zip(ctr[150:], ctr[151:]))
    assert all(crc_ok(m) for m in got) and [index_of(m) for m in got] == list(range(400))


def test_crc_corrupt_breaks_the_crc_of_exactly_the_affected_frames():
    got, fb = run_stream(parse({"type": "crc_corrupt", "message": "WHEEL_SPEEDS_FRONT", "start_s": 1.0,
                                "count": 3}))
    bad = [i for i, m in enumerate(got) if not crc_ok(m)]
    assert bad == [100, 101, 102]
    assert all(got[i].data[0] != crc_cantools(bytes(got[i].data), WSF.e2e_data_id) for i in bad)
    assert fb.stats[0]["corrupted"] == 3


def test_wrong_dlc_truncates_inside_the_window():
    got, _ = run_stream(parse({"type": "wrong_dlc", "message": "WHEEL_SPEEDS_FRONT", "start_s": 1.0,
                               "end_s": 1.2}))
    short = [i for i, m in enumerate(got) if m.dlc != 8]
    assert short == list(range(100, 120))
    assert all(got[i].dlc == len(got[i].data) == 5 for i in short)


def test_out_of_range_value_with_valid_crc_and_counter():
    got, _ = run_stream(parse({"type": "out_of_range", "message": "WHEEL_SPEEDS_FRONT", "signal": "WheelSpeedFL",
                               "start_s": 1.0, "end_s": 1.1}))
    sig = next(s for s in WSF.signals if s.name == "WheelSpeedFL")
    for i, m in enumerate(got):
        v = WSF.message.decode(bytes(m.data), decode_choices=False)["WheelSpeedFL"]
        assert crc_ok(m) and m.data[1] & 0x0F == i % 16
        if 100 <= i < 110:
            assert v == pytest.approx(327.67) and v > sig.maximum
        else:
            assert sig.minimum <= v <= sig.maximum


def test_foreign_traffic_at_the_configured_rate_with_ids_not_in_the_dbc():
    got, fb = run_stream(parse({"type": "foreign_traffic", "frames_per_s": 1000, "start_s": 1.0, "end_s": 2.0}))
    foreign = [m for m in got if m.arbitration_id not in P.by_id]
    assert len(foreign) == 1000 == fb.stats[0]["injected"]
    assert {m.arbitration_id for m in foreign} == set(DEFAULT_FOREIGN_IDS)
    assert all(in_window(m, 1.0, 2.0 + TICK) for m in foreign)
    assert all(m.dlc == len(m.data) == 8 and not m.is_extended_id and not m.is_error_frame for m in foreign)
    assert len(sensor(got)) == 400


def test_error_frames_are_flagged():
    got, fb = run_stream(parse({"type": "error_frames", "frames_per_s": 50}))
    err = [m for m in got if m.is_error_frame]
    assert len(err) == int(50 * (419 * TICK) + 1e-9) == fb.stats[0]["injected"]
    assert len(got) - len(err) == 400


def test_request_drop_on_frames_the_sim_receives():
    faults = parse({"type": "request_drop", "message": "MOTOR_TORQUE_REQUEST", "rate": 0.5, "seed": 1,
                    "start_s": 1.0, "end_s": 2.0})
    ch = f"faults-{next(_chan)}"
    codec = IFACE.codec()
    kept = []
    with can.Bus(interface="virtual", channel=ch) as sim_bus, can.Bus(interface="virtual", channel=ch) as rt_bus:
        fb = FaultyBus(sim_bus, IFACE, faults)
        for k in range(300):
            fb.on_tick(k * TICK)
            rt_bus.send(codec.encode("MOTOR_TORQUE_REQUEST", {"TorqueRequestActive": 1, "TorqueRequest": 0.1 * k}))
            rt_bus.send(codec.encode("RUNTIME_ACK", {"TickIndex": k, "AckStatus": 1, "FramesReceived": 0}))
            while (m := fb.recv(0.0)) is not None:
                kept.append((k, m.arbitration_id))
    torque = [k for k, aid in kept if aid == P["MOTOR_TORQUE_REQUEST"].frame_id]
    lost = set(range(300)) - set(torque)
    assert all(100 <= k < 200 for k in lost)
    lo, hi = binomial_bounds(100, 0.5)
    assert lo <= len(lost) <= hi and fb.stats[0]["dropped"] == len(lost)
    assert sum(aid == P["RUNTIME_ACK"].frame_id for _, aid in kept) == 300


def test_two_identical_runs_give_identical_frames():
    faults = parse({"type": "drop", "message": "WHEEL_SPEEDS_FRONT", "rate": 0.3, "seed": 7, "start_s": 0.5},
                   {"type": "delay", "message": "WHEEL_SPEEDS_FRONT", "delay_s": 0.03, "start_s": 1.0, "end_s": 1.5},
                   {"type": "duplicate", "message": "WHEEL_SPEEDS_FRONT", "copies": 2, "start_s": 2.0, "end_s": 2.2},
                   {"type": "crc_corrupt", "message": "WHEEL_SPEEDS_FRONT", "start_s": 3.0, "count": 4},
                   {"type": "foreign_traffic", "frames_per_s": 333, "seed": 5},
                   {"type": "error_frames", "frames_per_s": 7})

    def frames():
        got, _ = run_stream(faults)
        return [(m.arbitration_id, bytes(m.data), m.dlc, m.timestamp, m.is_error_frame) for m in got]

    a, b = frames(), frames()
    assert a == b and len(a) > 400

    def kept(seed):
        got, _ = run_stream(parse({"type": "drop", "message": "WHEEL_SPEEDS_FRONT", "rate": 0.3, "seed": seed}))
        return [index_of(m) for m in got]

    assert kept(7) == kept(7) != kept(8)                      # the seed decides, nothing else


# ------------------------------------------------------------------------------------ parsing
@pytest.mark.parametrize("item,key,text", [
    ({"type": "dorp", "message": "WHEEL_SPEEDS_FRONT", "rate": 0.1}, "faults[1].type", "did you mean 'drop'"),
    ({"type": "drop", "message": "WHEEL_SPEED_FRONT", "rate": 0.1}, "faults[1].message",
     "did you mean 'WHEEL_SPEEDS_FRONT'"),
    ({"type": "drop", "message": "WHEEL_SPEEDS_FRONT", "rte": 0.1}, "faults[1].rte", "did you mean 'rate'"),
    ({"type": "silence", "message": "WHEEL_SPEEDS_FRONT", "rate": 0.1}, "faults[1].rate", "not used by type silence"),
    ({"type": "drop", "message": "WHEEL_SPEEDS_FRONT"}, "faults[1].rate", "missing required key"),
    ({"type": "drop", "message": "WHEEL_SPEEDS_FRONT", "rate": 1.5}, "faults[1].rate", "(0, 1]"),
    ({"type": "drop", "message": "WHEEL_SPEEDS_FRONT", "rate": "high"}, "faults[1].rate", "expected a number"),
    ({"type": "silence", "message": "WHEEL_SPEEDS_FRONT", "start_s": 2, "end_s": 1}, "faults[1].end_s", "end_s >"),
    ({"type": "crc_corrupt", "message": "SIM_TICK"}, "faults[1].message", "E2E-protected"),
    ({"type": "drop", "message": "MOTOR_TORQUE_REQUEST", "rate": 0.1}, "faults[1].message", "request_drop"),
    ({"type": "request_drop", "message": "WHEEL_SPEEDS_FRONT", "rate": 0.1}, "faults[1].message", "runtime sends"),
    ({"type": "foreign_traffic", "frames_per_s": 10, "ids": [0x7A0, 0x100]}, "faults[1].ids[1]",
     "WHEEL_SPEEDS_FRONT"),
    ({"type": "out_of_range", "message": "GPS_VELOCITY", "signal": "HDOP"}, "faults[1].raw_value",
     "inside the DBC range"),
    ({"type": "out_of_range", "message": "WHEEL_SPEEDS_FRONT", "signal": "wheelspeedfl"}, "faults[1].signal",
     "did you mean 'WheelSpeedFL'"),
    ({"type": "wrong_dlc", "message": "WHEEL_SPEEDS_FRONT", "dlc": 8}, "faults[1].dlc", "0..7"),
    ({"type": "interface_down", "duration_s": 0.5, "channel": "eth0"}, "faults[1].channel", "vcanN or canN"),
    ({"type": "interface_down", "duration_s": 0.5, "end_s": 3}, "faults[1].end_s", "not used by type"),
])
def test_parse_errors_name_file_key_and_expectation(item, key, text):
    good = {"type": "silence", "message": "WHEEL_SPEEDS_FRONT", "start_s": 1.0, "end_s": 2.0}
    with pytest.raises(ConfigError) as exc:
        parse_faults([good, item], source="runs/x.yaml")
    assert exc.value.source == "runs/x.yaml" and exc.value.path == key
    assert str(exc.value).startswith(f"runs/x.yaml: {key}: ") and text in str(exc.value)


def test_parse_resolves_defaults_and_splits_sides():
    faults = parse_faults(
        [{"type": "foreign_traffic", "frames_per_s": 1000},
         {"type": "out_of_range", "message": "WHEEL_SPEEDS_FRONT", "signal": "WheelSpeedFR", "start_s": 1},
         {"type": "solver_failure", "start_s": 1.0, "end_s": 1.5},
         {"type": "overrun", "extra_s": 0.02}], source="s.yaml")
    assert faults[0].ids == DEFAULT_FOREIGN_IDS and not set(DEFAULT_FOREIGN_IDS) & set(P.by_id)
    assert faults[1].raw_value == 32767 and faults[1].start_s == 1.0 and faults[1].index == 1
    assert [f.type for f in sim_side(faults)] == ["foreign_traffic", "out_of_range"]
    assert [f.type for f in runtime_side(faults)] == ["solver_failure", "overrun"]
    assert parse_faults(None, source="s.yaml") == ()
    assert "rate=0.1" in parse({"type": "drop", "message": "WHEEL_SPEEDS_FRONT", "rate": 0.1})[0].describe()


def test_interface_down_needs_a_socketcan_bus():
    faults = parse({"type": "interface_down", "start_s": 1.0, "duration_s": 0.5, "channel": "vcan0"})
    with can.Bus(interface="virtual", channel=f"faults-{next(_chan)}") as bus:
        with pytest.raises(ConfigError, match="socketcan"):
            FaultyBus(bus, IFACE, faults)


def fake_ip(tmp_path, exit_down=0):
    """A stand-in `ip` that logs its arguments (and can refuse `down` like a non-root user gets)."""
    logf = tmp_path / "ip.log"
    script = tmp_path / "ip"
    script.write_text(f"""#!/bin/sh
echo "$@" >> {logf}
case "$*" in
  *"link show"*) echo "5: vcan0: <NOARP,UP,LOWER_UP> mtu 72 link/can"; exit 0;;
  *down) [ {exit_down} -ne 0 ] && {{ echo "RTNETLINK answers: Operation not permitted" >&2; exit {exit_down}; }};;
esac
exit 0
""")
    script.chmod(script.stat().st_mode | stat.S_IXUSR)
    return (str(script),), logf


class ChannelBus:
    """A duck-typed bus wrapper (as a reopening node would use) over a virtual bus, on 'vcan0'."""
    channel = "vcan0"

    def __init__(self, bus):
        self.inner = bus

    def send(self, msg, timeout=None):
        self.inner.send(msg, timeout)

    def recv(self, timeout=None):
        return self.inner.recv(timeout)

    def shutdown(self):
        self.inner.shutdown()


def test_interface_down_starts_once_from_on_tick_and_shutdown_waits_for_it(tmp_path):
    cmd, logf = fake_ip(tmp_path)
    faults = parse({"type": "interface_down", "start_s": 0.05, "duration_s": 0.1})
    fb = FaultyBus(ChannelBus(can.Bus(interface="virtual", channel=f"faults-{next(_chan)}")), IFACE, faults, ip_cmd=cmd)
    for k in range(20):
        fb.on_tick(k * TICK)
    fb.shutdown()
    assert logf.read_text().splitlines() == ["-d link show dev vcan0", "link set vcan0 down", "link set vcan0 up"]
    assert [t for t, _ in fb.events] == [0.05, 0.05] and "was down for 0.1 s" in fb.events[1][1]


def test_interface_down_brings_the_interface_back_up(tmp_path, monkeypatch):
    cmd, logf = fake_ip(tmp_path)
    problems, slept, real_sleep = [], [], time.sleep

    def sleep(s):                 # an injected clock for inject.py's wait: what it asked for, and when
        if sys._getframe(1).f_globals["__name__"] != "hil_runtime.faults.inject":
            return real_sleep(s)  # subprocess's own polling
        slept.append((s, logf.read_text().splitlines()))
    monkeypatch.setattr("hil_runtime.faults.inject.time.sleep", sleep)
    assert interface_down("vcan0", 0.05, cmd, problems.append) is True
    assert slept == [(0.05, ["-d link show dev vcan0", "link set vcan0 down"])]
    assert logf.read_text().splitlines() == ["-d link show dev vcan0", "link set vcan0 down", "link set vcan0 up"]
    assert problems == []


def test_interface_down_reports_when_not_permitted_and_refuses_other_interfaces(tmp_path):
    cmd, logf = fake_ip(tmp_path, exit_down=2)
    problems = []
    assert interface_down("vcan0", 0.01, cmd, problems.append) is False
    assert "Operation not permitted" in problems[0] and "needs root" in problems[0]
    assert "link set vcan0 up" not in logf.read_text()
    assert interface_down("eth0", 0.01, cmd, problems.append) is False
    assert "refusing" in problems[1] and "eth0" not in logf.read_text()
    assert os.path.exists(logf)


# ------------------------------------------------------------------------------------ controller
class FakeController:
    """The 3-method controller protocol: a constant plan, counting its calls."""
    name = "fake"

    def __init__(self):
        self.calls = 0
        self.resets = 0

    def step(self, inp):
        self.calls += 1
        return ControlOutput(motor_torque_Nm=50.0, brake_pressure_bar=2.0, solver_status=SOLVER_OK,
                             info={"x": 1.0})

    def reset(self):
        self.resets += 1


def inp(t):
    return ControlInput(t_s=t, estimate=Estimate(t_s=t), driver=DriverDemand(motor_torque_Nm=280.0,
                                                                            brake_pedal_pct=10.0, valid=True))


def test_faulty_controller_solver_failure_nan_and_exception():
    faults = parse({"type": "solver_failure", "start_s": 1.0, "end_s": 1.1},
                   {"type": "nan_plan", "start_s": 2.0, "end_s": 2.05},
                   {"type": "solver_exception", "start_s": 3.0, "count": 2})
    inner = FakeController()
    ctl = FaultyController(inner, faults, max_brake_pressure_bar=100.0)
    assert ctl.name == "fake"
    out = ctl.step(inp(0.5))
    assert out.motor_torque_Nm == 50.0 and out.solver_status == SOLVER_OK and "fault_injected" not in out.info
    out = ctl.step(inp(1.0))
    assert out.solver_status == SOLVER_FALLBACK and out.motor_torque_Nm == 280.0 and out.brake_pressure_bar == 10.0
    assert out.info["x"] == 1.0 and out.info["fault_injected"] == 1.0
    assert ctl.step(inp(1.1)).solver_status == SOLVER_OK                 # window is [start, end)
    out = ctl.step(inp(2.0))
    assert math.isnan(out.motor_torque_Nm) and math.isnan(out.brake_pressure_bar) and out.solver_status == SOLVER_OK
    for t in (3.0, 3.01):
        with pytest.raises(RuntimeError, match="injected solver exception"):
            ctl.step(inp(t))
    assert ctl.step(inp(3.02)).motor_torque_Nm == 50.0                  # count: 2 calls only
    assert inner.calls == 7                                              # the inner ran every tick
    ctl.reset()
    assert inner.resets == 1
    assert ctl.stats[2]["affected"] == 2


def test_faulty_controller_overrun_waits_and_returns_the_inner_plan(monkeypatch):
    """The busy wait runs on an injected perf_counter (1 ms per read): it waits its 20 ms, no more."""
    reads = itertools.count(100_000)                                     # ms
    monkeypatch.setattr("hil_runtime.faults.controller.time.perf_counter", lambda: next(reads) / 1000)
    ctl = FaultyController(FakeController(), parse({"type": "overrun", "extra_s": 0.02, "start_s": 1.0}))
    out = ctl.step(inp(0.5))                                             # before the window: no wait
    assert next(reads) == 100_000 and out.motor_torque_Nm == 50.0
    out = ctl.step(inp(1.0))
    assert next(reads) == 100_001 + 20 + 1          # t_end read at 100.001 s, 20 reads of 1 ms to 100.021 s
    assert out.motor_torque_Nm == 50.0 and out.solver_status == SOLVER_OK
