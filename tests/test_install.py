"""The installed `hil` command works outside the checkout (configs and DBC come with the package)."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

import hil_runtime
from hil_runtime.config.scenario import load_run_file
from hil_runtime.paths import configs_dir

HIL = Path(sys.executable).with_name("hil")


def _hil(args, cwd):
    exe = [str(HIL)] if HIL.exists() else [sys.executable, "-m", "hil_runtime.cli"]
    return subprocess.run(exe + args, cwd=cwd, capture_output=True, text=True, timeout=300,
                          env=dict(os.environ, PYTHONPATH=""))


@pytest.mark.slow
def test_hil_help_and_dbc_report_from_any_folder(tmp_path):
    r = _hil(["--help"], tmp_path)
    assert r.returncode == 0 and "demo" in r.stdout and "dbc" in r.stdout
    r = _hil(["dbc"], tmp_path)
    assert r.returncode == 0 and "Bus load" in r.stdout and "WHEEL_SPEEDS_FRONT" in r.stdout
    r = _hil(["run", "--help"], tmp_path)
    assert "--interface" in r.stdout and "--bus-kwargs" in r.stdout and "--bitrate" in r.stdout


@pytest.mark.slow
def test_hil_demo_runs_from_outside_the_checkout(tmp_path):
    r = _hil(["demo", "--duration-s", "1.5", "--out", str(tmp_path / "run")], tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    for name in ("bus.log", "recording.rrd", "runtime_trace.arrows", "truth_trace.arrows", "summary.json"):
        assert (tmp_path / "run" / name).exists(), name
    assert "peak front slip" in r.stdout and "open the recording: rerun" in r.stdout


def test_every_config_file_loads_and_run_files_name_valid_choices():
    for p in configs_dir().rglob("*.yaml"):
        assert isinstance(yaml.safe_load(p.read_text()), dict), p
    for p in (configs_dir() / "runs").glob("*.yaml"):
        load_run_file(p)


def test_packages_listed_in_pyproject_cover_every_source_folder():
    root = Path(hil_runtime.__file__).resolve().parents[1]
    if not (root / "pyproject.toml").exists():
        pytest.skip("installed package, no checkout here")
    listed = (root / "pyproject.toml").read_text()
    for init in list((root / "hil_runtime").rglob("__init__.py")) + list((root / "sim_ecu").rglob("__init__.py")):
        pkg = ".".join(init.parent.relative_to(root).parts)
        assert f'"{pkg}"' in listed, f"{pkg} missing from [tool.setuptools] packages"
    _ = shutil


@pytest.mark.slow
def test_bench_codec_runs_from_an_installed_package(tmp_path):
    r = _hil(["bench", "codec"], tmp_path)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "ratio ours / raw" in r.stdout and "checkout" not in r.stdout


@pytest.mark.slow
def test_installed_hil_prefers_the_working_directory_configs_and_says_so(tmp_path):
    (tmp_path / "configs" / "scenarios").mkdir(parents=True)
    src = configs_dir() / "scenarios" / "mu_step.yaml"
    data = yaml.safe_load(src.read_text())
    data["description"] = "edited in ./configs"
    (tmp_path / "configs" / "scenarios" / "mu_step.yaml").write_text(yaml.safe_dump(data))
    r = _hil(["list", "scenarios"], tmp_path)
    assert r.returncode == 0 and "edited in ./configs" in r.stdout and "u_turn" in r.stdout
    r = _hil(["demo", "mu_step", "--controller", "dt_nmpc"], tmp_path)   # resolves the name, then refuses fast
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert f"configs from {(tmp_path / 'configs').resolve()} (working directory)" in r.stderr
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())
