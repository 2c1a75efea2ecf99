"""A fault-laden frame stream shared by the transport tests (virtual, udp_multicast, socketcan).

``send_stream`` writes it on any python-can bus; ``receive_stream`` runs it through a real
ReceiveMonitor and returns what it counted. Also runnable as a peer process:
``python tests/can_stream.py send|receive INTERFACE CHANNEL READY_FILE``: the receiver creates
READY_FILE once its bus is open and the sender waits for it, so no frame goes out before anyone
listens (a fixed start-up delay lost the whole stream on a loaded CI machine).
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import can

from hil_runtime.canio.monitor import ReceiveMonitor, RxRule
from hil_runtime.interface import load_interface

END_TICK = 0xFFFFFFFF
EXPECTED = {"good": 20, "counter_errors": 1, "crc_errors": 1, "wrong_length": 1, "unknown_ids": 1}


def stream_messages() -> list[can.Message]:
    iface = load_interface()
    codec = iface.codec()
    name = "WHEEL_SPEEDS_FRONT"
    fid = iface.protocol[name].frame_id
    good = lambda k, c=None: codec.encode(name, {"WheelSpeedFL": 0.5 * k, "WheelSpeedFR": -0.25 * k}, counter=c)
    msgs = [good(k, k) for k in range(10)]                         # counters 0..9
    msgs.append(good(10, 14))                                      # jump 9 -> 14: WRONG_SEQUENCE
    msgs += [good(11, 15), good(12, 0)]                            # resynchronised, good
    bad_crc = bytearray(good(13, 1).data)
    bad_crc[0] ^= 0xFF
    msgs.append(can.Message(arbitration_id=fid, is_extended_id=False, data=bad_crc))  # CRC error
    msgs.append(can.Message(arbitration_id=fid, is_extended_id=False, data=bytes(good(14, 2).data[:7])))  # DLC 7
    msgs.append(can.Message(arbitration_id=0x7F0, is_extended_id=False, data=bytes(8)))  # unknown ID
    msgs += [good(15 + k, (2 + k) % 16) for k in range(8)]         # 0 -> 2 (one lost): tolerated
    msgs.append(codec.encode("SIM_TICK", {"TickIndex": END_TICK, "SimTime": 0.0}))
    return msgs


def send_stream(bus: can.BusABC, gap_s: float = 0.0005) -> int:
    msgs = stream_messages()
    for m in msgs:
        bus.send(m)
        if gap_s:
            time.sleep(gap_s)
    return len(msgs)


def receive_stream(bus: can.BusABC, timeout_s: float = 10.0) -> dict:
    iface = load_interface()
    mon = ReceiveMonitor(iface.protocol, {**iface.rx_rules("runtime"), "SIM_TICK": RxRule()})
    deadline = time.monotonic() + timeout_s
    validity = []
    t = 0.0
    while time.monotonic() < deadline:
        msg = bus.recv(0.1)
        if msg is None:
            continue
        t += 0.001
        frame = mon.process(msg, t)
        validity.append(mon.valid("WHEEL_SPEEDS_FRONT"))
        if frame is not None and frame.name == "SIM_TICK" and frame.values["TickIndex"] == END_TICK:
            break
    totals = mon.totals()
    totals["good"] -= mon.health["SIM_TICK"].good
    totals["valid_at_end"] = mon.valid("WHEEL_SPEEDS_FRONT")
    totals["went_invalid"] = mon.health["WHEEL_SPEEDS_FRONT"].invalid_transitions
    totals["validity"] = validity
    return totals


def check(totals: dict) -> None:
    for k, v in EXPECTED.items():
        assert totals[k] == v, (k, totals[k], v, totals)
    assert totals["went_invalid"] >= 1 and totals["valid_at_end"]
    assert False in totals["validity"] and totals["validity"][-2] is True


def wait_for(path: Path, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not path.exists():
        if time.monotonic() > deadline:
            sys.exit(f"receiver never became ready: {path} missing after {timeout_s:.0f} s")
        time.sleep(0.01)


if __name__ == "__main__":
    role, interface, channel, ready = sys.argv[1:5]
    kwargs = {"fd": False} if interface == "udp_multicast" else {}
    if role == "send":
        wait_for(Path(ready))
    with can.Bus(interface=interface, channel=channel, **kwargs) as bus:
        if role == "send":
            print(send_stream(bus))
        else:
            Path(ready).touch()          # the group is joined once the bus is constructed
            print(json.dumps(receive_stream(bus)))
