"""SecOC on the V2X friction patch: AES-CMAC and freshness (cantools' layout, the cryptography
package's CMAC), and a closed loop under attack on the real bus path: forged, replayed and old
authentic patches are rejected and counted, and the run equals the clean one."""
from __future__ import annotations

from dataclasses import replace

import can
import numpy as np
import pytest
from cryptography.hazmat.primitives.ciphers import algorithms
from cryptography.hazmat.primitives.cmac import CMAC

from hil_runtime.canio.codec import EncodeError
from hil_runtime.canio.monitor import ReceiveMonitor
from hil_runtime.canio.secoc import SecOCKeyError, SecOCReceiver, parse_key, run_key_beside
from hil_runtime.config.scenario import FrictionConfig, V2XPatchEvent, load_scenario
from hil_runtime.interface import load_interface
from hil_runtime.plan import NodeWiring, RunOptions, resolve
from hil_runtime.harness.lockstep import run_lockstep

IFACE = load_interface()
NAME = "V2X_FRICTION_PATCH"
KEY, OTHER = bytes(range(16)), bytes(range(1, 17))
PATCH = {"PatchId": 1, "StartDistance": 6.0, "PatchLength": 50.0, "Mu": 0.3}


def _frame(codec, values=PATCH, freshness=None) -> can.Message:
    return codec.encode(NAME, values, counter=freshness)


def test_the_mac_is_aes_cmac_over_data_id_payload_and_full_freshness():
    msg = _frame(IFACE.codec(KEY), freshness=0x12345)
    data = bytes(msg.data)
    assert msg.is_fd and len(data) == 16
    assert data[8:10] == (0x2345).to_bytes(2, "big")              # the 16 low bits of the freshness value
    c = CMAC(algorithms.AES(KEY))
    c.update((112).to_bytes(2, "big") + data[:8] + (0x12345).to_bytes(4, "big"))   # data ID, payload, FV
    assert data[10:] == c.finalize()[:6]                          # the 48 most significant bits


def test_the_byte_aligned_fast_path_is_cantools_apply_authenticator():
    from cantools.autosar.secoc import apply_authenticator

    from hil_runtime.canio.secoc import cmac_authenticator
    codec = IFACE.codec(KEY)
    message = IFACE.protocol[NAME].message
    for fv in (1, 0xFFFF, 0x10000, 0xDEADBEEF):
        ours = bytes(_frame(codec, freshness=fv).data)
        theirs = bytes(apply_authenticator(ours[:8] + bytes(8), message, cmac_authenticator(KEY), fv))
        assert ours == theirs


def test_receiver_accepts_fresh_frames_and_counts_forged_and_replayed_ones():
    codec = IFACE.codec(KEY)
    rx = SecOCReceiver(IFACE.protocol[NAME].message, KEY)
    f1, f2 = bytes(_frame(codec).data), bytes(_frame(codec).data)
    assert rx.check(f1) == "ok" and rx.check(f2) == "ok"
    assert rx.check(f2) == "stale" and rx.check(f1) == "stale"      # a replay, an old freshness value
    forged = bytes(_frame(IFACE.codec(OTHER), freshness=3).data)    # the next value, another key
    assert rx.check(forged) == "bad_mac"
    flipped = bytearray(_frame(codec).data)
    flipped[5] ^= 0x01                                               # mu changed in transit
    assert rx.check(bytes(flipped)) == "bad_mac"
    assert (rx.counts.accepted, rx.counts.stale, rx.counts.bad_mac, rx.last) == (2, 2, 2, 2)


def test_freshness_survives_the_16_bit_rollover_of_the_truncated_value():
    codec = IFACE.codec(KEY)
    rx = SecOCReceiver(IFACE.protocol[NAME].message, KEY, last=0xFFFE)
    for fv in (0xFFFF, 0x10000, 0x10001, 0x10005):                   # some frames lost: still fresh
        assert rx.check(bytes(_frame(codec, freshness=fv).data)) == "ok"
    assert rx.last == 0x10005


def test_without_a_key_nothing_is_sent_and_nothing_accepted():
    with pytest.raises(EncodeError, match=r"V2X_FRICTION_PATCH: a SecOC message needs a key; set \$HIL_V2X_KEY"):
        _frame(IFACE.codec())
    mon = ReceiveMonitor(IFACE.protocol, {NAME: IFACE.rx_rules("runtime")[NAME]})
    assert mon.process(_frame(IFACE.codec(KEY)), 0.0) is None
    assert mon.health[NAME].auth_errors == 1 and mon.last_reject == (NAME, "secoc_no_key")


@pytest.mark.parametrize("text,msg", [("abc", "expected 32 hex digits"), ("00" * 8, "64-bit key")])
def test_a_bad_key_is_refused_naming_where_it_came_from(text, msg):
    with pytest.raises(SecOCKeyError, match=f"HIL_V2X_KEY: {msg}"):
        parse_key(text, "$HIL_V2X_KEY")


def _v2x_scenario():
    """mu_step whose runtime map has no drop; V2X tells it: patch 1 (the drop at 6 m) at 0.3 s, patch 2
    (far ahead, harmless) at 0.5 s."""
    base = load_scenario("mu_step", duration_s=1.5, powertrain_delay_s=0.1)
    fr = FrictionConfig(segments=[(0.0, 1.0), (6.0, 0.3)], known_to_runtime=True, runtime_segments=[(0.0, 1.0)])
    return replace(base, friction=fr, v2x={"enabled": False}, safety={"v2x_patch_expiry_s": 0.0},   # sent once
                   v2x_patches=[V2XPatchEvent(t_s=0.3, patch_id=1, start_m=6.0, length_m=50.0, mu=0.3),
                                V2XPatchEvent(t_s=0.5, patch_id=2, start_m=200.0, length_m=10.0, mu=0.9)])


@pytest.mark.slow
def test_forged_replayed_and_old_patches_are_rejected_and_the_run_equals_the_clean_one(tmp_path):
    sc = _v2x_scenario()
    clean = run_lockstep(resolve(sc, "pre_nmpc"), tmp_path / "clean", RunOptions(secoc_key=KEY))
    channel = "secoc-attack"
    forger = IFACE.codec(OTHER)
    with can.Bus(interface="virtual", channel=channel) as attacker:
        captured = []

        def attack(k, node):
            while (m := attacker.recv(0.0)) is not None:
                if m.arbitration_id == 0x200:
                    captured.append(m)                            # authentic patches, as sent by the gateway
            if k == 40:       # patch 1 again: a replay
                attacker.send(captured[0])
            if k == 45:       # "mu 1.0 everywhere" replacing patch 1, the next freshness value, another key
                attacker.send(_frame(forger, {"PatchId": 1, "StartDistance": 0.0, "PatchLength": 6553.0, "Mu": 1.0},
                                     freshness=2))
            if k == 60:       # patch 1 after patch 2: an old freshness value
                attacker.send(captured[0])
            if k == 70:       # patch 1 with mu 0.1 and the MAC left as it was: tampered
                data = bytearray(captured[0].data)
                data[5] = 10
                attacker.send(can.Message(arbitration_id=0x200, data=data, is_fd=True, is_extended_id=False))

        attacked = run_lockstep(resolve(sc, "pre_nmpc"), tmp_path / "attacked",
                                RunOptions(secoc_key=KEY, channel=channel), between_ticks=attack)
    assert len(captured) == 2
    rx_clean, rx_att = clean.summary["runtime"]["rx"], attacked.summary["runtime"]["rx"]
    assert (rx_clean["secoc_stale"], rx_clean["secoc_auth_errors"]) == (0, 0)
    assert (rx_att["secoc_stale"], rx_att["secoc_auth_errors"]) == (2, 2)
    for key in ("torque_request_Nm", "mode", "mu_here"):
        assert np.array_equal(clean.runtime[key], attacked.runtime[key], equal_nan=True), key
    m = clean.summary["metrics"]
    assert m["t_torque_cut_s"] < m["t_low_mu_s"]                  # the authentic patch did its job
    assert run_key_beside(tmp_path / "clean" / "bus.log") == KEY   # the run's key, for `hil replay`


@pytest.mark.slow
def test_attacks_on_the_gateways_map_change_nothing(tmp_path):
    """The default mu_step (the map only from the gateway's patches, realistic sensors): replayed authentic
    patches, forged "mu 1.0" patches under another key and a tampered one are rejected and counted, and
    the run equals the clean one bit for bit."""
    sc = load_scenario("mu_step", duration_s=2.0)
    clean = run_lockstep(resolve(sc, "pre_nmpc"), tmp_path / "clean", RunOptions(secoc_key=KEY))
    forger = IFACE.codec(OTHER)
    v2x_id = IFACE.messages[NAME].frame_id
    with can.Bus(interface="virtual", channel="secoc-gateway") as attacker:
        captured = []

        def attack(k, node):
            while (m := attacker.recv(0.0)) is not None:
                if m.arbitration_id == v2x_id:
                    captured.append(m)
            if k in (50, 90):                 # the first authentic patch again: an old freshness value
                attacker.send(captured[0])
            if k in (60, 61, 62):             # "no ice": patch 1 as mu 1.0, a fresh-looking value, another key
                attacker.send(_frame(forger, {"PatchId": 1, "StartDistance": 3.5, "PatchLength": 300.0, "Mu": 1.0},
                                     freshness=10_000 + k))
            if k == 70:                       # the newest authentic patch with its mu changed, the MAC kept
                data = bytearray(captured[-1].data)
                data[5] ^= 0x20
                attacker.send(can.Message(arbitration_id=v2x_id, data=data, is_fd=True, is_extended_id=False))

        attacked = run_lockstep(resolve(sc, "pre_nmpc"), tmp_path / "attacked",
                                RunOptions(secoc_key=KEY, channel="secoc-gateway"), between_ticks=attack)
    rx_clean, rx_att = clean.summary["runtime"]["rx"], attacked.summary["runtime"]["rx"]
    assert (rx_clean["secoc_stale"], rx_clean["secoc_auth_errors"]) == (0, 0)
    assert (rx_att["secoc_stale"], rx_att["secoc_auth_errors"]) == (2, 4)
    assert attacked.summary["runtime"]["v2x"]["patches_rx"] == clean.summary["runtime"]["v2x"]["patches_rx"] > 10
    for key in ("torque_request_Nm", "mode", "mu_here"):
        assert np.array_equal(clean.runtime[key], attacked.runtime[key], equal_nan=True), key
    m = clean.summary["metrics"]
    assert m["t_torque_cut_s"] < m["t_low_mu_s"] and m["peak_front_slip_after_drop"] < 0.05


def test_the_sim_refuses_to_start_v2x_patches_without_a_key(monkeypatch):
    from hil_runtime.config.loader import ConfigError
    from sim_ecu.build import build_sim
    monkeypatch.delenv("HIL_V2X_KEY", raising=False)
    monkeypatch.delenv("HIL_V2X_KEY_FILE", raising=False)
    with pytest.raises(ConfigError, match=r"v2x_patches: V2X_FRICTION_PATCH is SecOC-authenticated and no key is set"):
        build_sim(resolve(_v2x_scenario()).sim, NodeWiring())
    assert build_sim(resolve(_v2x_scenario()).sim, NodeWiring(), RunOptions(secoc_key=KEY)) is not None


def test_hil_key_new_writes_a_key_the_nodes_load(tmp_path, monkeypatch, capsys):
    import os
    import stat

    from hil_runtime.canio.secoc import KEY_BYTES, key_from_environment
    from hil_runtime.cli import main
    path = tmp_path / "keys" / "v2x.key"
    assert main(["key", "new", str(path)]) == 0
    assert stat.S_IMODE(os.stat(path).st_mode) == 0o600
    assert f"export HIL_V2X_KEY_FILE={path}" in capsys.readouterr().out
    monkeypatch.delenv("HIL_V2X_KEY", raising=False)
    monkeypatch.setenv("HIL_V2X_KEY_FILE", str(path))
    key = key_from_environment()
    assert len(key) == KEY_BYTES and key.hex() == path.read_text().strip()
    assert main(["key", "new", str(path)]) == 2                   # never overwrites a key by accident
    assert "exists (--force replaces it" in capsys.readouterr().err
    assert main(["key", "new", str(path), "--force"]) == 0 and key_from_environment() != key
