"""The first hour of a new user: bad input gives one line (flag / file / key / bus), exit code 2, no
traceback; python-can's bus arguments reach python-can as given; `hil list`, completion, the README
synopsis and Python example."""
import argparse
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import can
import can.cli
import pytest

from hil_runtime.canio.bus import UDP_MULTICAST_GROUP_V4, BusConfig, bus_call, bus_kwargs, open_bus
from hil_runtime.cli import build_parser
from hil_runtime.paths import remove_if_empty

ROOT = Path(__file__).resolve().parents[1]
NOTE = re.compile(r"^hil: (configs|DBC) from ")   # the once-per-folder note of which copy was used


def _env():
    env = {k: v for k, v in os.environ.items() if not k.startswith("CAN_")}
    env["PYTHONPATH"] = str(ROOT)   # the checkout, wherever the test runs
    return env


def hil(args, cwd):
    return subprocess.run([sys.executable, "-m", "hil_runtime.cli", *args], cwd=cwd, env=_env(),
                          capture_output=True, text=True, timeout=240)


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    dbc = (ROOT / "dbc" / "hil_vehicle.dbc").read_bytes()
    (d / "truncated.dbc").write_bytes(dbc[: dbc.index(b"BA_DEF_ ")])     # cut before its attribute definitions
    (d / "bad_override.yaml").write_text(
        "name: bad_override\nvehicle: tell_ev\nduration_s: 1.0\ncontroller: pre_nmpc\n"
        "controller_overrides: {horizon_steps: ten}\n")
    (d / "bad_key.yaml").write_text(
        "name: bad_key\nvehicle: tell_ev\nduration_s: 1.0\ncontroller: pre_nmpc\n"
        "controller_overrides: {horizon_step: 20}\n")
    return d


CASES = [   # argv, substrings the one error line must contain
    (["run", "-c", "vcan0"], ["-i/--interface", "channel='vcan0'"]),
    (["run", "--bus-kwargs", "receive_own_messages=True"], ["-i/--interface", "receive_own_messages=True"]),
    (["sim", "-b", "250000"], ["-i/--interface", "bitrate=250000"]),
    (["run", "-i", "kvaser", "-c", "0"], ["interface='kvaser'", "driver/library is missing"]),
    (["run", "-i", "kvaser"], ["interface='kvaser'", "-c/--channel"]),
    (["dbc", "--dbc", "truncated.dbc"], ["truncated.dbc", "GenMsgCycleTime", "complete"]),
    (["demo", "--delay-ms", "-5"], ["--delay-ms -5", "0 to 0.3 s"]),
    (["demo", "mu_stp"], ["scenario 'mu_stp'", "did you mean 'mu_step'", "iso3888_2", "u_turn"]),
    (["demo", "--duration-s", "0"], ["--duration-s 0", "positive"]),
    (["demo", "iso3888_2", "--controller", "pre_nmpc"], ["--controller pre_nmpc", "braking", "dt_nmpc"]),
    (["demo", "mu_step", "--controller", "dt_nmpc"], ["--controller dt_nmpc", "traction", "pre_nmpc"]),
    (["demo", "bad_override.yaml"], ["bad_override.yaml", "controller_overrides.horizon_steps",
                                     "expected an integer, got 'ten'"]),
    (["demo", "bad_key.yaml"], ["bad_key.yaml", "controller_overrides.horizon_step", "did you mean 'horizon_steps'"]),
    (["demo", "--controller", "pre-nmpc"], ["--controller", "did you mean 'pre_nmpc'"]),
    (["run", "--run-file", "nosuch"], ["run file 'nosuch'", "vcan_pre_nmpc"]),
]


FAST_CASES = {"demo mu_stp"}   # the rest: `slow` (a process start each, ~2 s)


@pytest.mark.parametrize("argv,needles", [
    pytest.param(a, n, id=" ".join(a), marks=() if " ".join(a) in FAST_CASES else pytest.mark.slow) for a, n in CASES])
def test_bad_input_is_one_line_exit_2_no_traceback(workdir, argv, needles):
    r = hil(argv, workdir)
    assert r.returncode == 2, r.stdout + r.stderr
    assert "Traceback" not in r.stderr + r.stdout
    lines = [ln for ln in r.stderr.splitlines() if not NOTE.match(ln)]
    assert len(lines) == 1 and lines[0].startswith("hil: error: "), r.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    assert "site-packages" not in lines[0]
    assert "compiling" not in r.stderr            # refused before anything compiles
    runs = workdir / "runs"                       # no empty run folder left behind
    assert not runs.exists() or not any(runs.iterdir()), list(runs.iterdir())


@pytest.mark.slow
def test_debug_shows_the_traceback(workdir):
    r = hil(["demo", "--duration-s", "0", "--debug"], workdir)
    assert r.returncode == 2 and "Traceback" in r.stderr and "hil: error: --duration-s 0" in r.stderr


def _hil_ns(argv):
    return build_parser().parse_args(["run", *argv])


def _can_cli_kwargs(argv, monkeypatch, **kwargs):
    """What python-can's own parser and create_bus_from_namespace hand to can.Bus for ``argv``
    (can.Bus replaced by a recorder: nothing is opened)."""
    ap = argparse.ArgumentParser()
    can.cli.add_bus_arguments(ap)
    seen = {}
    monkeypatch.setattr(can, "Bus", lambda **kw: seen.update(kw) or "bus")
    can.cli.create_bus_from_namespace(ap.parse_args(argv), **kwargs)
    monkeypatch.undo()
    return seen


@pytest.mark.parametrize("argv", [["-c", "vcan0"], ["--fd", "--data-bitrate", "2000000"],
                                  ["-i", "socketcan", "-c", "can1", "-b", "250000", "--fd",
                                   "--data-bitrate", "2000000"],
                                  ["-b", "125000"], ["--bus-kwargs", "receive_own_messages=True", "rx_queue_size=3"]])
def test_bus_arguments_reach_python_can_as_can_cli_parses_them(argv, monkeypatch):
    ours = bus_kwargs(None, _hil_ns(argv))
    assert ours == _can_cli_kwargs(argv, monkeypatch)
    if "--fd" in argv:
        assert ours["fd"] is True and ours["data_bitrate"] == 2_000_000
    if argv[:2] == ["-c", "vcan0"]:
        assert ours == {"single_handle": True, "channel": "vcan0"}


def test_udp_multicast_alone_maps_to_the_private_group_without_opening(monkeypatch):
    ns = _hil_ns(["-i", "udp_multicast"])
    space, base = bus_call(None, ns)
    assert vars(space) == {"interface": "udp_multicast"}
    assert base == {"channel": UDP_MULTICAST_GROUP_V4, "fd": True}      # CAN FD: the V2X patch is an FD frame
    ours = bus_kwargs(None, ns)
    # python-can's own parser given the same choices explicitly builds the same call
    assert ours == _can_cli_kwargs(["-i", "udp_multicast", "-c", UDP_MULTICAST_GROUP_V4],
                                   monkeypatch, fd=True)
    cfg = can.util.load_config(config={k: v for k, v in ours.items() if k != "single_handle"})
    assert cfg["interface"] == "udp_multicast" and cfg["channel"] == UDP_MULTICAST_GROUP_V4
    # --fd and -c on the command line win over the defaults
    ours = bus_kwargs(None, _hil_ns(["-i", "udp_multicast", "-c", "239.74.163.9", "--fd"]))
    assert ours["channel"] == "239.74.163.9" and ours["fd"] is True


def test_open_bus_passes_every_argument_to_a_real_virtual_bus():
    ns = _hil_ns(["-i", "virtual", "-c", "cli-chan", "-b", "500000", "--fd", "--data-bitrate", "2000000",
                  "--bus-kwargs", "rx_queue_size=7"])
    bus = open_bus(BusConfig(interface="socketcan", channel="yaml-chan"), ns)
    try:
        assert isinstance(bus, can.interfaces.virtual.VirtualBus)
        assert bus.channel_id == "cli-chan"          # the argument wins over the run file's bus section
        assert bus.queue.maxsize == 7                # --bus-kwargs reached the interface
    finally:
        bus.shutdown()
    bus = open_bus(BusConfig(interface="virtual", channel="yaml-only"), _hil_ns([]))
    try:
        assert bus.channel_id == "yaml-only"         # nothing on the command line: the run file's bus
    finally:
        bus.shutdown()


def test_remove_if_empty_keeps_folders_with_data(tmp_path):
    (tmp_path / "a" / "sub").mkdir(parents=True)
    (tmp_path / "a" / "bus.log").write_text("")
    assert remove_if_empty(tmp_path / "a") and not (tmp_path / "a").exists()
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "bus.log").write_text("(0.0) can0 123#00\n")
    assert not remove_if_empty(tmp_path / "b") and (tmp_path / "b" / "bus.log").exists()


@pytest.mark.slow
def test_hil_list_every_kind_one_line_each(tmp_path):
    r = hil(["list"], tmp_path)
    assert r.returncode == 0, r.stderr
    for kind in ("scenarios:", "sets:", "controllers:", "vehicles:", "tracks:", "interfaces:"):
        assert kind in r.stdout
    lines = {ln.split()[0]: ln for ln in r.stdout.splitlines() if ln.startswith("  ") and ln.split()}
    assert "[traction, pre_nmpc]" in lines["mu_step"] and "[braking]" in lines["dt_nmpc"]
    assert "[traction, braking]" in lines["passive"]
    assert "Renault Twizy" in lines["zebra_twizy"] and "200 m straight" in lines["straight"]
    assert "Delay sweep" in lines["mu_step_delay_sweep"]
    r = hil(["list", "sets", "--names"], tmp_path)
    assert r.stdout.split() == ["braking_set", "mu_step_delay_sweep"]
    r = hil(["list", "interfaces"], tmp_path)      # the interface maps, with their description
    assert r.returncode == 0 and "hil_vehicle      dbc/hil_vehicle.dbc" in r.stdout and "example_vehicle" in r.stdout


@pytest.mark.slow
def test_working_directory_configs_and_dbc_win_and_are_named(tmp_path):
    (tmp_path / "configs" / "scenarios").mkdir(parents=True)
    text = (ROOT / "configs" / "scenarios" / "mu_step.yaml").read_text()
    text = re.sub(r"^description:.*$", 'description: "my edited copy"', text, flags=re.M)
    (tmp_path / "configs" / "scenarios" / "mu_step.yaml").write_text(text)
    (tmp_path / "dbc").mkdir()
    shutil.copy(ROOT / "dbc" / "hil_vehicle.dbc", tmp_path / "dbc")
    r = hil(["list", "scenarios"], tmp_path)
    assert "my edited copy" in r.stdout and "iso3888_2" in r.stdout   # the rest from the package's copy
    r = hil(["demo", "mu_step", "--controller", "dt_nmpc"], tmp_path)  # resolves, then refuses fast
    assert f"hil: configs from {tmp_path.resolve() / 'configs'} (working directory)" in r.stderr
    r = hil(["dbc"], tmp_path)
    assert r.returncode == 0 and r.stdout.startswith(f"DBC {tmp_path.resolve() / 'dbc' / 'hil_vehicle.dbc'}")
    assert "hil: DBC from" in r.stderr


@pytest.mark.slow
def test_bash_completion_script_completes_commands_options_and_choices(tmp_path):
    bash = shutil.which("bash")
    if bash is None:
        pytest.skip("no bash")
    script = tmp_path / "hil.bash"
    script.write_text(hil(["completion", "bash"], tmp_path).stdout)

    def complete(*words):
        cmd = (f"source {script}; COMP_WORDS=({' '.join(words)}); COMP_CWORD={len(words) - 1}; _hil; "
               'printf "%s\\n" "${COMPREPLY[@]}"')
        return subprocess.run([bash, "-c", cmd], capture_output=True, text=True, timeout=30).stdout.split()

    assert "demo" in complete("hil", "de") and "list" in complete("hil", "li")
    assert complete("hil", "demo", "--contr") == ["--controller"]
    assert complete("hil", "demo", "--controller", "pre") == ["pre_nmpc"]
    assert complete("hil", "run", "-i", "socket") == ["socketcan", "socketcand"]
    assert complete("hil", "list", "veh") == ["vehicles"]


def test_readme_synopsis_matches_the_parser():
    sys.path.insert(0, str(ROOT / "tools"))
    try:
        import cli_synopsis
    finally:
        sys.path.pop(0)
    readme = (ROOT / "README.md").read_text()
    assert cli_synopsis.block() in readme, \
        "README command synopsis is stale: python tools/cli_synopsis.py --update README.md"


def test_readme_python_example_runs(tmp_path, monkeypatch):
    readme = (ROOT / "README.md").read_text()
    section = readme.split("## Python API", 1)[1]
    code = section.split("```python\n", 1)[1].split("```", 1)[0]
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "README.md", "exec"), {})
    assert (tmp_path / "runs" / "api_example" / "runtime_trace.arrows").exists()


def test_compile_progress_prints_elapsed_time_while_the_body_runs():
    import io
    import time

    from hil_runtime.codegen import compile_progress
    out = io.StringIO()
    with compile_progress("qp_stages", every_s=0.05, stream=out):
        deadline = time.monotonic() + 30.0      # wait for the background thread's line (no timing asserted)
        while "compiling qp_stages:" not in out.getvalue() and time.monotonic() < deadline:
            time.sleep(0.01)
    lines = out.getvalue().splitlines()
    assert re.fullmatch(r"hil_runtime: compiling qp_stages: \d+ s \.\.\.", lines[0])
    assert re.fullmatch(r"hil_runtime: compiled qp_stages in \d+ s", lines[-1])
