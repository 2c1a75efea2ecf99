"""Closed-loop traction runs (sim_ecu + runtime, lockstep on a virtual bus): paper Fig. 3 / Fig. 4 numbers."""
from dataclasses import replace

import pytest

from hil_runtime.config.scenario import FrictionConfig, V2XPatchEvent, load_scenario
from hil_runtime.plan import resolve
from hil_runtime.harness.lockstep import run_lockstep


def _run(tmp_path, ctrl, delay_s=0.1, overrides=None, **sc_kw):
    sc = load_scenario("mu_step", duration_s=sc_kw.pop("duration_s", 2.0), powertrain_delay_s=delay_s, **sc_kw)
    tag = "_".join(f"{k}{v}" for k, v in (overrides or {}).items())
    return run_lockstep(resolve(sc, ctrl, cli_overrides=overrides), tmp_path / f"{ctrl}_{delay_s}{tag}")


@pytest.fixture(scope="module")
def must_show(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("cl")
    return {c: _run(tmp, c).summary["metrics"] for c in ("passive", "nmpc", "pre_nmpc")}


@pytest.mark.slow
def test_pre_nmpc_keeps_slip_below_005_and_cuts_before_low_mu(must_show):
    m = must_show["pre_nmpc"]
    assert m["peak_front_slip_after_drop"] < 0.05
    assert m["t_torque_cut_s"] < m["t_low_mu_s"]


@pytest.mark.slow
def test_passive_and_nmpc_spin(must_show):
    assert must_show["passive"]["peak_front_slip_after_drop"] > 0.6
    # the reactive nmpc cannot see the drop coming: measured 0.72 against pre_nmpc's 0.032 (22.6x) at 100 ms
    assert must_show["nmpc"]["peak_front_slip_after_drop"] >= 20 * must_show["pre_nmpc"]["peak_front_slip_after_drop"]


@pytest.mark.slow
def test_delay_sweep_trend(tmp_path):
    """N = 10, delays 0 / 100 / 200 ms: pre_nmpc flat (measured 0.0316-0.0318: < 0.002 apart), nmpc grows with
    the delay (measured 0.45 / 0.72 / 0.79)."""
    pk = {c: [_run(tmp_path, c, d).summary["metrics"]["peak_front_slip_after_drop"] for d in (0.0, 0.1, 0.2)]
          for c in ("nmpc", "pre_nmpc")}
    assert pk["nmpc"][0] + 0.1 < pk["nmpc"][1] < pk["nmpc"][2]
    assert max(pk["pre_nmpc"]) - min(pk["pre_nmpc"]) < 0.002
    assert max(pk["pre_nmpc"]) < 0.05


@pytest.mark.slow
def test_constant_speed_preview_degrades_with_delay(tmp_path):
    """The paper's constant-speed S_fut (10) under full-throttle acceleration: the cut comes late at
    200 ms, by more than the 0.02 the delay sweep allows (the default constant-acceleration form
    stays within it, test above)."""
    ov = {"preview_kinematics": "constant_speed", "localisation_margin_m": 0.0}   # the margin would hide it
    slow = [_run(tmp_path, "pre_nmpc", d, ov).summary["metrics"]["peak_front_slip_after_drop"] for d in (0.0, 0.2)]
    assert slow[1] > slow[0] + 0.02


@pytest.mark.slow
def test_v2x_patch_moves_the_torque_cut(tmp_path):
    """Runtime map has no drop; the road drops at 6 m; a V2X patch at t = 0.3 s tells the runtime."""
    base = load_scenario("mu_step", duration_s=2.0, powertrain_delay_s=0.1)
    fr = FrictionConfig(segments=[(0.0, 1.0), (6.0, 0.3)], known_to_runtime=True,
                        runtime_segments=[(0.0, 1.0)])
    base = replace(base, v2x={"enabled": False},       # only the scripted patch tells the runtime, sent once:
                   safety={"v2x_patch_expiry_s": 0.0})  # it never expires
    patch = V2XPatchEvent(t_s=0.3, patch_id=1, start_m=6.0, length_m=50.0, mu=0.3)
    r_no = run_lockstep(resolve(replace(base, friction=fr), "pre_nmpc"), tmp_path / "nopatch")
    r_p = run_lockstep(resolve(replace(base, friction=fr, v2x_patches=[patch]), "pre_nmpc"), tmp_path / "patch")
    m_no, m_p = r_no.summary["metrics"], r_p.summary["metrics"]
    assert m_p["t_torque_cut_s"] < m_p["t_low_mu_s"]                 # cut before the (new) drop
    assert not (m_no["t_torque_cut_s"] < m_no["t_low_mu_s"])         # without the patch: no pre-emptive cut
    assert m_p["peak_front_slip_after_drop"] < m_no["peak_front_slip_after_drop"]
