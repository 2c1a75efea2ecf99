"""The same fault stream over the virtual bus, udp_multicast between two processes in a private
network namespace, and SocketCAN on vcan0: identical counts on every transport."""
import json
import os
import sys
import threading
import warnings
from pathlib import Path

import can
import can_stream
import pytest
from netns import run_in_netns
from vcan import vcan_reason

HERE = Path(__file__).parent


def test_virtual_bus_two_nodes():
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "not properly shut down" warnings
        with can.Bus(interface="virtual", channel="transport-test") as rx, \
                can.Bus(interface="virtual", channel="transport-test") as tx:
            can_stream.send_stream(tx, gap_s=0.0)
            totals = can_stream.receive_stream(rx, timeout_s=5)
    can_stream.check(totals)


@pytest.mark.slow
@pytest.mark.netns
def test_udp_multicast_between_two_processes_in_a_private_netns(tmp_path):
    py = sys.executable
    stream = f"{py} {HERE / 'can_stream.py'}"
    script = (f"{stream} receive udp_multicast 239.74.163.2 \"$READY\" > \"$OUT\" & "
              f"{stream} send udp_multicast 239.74.163.2 \"$READY\"; wait")
    out, ready = tmp_path / "udp_multicast.json", tmp_path / "receiver.ready"
    r = run_in_netns(script, env=dict(os.environ, OUT=str(out), READY=str(ready)))
    assert r.returncode == 0, r.stderr
    can_stream.check(json.loads(out.read_text()))


@pytest.mark.socketcan
def test_socketcan_vcan0_two_sockets():
    reason = vcan_reason()
    if reason:
        pytest.skip(reason)
    from hil_runtime.canio.bus import set_socketcan_rcvbuf
    with can.Bus(interface="socketcan", channel="vcan0") as rx, can.Bus(interface="socketcan", channel="vcan0") as tx:
        assert set_socketcan_rcvbuf(rx)
        result = {}
        reader = threading.Thread(target=lambda: result.update(can_stream.receive_stream(rx, timeout_s=10)))
        reader.start()  # read concurrently: a real socket drops frames when its buffer fills
        can_stream.send_stream(tx, gap_s=0.0005)
        reader.join(15)
    can_stream.check(result)


@pytest.mark.socketcan
def test_socketcan_vcan0_carries_the_secoc_v2x_patch_as_can_fd():
    """The bus as `hil run -i socketcan` opens it (CAN FD on), the 16-byte SecOC V2X frame through vcan0
    (MTU 72), accepted by the runtime's monitor with the key, refused with another."""
    reason = vcan_reason()
    if reason:
        pytest.skip(reason)
    from hil_runtime.canio.bus import BusConfig, open_bus
    from hil_runtime.canio.monitor import ReceiveMonitor
    from hil_runtime.interface import load_interface
    iface = load_interface()
    key = bytes(range(16))
    cfg = BusConfig(interface="socketcan", channel="vcan0")
    rules = {"V2X_FRICTION_PATCH": iface.rx_rules("runtime")["V2X_FRICTION_PATCH"]}
    with open_bus(cfg) as rx, open_bus(cfg) as tx:
        codec = iface.codec(key)           # one sender: freshness 1, 2, 3
        sent = [codec.encode("V2X_FRICTION_PATCH", {"PatchId": 1, "StartDistance": 6.0, "PatchLength": 50.0,
                                                    "Mu": 0.3}) for _ in range(3)]
        for m in sent:
            tx.send(m)
        got = [rx.recv(2.0) for _ in sent]
    assert all(g is not None and g.is_fd and len(g.data) == 16 for g in got)
    assert [bytes(g.data) for g in got] == [bytes(m.data) for m in sent]
    ok = ReceiveMonitor(iface.protocol, rules, secoc_key=key)
    assert all(ok.process(g, 0.0) is not None for g in got)
    other = ReceiveMonitor(iface.protocol, rules, secoc_key=bytes(16))
    assert all(other.process(g, 0.0) is None for g in got)
    assert other.health["V2X_FRICTION_PATCH"].auth_errors == 3
