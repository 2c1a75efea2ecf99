"""Controller config: one source per default, `hil config show` with the source of each value,
one validated override path, the controller registry against the DBC."""
from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import cantools
import pytest

from hil_runtime.config.loader import ConfigError, load_yaml
from hil_runtime.config.scenario import CONTROLLERS, load_scenario
from hil_runtime.control.factory import make_controller, resolve_controller_config
from hil_runtime.control.registry import CONTROLLER_IDS, REGISTRY, check_dbc_ids, config_class
from hil_runtime.control.show import show_lines
from hil_runtime.control.traction import TractionNMPCConfig, load_traction_config
from hil_runtime.paths import resolve_config
from hil_runtime.preview.friction import FrictionMap
from hil_runtime.scenario_parts import scenario_vehicle

ROOT = Path(__file__).resolve().parents[1]


def _line(lines, key):
    hits = [ln for ln in lines if ln.split()[:1] == [key]]
    assert len(hits) == 1, lines
    return hits[0]


@pytest.mark.parametrize("name", ["nmpc", "pre_nmpc", "dt_nmpc"])
def test_controller_yaml_states_only_what_differs(name):
    cls = config_class(name)
    defaults = {f.name: f.default for f in dataclasses.fields(cls) if f.default is not dataclasses.MISSING}
    data = load_yaml(resolve_config(name, "controllers"))
    same = [k for k, v in data.items() if k in defaults and defaults[k] == v and k != "name"]
    assert not same, f"{name}.yaml restates dataclass defaults: {same}"
    assert set(data) <= {"name", "preview", "delay_margin_s"}


def test_show_names_each_source():
    lines = show_lines("dt_nmpc", "iso3888_2", {"reroll_threshold_Nm": 40})
    assert "dt_nmpc (BrakingNMPCConfig), scenario iso3888_2" in lines[0]
    assert "iso3888_2.yaml: controller_overrides.safety_factor" in _line(lines, "safety_factor")
    assert " 1.0 " in _line(lines, "safety_factor")
    assert _line(lines, "horizon_steps").endswith("dataclass default")
    assert "command line --set: reroll_threshold_Nm" in _line(lines, "reroll_threshold_Nm")
    assert len(lines) == 1 + len(dataclasses.fields(config_class("dt_nmpc")))
    pre = show_lines("pre_nmpc", "mu_step")
    assert "pre_nmpc.yaml: delay_margin_s" in _line(pre, "delay_margin_s")
    assert "cog_to_front_axle_m" in _line(pre, "map_offset_m")
    assert "powertrain delay" in _line(pre, "delay_compensation_s")


@pytest.mark.slow
def test_cli_config_show():
    out = subprocess.run([sys.executable, "-m", "hil_runtime.cli", "config", "show", "dt_nmpc", "--scenario",
                          "iso3888_2", "--set", "failure_hold_ticks=5"], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert "command line --set: failure_hold_ticks" in _line(out.stdout.splitlines(), "failure_hold_ticks")
    bad = subprocess.run([sys.executable, "-m", "hil_runtime.cli", "config", "show", "dt_nmpc",
                          "--set", "safety_factor=2"], capture_output=True, text=True, cwd=ROOT)
    assert bad.returncode != 0 and "command line --set: safety_factor" in bad.stderr


def test_override_errors_name_the_file_that_set_the_value(tmp_path):
    with pytest.raises(ConfigError, match=r"iso3888_2\.yaml: controller_overrides\.safety_factor: expected 0 < F_s"):
        resolve_controller_config("dt_nmpc", overrides={"safety_factor": 2.0},
                                  source=str(ROOT / "configs/scenarios/iso3888_2.yaml"))
    with pytest.raises(ConfigError, match=r"controller_overrides\.horizon_steps: expected an integer"):
        resolve_controller_config("nmpc", overrides={"horizon_steps": "ten"}, source="x.yaml")
    bad = tmp_path / "nmpc.yaml"
    bad.write_text("name: nmpc\npreview: false\nsubsteps: 0\n")
    with pytest.raises(ConfigError, match=rf"{bad.name}: substeps: expected >= 1"):
        load_traction_config(bad)
    with pytest.raises(ConfigError, match=r"x\.yaml: controller_overrides\.implicit_substeps: expected >= 0 \(0"):
        resolve_controller_config("pre_nmpc", overrides={"implicit_substeps": -1}, source="x.yaml")
    with pytest.raises(ConfigError, match=r"controller_overrides\.implicit_slip_share: expected 0 to 1"):
        resolve_controller_config("pre_nmpc", overrides={"implicit_slip_share": 1.5}, source="x.yaml")


def test_changed_default_reaches_every_user(monkeypatch):
    """A new dataclass default shows in `hil config show`, the loaded config and the built controller."""
    # a solver option, not a model constant: the controller builds from the compile cache (no new C code)
    field = TractionNMPCConfig.__dataclass_fields__["qp_iter_max"]
    monkeypatch.setattr(field, "default", 37)
    line = _line(show_lines("nmpc", "mu_step"), "qp_iter_max")
    assert " 37 " in line and line.endswith("dataclass default")
    assert load_traction_config(resolve_config("nmpc", "controllers")).qp_iter_max == 37
    sc = load_scenario("mu_step")
    veh = scenario_vehicle(sc)
    cfg = resolve_controller_config("nmpc", vehicle=veh, delay_s=0.1, source=sc.source).config
    ctrl = make_controller("nmpc", cfg, veh, FrictionMap([(0.0, 1.0)]), period_s=0.01)
    assert ctrl.cfg.qp_iter_max == 37
    assert ctrl.solver.opts.qp_options["hpipm"]["iter_max"] == 37     # and the QP solver gets it


def test_registry_matches_dbc_and_consumers():
    db = cantools.database.load_file(str(ROOT / "dbc/hil_vehicle.dbc"))
    table = db.get_message_by_name("RUNTIME_STATUS").get_signal_by_name("ControllerId").choices
    assert check_dbc_ids(table) == ""
    assert "registry" in check_dbc_ids({0: "passive"})
    from hil_runtime.cli.common import CONTROLLER_CHOICES
    from hil_runtime.control.registry import NEEDED_INPUTS
    from hil_runtime.runtime.node import CONTROLLER_IDS as NODE_IDS
    assert CONTROLLERS == CONTROLLER_CHOICES == tuple(REGISTRY)
    assert NODE_IDS is CONTROLLER_IDS and set(NEEDED_INPUTS) == set(REGISTRY)
