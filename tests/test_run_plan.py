"""A run is resolved once: every section of a scenario is typed and checked by ``plan.resolve`` before anything
is built or compiled, each error naming the scenario file and the key."""
import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from hil_runtime.config.loader import ConfigError
from hil_runtime.config.scenario import load_scenario
from hil_runtime.paths import resolve_config
from hil_runtime.plan import RunPlan, resolve

ROOT = Path(__file__).resolve().parents[1]
BASE = yaml.safe_load(resolve_config("mu_step", "scenarios").read_text())

# (section, edit of the mu_step scenario, the key the error names, words of the message)
BAD = [
    ("top level", {"duraton_s": 3.0}, "duraton_s", "unknown key (did you mean 'duration_s'?)"),
    ("top level", {"tick_s": "fast"}, "tick_s", "expected"),
    ("friction", {"friction": {"segments": [[0.0, 1.0], [3.5, 2.5]]}}, "friction.segments[1]", "mu in (0, 1.5]"),
    ("driver", {"driver": {"mode": "full_throttle", "throttle_start": 0.0}}, "driver.throttle_start",
     "unknown key (did you mean 'throttle_start_s'?)"),
    ("driver", {"driver": {"mode": "flat_out"}}, "driver.mode", "expected one of"),
    ("sensors", {"sensors": {"noise": {"wheel_speed_rad_s": "big"}}}, "sensors.noise.wheel_speed_rad_s", "expected"),
    ("sensors", {"sensors": {"dropout": {"imu": 1.5}}}, "sensors.dropout.imu", "expected 0 <= value < 1"),
    ("v2x", {"v2x": {"rate_hz": 0.0}}, "v2x.rate_hz", "expected 0 < rate_hz <= 100 Hz"),
    ("v2x", {"v2x": {"lose": 0.1}}, "v2x.lose", "unknown key (did you mean 'loss'?)"),
    ("safety", {"safety": {"recovery_cycle": 3}}, "safety.recovery_cycle", "unknown key"),
    ("safety", {"safety": {"e2e_messages": {"NO_SUCH_FRAME": {}}}}, "safety.e2e_messages.NO_SUCH_FRAME",
     "not a message the runtime receives"),
    ("model_mismatch", {"model_mismatch": {"mas": 1.1}}, "model_mismatch.mas", "did you mean 'mass'"),
    ("model_mismatch", {"model_mismatch": {"mass": 9.0}}, "model_mismatch.mass", "from 0.2 to 5"),
    ("faults", {"faults": [{"type": "drop", "message": "NO_SUCH_FRAME", "start_s": 1.0, "rate": 0.5}]},
     "faults[0].message", "no message 'NO_SUCH_FRAME'"),
    ("controller_overrides", {"controller_overrides": {"horizon_step": 20}}, "controller_overrides.horizon_step",
     "unknown key"),
]


def _scenario(tmp_path: Path, edit: dict) -> Path:
    p = tmp_path / "bad_scenario.yaml"
    p.write_text(yaml.safe_dump({**BASE, **edit}))
    return p


@pytest.mark.parametrize("section, edit, key, words", BAD, ids=[f"{b[0]}:{b[2]}" for b in BAD])
def test_a_bad_value_in_any_section_fails_at_resolve_naming_file_and_key(tmp_path, section, edit, key, words):
    path = _scenario(tmp_path, edit)
    with pytest.raises(ConfigError) as err:
        resolve(load_scenario(path), "pre_nmpc")
    assert err.value.source == str(path)
    assert err.value.path.startswith(key), str(err.value)
    assert words in err.value.message, str(err.value)


def test_the_cli_refuses_a_bad_section_before_building_or_compiling_anything(tmp_path):
    """`hil demo` on a scenario with a bad sensors value: one line naming file and key, exit 2, no run folder
    content and no compile (the NMPC would print `compiling` on an empty cache)."""
    path = _scenario(tmp_path, {"sensors": {"dropout": {"imu": 1.5}}})
    out = tmp_path / "run"
    res = subprocess.run([sys.executable, "-m", "hil_runtime.cli", "demo", str(path), "--out", str(out)],
                         capture_output=True, text=True, timeout=120, cwd=tmp_path,
                         env={"PYTHONPATH": str(ROOT), "HIL_CACHE_DIR": str(tmp_path / "empty_cache"),
                              "PATH": "/usr/bin:/bin"})
    assert res.returncode == 2, res.stderr
    assert res.stderr.strip().splitlines()[-1] == (f"hil: error: {path}: sensors.dropout.imu: expected 0 <= value "
                                                   "< 1, got 1.5")
    assert "compiling" not in res.stderr
    assert not (tmp_path / "empty_cache").exists() and not (out.exists() and any(out.iterdir()))


def test_the_plan_holds_every_section_typed():
    plan = resolve(load_scenario("mu_step"), "pre_nmpc")
    assert isinstance(plan, RunPlan)
    sim = plan.sim                                                  # the vehicle side: no controller in it
    assert sim.driver.mode == "full_throttle" and sim.driver.max_motor_torque_Nm == 280.0   # vehicle + scenario
    assert sim.sensors.seed == 1 and sim.sensors.noise.wheel_speed_rad_s == 0.01
    assert sim.v2x.enabled and plan.safety.recovery_cycles >= 1
    assert sim.powertrain_delay_s == 0.1 and plan.controller_delay_s == 0.1
    assert plan.n_ticks == 400 and plan.interface.tick.name == "SIM_TICK"
    with pytest.raises(dataclasses.FrozenInstanceError):
        plan.controller = "nmpc"
    assert plan.sim.interface is plan.interface and plan.sim.faults == () and plan.runtime_faults == ()
