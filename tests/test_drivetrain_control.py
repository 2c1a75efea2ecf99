"""Drivetrains on the runtime side: the traction NMPC, the safety gate and the metrics on the driven axle(s).

Closed loops on the shipped rear-driven and dual-motor cars (``mu_step_rwd``, ``mu_step_awd``: the mu_step road,
mu 1.0 -> 0.3) against the bounds the FWD car meets (pre_nmpc < 0.05 peak slip of the driven wheels after the
drop, nmpc > 0.3, passive > 0.6), no failed solve and ACTIVE throughout; on high mu the awd car out-accelerates
the same car with its rear motor only; an awd map without the rear motor's signals is refused by name.
"""
from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import yaml

from hil_runtime.config.loader import ConfigError
from hil_runtime.config.scenario import load_scenario
from hil_runtime.config.vehicle import load_vehicle
from hil_runtime.estimation.estimate import DriverDemand, Estimate
from hil_runtime.harness.lockstep import run_lockstep
from hil_runtime.models.loads import axle_loads_N
from hil_runtime.nodeio.trace import load_trace
from hil_runtime.plan import RunOptions, resolve
from hil_runtime.preview.friction import FrictionMap
from hil_runtime.safety.backup import BackupConfig, TractionBackup

ROOT = Path(__file__).resolve().parents[1]
PRE_MAX, NMPC_MIN, PASSIVE_MIN = 0.05, 0.3, 0.6      # the FWD car's bounds (README, test_traction_closed_loop)


def _run(scenario, controller: str, out: Path) -> dict:
    sc = load_scenario(scenario) if isinstance(scenario, str) else scenario
    return run_lockstep(resolve(sc, controller), out, RunOptions()).summary


def _active_throughout(s: dict) -> bool:
    rt = s["runtime"]
    return rt["solver_failures"] == 0 and rt["deepest_mode"] == "ACTIVE" and \
        rt["ticks_in_mode"]["ACTIVE"] == rt["ticks"] - rt["ticks_in_mode"]["INIT"]


@pytest.mark.slow
def test_rwd_mu_step_bounds(tmp_path):
    got = {c: _run("mu_step_rwd", c, tmp_path / c) for c in ("pre_nmpc", "nmpc", "passive")}
    slip = {c: s["metrics"]["peak_driven_slip_after_drop"] for c, s in got.items()}
    assert got["pre_nmpc"]["vehicle"] == {"name": "tesla_model3_rwd", "drivetrain": "rwd"}
    assert slip["pre_nmpc"] < PRE_MAX and slip["nmpc"] > NMPC_MIN and slip["passive"] > PASSIVE_MIN, slip
    # the driven wheels are the rear ones: the undriven front wheels barely slip under any controller
    assert all(s["metrics"]["peak_driven_slip_after_drop"] == s["metrics"]["peak_rear_slip_after_drop"]
               for s in got.values())
    assert max(abs(s["metrics"]["peak_front_slip_after_drop"]) for s in got.values()) < 0.02
    assert _active_throughout(got["pre_nmpc"]) and _active_throughout(got["nmpc"])


@pytest.mark.slow
def test_awd_mu_step_bounds_on_both_axles(tmp_path):
    got = {c: _run("mu_step_awd", c, tmp_path / c) for c in ("pre_nmpc", "nmpc", "passive")}
    m = {c: s["metrics"] for c, s in got.items()}
    for axle in ("front", "rear"):
        key = f"peak_{axle}_slip_after_drop"
        assert m["pre_nmpc"][key] < PRE_MAX, (axle, m["pre_nmpc"][key])
        assert m["nmpc"][key] > NMPC_MIN, (axle, m["nmpc"][key])
        assert m["passive"][key] > PASSIVE_MIN, (axle, m["passive"][key])
    assert _active_throughout(got["pre_nmpc"])
    # nmpc on the awd car loses QPs while both axles spin (docs/your-vehicle.md#drivetrains): BACKUP takes over
    # on those ticks, never LIMP, and never a non-finite request (the gate)
    assert got["nmpc"]["runtime"]["deepest_mode"] in ("ACTIVE", "DEGRADED", "BACKUP")
    # the runtime sent the rear motor's request: its trace has the rear columns and they moved
    rt = load_trace(tmp_path / "pre_nmpc" / "runtime_trace.arrows")
    assert rt["torque_request_rear_Nm"].max() > 100.0 and rt["torque_request_Nm"].max() > 50.0


def _rear_only(awd_yaml: Path, out: Path) -> Path:
    """The awd car with its front motor removed: the same body, tyres and rear drive unit (rwd)."""
    d = yaml.safe_load(awd_yaml.read_text())
    d.update(name="tesla_model3_awd_rear_only", drivetrain="rwd", motor=d.pop("rear_motor"),
             driveline=d.pop("rear_driveline"))
    d.pop("rear_torque_share", None)
    out.write_text(yaml.safe_dump(d))
    return out


@pytest.mark.slow
def test_awd_out_accelerates_its_rear_motor_alone_on_high_mu(tmp_path):
    """Traction from both axles: on mu 1.0 the awd car covers more distance in 3 s than the same car with
    only its rear motor, both under pre_nmpc (each keeps its driven wheels' slip near the reference)."""
    rear_only = _rear_only(ROOT / "configs/vehicles/tesla_model3_awd.yaml", tmp_path / "rear_only.yaml")
    base = load_scenario("mu_step_awd")
    dry = {"friction": dataclasses.replace(base.friction, segments=[(0.0, 1.0)]), "duration_s": 3.0}
    awd = _run(load_scenario("mu_step_awd", **dry), "pre_nmpc", tmp_path / "awd")
    rwd = _run(load_scenario("mu_step_awd", vehicle=str(rear_only), **dry), "pre_nmpc", tmp_path / "rwd")
    d_awd, d_rwd = awd["metrics"]["distance_3s_m"], rwd["metrics"]["distance_3s_m"]
    assert rwd["vehicle"]["drivetrain"] == "rwd" and awd["vehicle"]["drivetrain"] == "awd"
    assert d_awd > d_rwd + 1.0, (d_awd, d_rwd)
    assert awd["runtime"]["solver_failures"] == 0 and rwd["runtime"]["solver_failures"] == 0


def test_awd_needs_the_rear_motor_in_the_interface_map():
    """An awd car on a map that binds one motor only (the example vehicle's) is refused at resolve, by name."""
    with pytest.raises(ConfigError, match="drivetrain awd of vehicle tesla_model3_awd"):
        resolve(load_scenario("mu_step_awd"), "pre_nmpc",
                interface=str(ROOT / "configs/interfaces/example_vehicle.yaml"))


def test_awd_vehicle_without_rear_drive_is_a_one_line_error(tmp_path):
    d = yaml.safe_load((ROOT / "configs/vehicles/tesla_model3_awd.yaml").read_text())
    d.pop("rear_motor")
    p = tmp_path / "half_awd.yaml"
    p.write_text(yaml.safe_dump(d))
    with pytest.raises(ConfigError, match=r"half_awd.yaml: rear_motor: required for drivetrain awd") as e:
        load_vehicle(p)
    assert "\n" not in str(e.value)


def test_backup_caps_each_axle_on_its_own_grip():
    """BACKUP on an awd car: each motor's torque is mu x its axle's load x R / its gear ratio x the margin,
    with the friction where that axle's wheels are (here: the front axle already on ice, the rear on tarmac)."""
    veh = load_vehicle(ROOT / "configs/vehicles/tesla_model3_awd.yaml")
    c = veh.chassis
    S = 10.0                               # CoG; the ice starts between the axles
    fmap = FrictionMap([(0.0, 1.0), (S + 0.5, 0.1)])
    cfg = BackupConfig()
    backup = TractionBackup(cfg, veh, fmap, delay_s=0.0, preview=True)   # the map (pre_nmpc's stand-in)
    est = Estimate(speed_mps=5.0, distance_m=S, ax_mps2=0.0, valid={"speed_mps": True, "distance_m": True})
    drv = DriverDemand(motor_torque_Nm=220.0, motor_torque_rear_Nm=400.0, valid=True)
    (front, rear), brake = backup.request_all(est, drv)
    fz_front, fz_rear = axle_loads_N(veh, 0.0)
    R = veh.wheel.radius_m
    # hand-derived: front axle at S + a (on ice, mu 0.1), rear axle at S - b (tarmac, mu 1.0), also at the end
    # of the look-ahead (V t)
    assert S + c.cog_to_front_axle_m > S + 0.5
    assert S - c.cog_to_rear_axle_m + est.speed_mps * backup.lookahead_s < S + 0.5
    assert front == pytest.approx(cfg.grip_margin * 0.1 * fz_front * R / veh.driveline.gear_ratio, rel=1e-9)
    assert rear == pytest.approx(min(400.0, cfg.grip_margin * 1.0 * fz_rear * R / veh.rear_driveline.gear_ratio),
                                 rel=1e-9)
    assert front < rear / 5 and brake == 0.0      # the iced axle gets a fifth of the dry one at most
