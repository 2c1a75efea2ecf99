"""The friction map only over the bus: the simulated V2X gateway's patches (rate, latency, loss, range,
map errors) are all the runtime knows, with realistic sensors and GPS bias, through the real lockstep path."""
from __future__ import annotations

import math

import numpy as np
import pytest

from hil_runtime.config.loader import ConfigError
from hil_runtime.config.scenario import FrictionConfig, load_scenario
from hil_runtime.plan import NodeWiring, RunOptions, resolve
from hil_runtime.preview.friction import FrictionMap, FrictionPatch, eroded_pieces
from hil_runtime.runtime.build import runtime_friction_map
from hil_runtime.harness.lockstep import run_lockstep
from sim_ecu.build import build_sim
from hil_runtime.config.v2x import V2XGatewayConfig
from sim_ecu.v2x_gateway import V2XGateway


def _mu_step(**kw):
    kw.setdefault("duration_s", 3.0)
    return load_scenario("mu_step", **kw)


def _gps_bias(b_m: float) -> dict:
    """mu_step's sensors: section with a GPS position bias [m] (east and north: along the straight road)."""
    return {**load_scenario("mu_step").sensors, "bias": {"gps_position_m": b_m}}


def test_the_runtime_starts_without_the_road_unless_it_is_programmed_a_priori():
    sc = _mu_step()
    assert not sc.friction.known_to_runtime and sc.perfect_sensors is False
    assert runtime_friction_map(sc).mu_at([0.0, 3.0, 10.0]).tolist() == [1.0, 1.0, 1.0]
    a_priori = _mu_step(friction=FrictionConfig(segments=[(0.0, 1.0), (3.5, 0.3)], known_to_runtime=True))
    assert runtime_friction_map(a_priori).mu_at([3.0, 10.0]).tolist() == [1.0, 0.3]


def test_the_gateway_sends_the_segments_in_range_at_its_rate_with_latency_and_errors():
    cfg = V2XGatewayConfig(rate_hz=5.0, latency_s=0.1, loss=0.0, range_m=100.0, position_offset_m=-1.0, mu_error=0.1)
    gw = V2XGateway(cfg, [(0.0, 1.0), (50.0, 0.3), (80.0, 0.6), (500.0, 0.2)], tick_s=0.01)
    sent = {k: gw.due(k, s_car_m=10.0) for k in range(41)}
    assert [k for k, v in sent.items() if v] == [10, 30]          # every 20 ticks, released 10 ticks later
    patches = sent[10]
    assert [p["v2x_patch_id"] for p in patches] == [0, 1, 2]      # the one at 500 m is beyond 10 + 100 m
    assert [p["v2x_start"] for p in patches] == [0.0, 49.0, 79.0]
    assert patches[0]["v2x_length"] == 49.0 and patches[1]["v2x_length"] == 30.0
    assert patches[2]["v2x_length"] == pytest.approx(500.0 - 80.0)
    assert [p["v2x_mu"] for p in patches] == pytest.approx([1.1, 0.4, 0.7])
    stale = V2XGateway(V2XGatewayConfig(map_segments=[(0.0, 0.8)], loss=0.0, latency_s=0.0), [(0.0, 0.3)], 0.01)
    assert stale.due(0, 0.0)[0]["v2x_mu"] == 0.8


def test_gateway_loss_is_seeded_and_close_to_its_rate():
    def lost(seed):
        gw = V2XGateway(V2XGatewayConfig(loss=0.2, seed=seed, latency_s=0.0), [(0.0, 1.0), (5.0, 0.5)], 0.01)
        for k in range(0, 20000, 20):
            gw.due(k, 0.0)
        return gw.lost, gw.sent
    assert lost(3) == lost(3) and lost(3) != lost(4)
    n_lost, n_sent = lost(3)
    assert n_lost + n_sent == 2000 and abs(n_lost / 2000 - 0.2) < 0.03


def test_a_bad_v2x_key_names_the_scenario_and_the_key():
    with pytest.raises(ConfigError, match=r"mu_step.yaml.*v2x.*loss"):
        build_sim(resolve(_mu_step(v2x={"loss": 1.5})).sim, NodeWiring())
    with pytest.raises(ConfigError, match=r"v2x.*rate_hzz"):
        build_sim(resolve(_mu_step(v2x={"rate_hzz": 5.0})).sim, NodeWiring())


def test_patches_expire_and_the_eroded_map_sees_a_drop_within_the_margin():
    fm = FrictionMap()
    assert fm.apply_patch(FrictionPatch(1, 10.0, 5.0, 0.3), t_s=0.0)
    assert not fm.apply_patch(FrictionPatch(1, 10.0, 5.0, 0.3), t_s=0.5)      # the same patch again: no change
    assert fm.expire(1.4, max_age_s=1.0) == [] and fm.expire(1.6, max_age_s=1.0) == [1]
    assert fm.mu_at(12.0).tolist() == [1.0]
    fm.apply_patch(FrictionPatch(2, 10.0, 5.0, 0.3), t_s=2.0)
    s = np.array([7.9, 8.1, 12.0, 16.9, 17.1])
    assert fm.mu_at_min(s, 2.0).tolist() == [1.0, 0.3, 0.3, 0.3, 1.0]
    assert fm.mu_at_min(s, 0.0).tolist() == fm.mu_at(s).tolist()
    base = FrictionMap([(0.0, 0.8), (10.0, 1.0), (20.0, 0.4)])
    starts, mus = eroded_pieces(*base.pieces(), 1.0)
    for x in np.linspace(-5.0, 30.0, 701) + 0.0123:            # brute force: the min over a sampled window
        got = mus[max(np.searchsorted(starts, x, side="right") - 1, 0)]
        assert got == base.mu_at(np.linspace(x - 1.0, x + 1.0, 401)).min(), x
    # a road of many short pieces (windows spanning several of them): the same brute force
    rng = np.random.default_rng(3)
    road = FrictionMap([(float(a), float(m)) for a, m in zip(np.cumsum(rng.uniform(0.2, 3.0, 60)),
                                                             rng.uniform(0.1, 1.2, 60))])
    starts, mus = eroded_pieces(*road.pieces(), 2.5)
    for x in np.linspace(-5.0, 120.0, 1500) + 0.0071:
        got = mus[max(np.searchsorted(starts, x, side="right") - 1, 0)]
        assert got == road.mu_at(np.linspace(x - 2.5, x + 2.5, 2001)).min(), x


@pytest.mark.slow
@pytest.mark.parametrize("bias_m", [1.5, -1.5])
def test_pre_nmpc_with_the_map_over_the_bus_realistic_sensors_and_gps_bias(tmp_path, bias_m):
    """The issue's case: map only from V2X patches, realistic sensors, GPS +-1.5 m along the road."""
    r = run_lockstep(resolve(_mu_step(sensors=_gps_bias(bias_m)), "pre_nmpc"), tmp_path / "b", keep_node=True)
    m, s = r.summary["metrics"], r.summary["runtime"]
    assert m["peak_front_slip_after_drop"] < 0.05
    assert m["t_torque_cut_s"] < m["t_low_mu_s"]                     # pre-emptive: before the front wheels meet it
    assert s["v2x"]["patches_rx"] > 20 and s["rx"]["secoc_auth_errors"] == 0
    assert r.summary["sim"]["sensor_dropouts"] > 0
    assert r.summary["sim"]["v2x_gateway"]["patches_sent"] == s["v2x"]["patches_rx"]   # every frame sent arrived
    assert sorted((p.start_m, p.mu) for p in r.node.friction.patches) == [(0.0, 1.0), (3.5, 0.3)]
    # the runtime's position carries the bias: its estimated distance is off by about the bias
    est_err = r.runtime["distance_m"][-1] - r.truth["distance_m"][-1]
    assert abs(est_err - bias_m) < 0.5


@pytest.mark.slow
def test_without_any_patch_pre_nmpc_behaves_like_nmpc(tmp_path):
    sc = _mu_step(v2x={"enabled": False})
    pre = run_lockstep(resolve(sc, "pre_nmpc"), tmp_path / "pre").summary
    nmpc = run_lockstep(resolve(sc, "nmpc"), tmp_path / "nmpc").summary
    assert pre["runtime"]["v2x"]["patches_rx"] == 0
    a, b = pre["metrics"]["peak_front_slip_after_drop"], nmpc["metrics"]["peak_front_slip_after_drop"]
    assert a > 0.3 and b > 0.3 and abs(a - b) < 0.1                 # both react only once the wheels spin
    assert pre["metrics"]["t_torque_cut_s"] >= pre["metrics"]["t_low_mu_s"] - 0.05


@pytest.mark.slow
def test_map_errors_reach_the_runtime_and_lost_patches_expire(tmp_path):
    """A map placed 1 m late and 0.1 too grippy is what the runtime holds; with 90 % loss patches expire
    (events, counters) and the run goes on."""
    sc = _mu_step(v2x={"position_offset_m": 1.0, "mu_error": 0.1, "loss": 0.0}, duration_s=1.0)
    r = run_lockstep(resolve(sc, "passive"), tmp_path / "err", keep_node=True)
    got = sorted((round(p.start_m, 3), round(p.mu, 3)) for p in r.node.friction.patches)
    assert got == [(1.0, 1.1), (4.5, 0.4)]
    lossy = run_lockstep(resolve(_mu_step(v2x={"loss": 0.9, "seed": 2}), "passive"),
                         tmp_path / "loss").summary["runtime"]
    assert lossy["v2x"]["expired"] > 0
    assert any("expired" in text for _, _, text in lossy["events"])
    assert lossy["ticks"] == 300 and lossy["task_errors"] == 0


def test_perfect_sensors_leave_only_the_scenarios_own_errors():
    from hil_runtime.scenario_parts import sensor_config
    perfect = sensor_config(_mu_step(perfect_sensors=True))
    real = sensor_config(_mu_step())
    assert perfect.latency_s.gps == 0.0 and perfect.dropout.optical == 0.0 and perfect.gps.fix_rate_hz == 0.0
    assert perfect.noise.wheel_speed_rad_s == 0.01                   # mu_step's own noise section stays
    assert real.noise.wheel_speed_rad_s == 0.01 and real.latency_s.gps == 0.05 and real.gps.fix_rate_hz == 10.0
    assert real.bias.accel_mps2 == 0.05 and math.isclose(real.resolution.rate_deg_s, 0.0076)


def test_without_a_key_the_sim_says_so_and_sends_no_patch(caplog):
    with caplog.at_level("WARNING", logger="sim_ecu"):
        sim = build_sim(resolve(_mu_step()).sim, NodeWiring())
    assert sim.gateway is None
    assert "no key is set" in caplog.text and "HIL_V2X_KEY" in caplog.text and "gateway is off" in caplog.text
    assert build_sim(resolve(_mu_step()).sim, NodeWiring(), RunOptions(secoc_key=bytes(16))).gateway is not None
