"""hil replay: a recorded demo bus log through the runtime reproduces every request bit for bit, from
.log, .blf and .asc copies and without the lockstep ticks; a changed controller setting is caught with
the first difference named; `hil replay --check` gates on it with its exit code."""
import shutil
from pathlib import Path

import can
import numpy as np
import pytest

from hil_runtime.canio.secoc import RUN_KEY_FILE
from hil_runtime.cli import main
from hil_runtime.interface import load_interface
from hil_runtime.plan import resolve
from hil_runtime.harness.replay import replay, runtime_frame_ids
from hil_runtime.harness.lockstep import run_lockstep

SIM_TICK_ID = 0x001


@pytest.fixture(scope="module")
def demo_run(tmp_path_factory, scenario):
    out = tmp_path_factory.mktemp("demo")
    return run_lockstep(resolve(scenario("mu_step", duration_s=1.5), "pre_nmpc"), out)


def _copy(src, dst, keep=lambda m: True):
    """A copy of a bus log (another format by the suffix), with the run's SecOC key beside it."""
    writer = can.Logger(str(dst))
    for m in can.LogReader(str(src)):
        if keep(m):
            writer.on_message_received(m)
    writer.stop()
    key = Path(src).parent / RUN_KEY_FILE
    if key.exists() and Path(dst).parent != Path(src).parent:
        shutil.copy(key, Path(dst).parent / RUN_KEY_FILE)
    return dst


def test_a_short_passive_log_replays_identically(scenario, tmp_path):
    """Fast tier: the whole path on a 0.3 s passive run."""
    res = run_lockstep(resolve(scenario("mu_step", duration_s=0.3), "passive"), tmp_path / "run")
    report, _ = replay(res.files["bus_log"], resolve(res.scenario, "passive"), tmp_path / "out")
    assert report.ticks == 30 and report.identical and report.compared == report.recorded_runtime_frames > 60
    first, _ = replay(res.files["bus_log"], resolve(res.scenario, "passive"), tmp_path / "first", duration_s=0.1)
    assert first.ticks == 10 and first.compared == first.recorded_runtime_frames and first.differing == 0
    # a drive without the runtime on the bus: nothing to compare, what it would send is counted, not held
    drive = _copy(res.files["bus_log"], tmp_path / "drive.log",
                  keep=lambda m: m.arbitration_id not in runtime_frame_ids(load_interface()))
    alone, _ = replay(drive, resolve(res.scenario, "passive"), tmp_path / "alone")
    assert alone.recorded_runtime_frames == 0 and alone.compared == 0 and not alone.identical
    assert alone.unmatched_replayed == alone.frames_sent == report.frames_sent


@pytest.mark.slow
@pytest.mark.parametrize("suffix", [".log", ".blf", ".asc"])
def test_replay_of_a_demo_log_reproduces_every_request_bit_for_bit(demo_run, tmp_path, suffix):
    log = demo_run.files["bus_log"]
    if suffix != ".log":
        log = _copy(log, tmp_path / f"bus{suffix}")
    report, node = replay(log, resolve(demo_run.scenario, "pre_nmpc"), tmp_path / "out")
    assert report.ticks == 150 and not report.synthetic_ticks
    assert report.identical, report.to_dict()
    assert report.compared == report.recorded_runtime_frames == report.frames_sent >= 3 * 150
    replayed = node.trace.arrays()
    for key in ("torque_request_Nm", "brake_request_bar", "slip_ratio_FL", "mode", "info_tau_plan_Nm"):
        if key in demo_run.runtime:
            assert np.array_equal(replayed[key], demo_run.runtime[key], equal_nan=True), key


@pytest.mark.slow
def test_a_log_without_lockstep_ticks_replays_on_its_timestamps(demo_run, tmp_path):
    log = _copy(demo_run.files["bus_log"], tmp_path / "drive.log", keep=lambda m: m.arbitration_id != SIM_TICK_ID)
    report, _ = replay(log, resolve(demo_run.scenario, "pre_nmpc"), tmp_path / "out")
    assert report.synthetic_ticks and report.ticks == 150
    assert report.identical, report.to_dict()
    first, _ = replay(log, resolve(demo_run.scenario, "pre_nmpc"), tmp_path / "first", duration_s=0.5)
    assert first.ticks == 50 and first.differing == 0 and first.compared >= 3 * 50


@pytest.mark.slow
def test_a_changed_setting_is_caught_with_the_first_difference(demo_run, tmp_path):
    report, _ = replay(demo_run.files["bus_log"],
                       resolve(demo_run.scenario, "pre_nmpc", cli_overrides={"delay_margin_s": 0.05}), tmp_path / "out")
    assert not report.identical and report.differing > 0
    d = report.first_difference
    assert d.message == "MOTOR_TORQUE_REQUEST" and d.signal == "TorqueRequest" and d.recorded != d.replayed
    assert 0 <= d.tick < 150


@pytest.mark.slow
def test_hil_replay_check_exit_codes(demo_run, tmp_path, capsys):
    log = str(demo_run.files["bus_log"])
    assert main(["replay", log, "--check", "--out", str(tmp_path / "same")]) == 0
    assert "check: identical:" in capsys.readouterr().out
    assert main(["replay", log, "--check", "--set", "delay_margin_s=0.05", "--out", str(tmp_path / "changed")]) == 1
    out = capsys.readouterr().out
    assert "check: DIFFERENT: first at tick " in out and "MOTOR_TORQUE_REQUEST.TorqueRequest recorded" in out
    assert (tmp_path / "changed" / "replay.json").exists() and (tmp_path / "changed" / "runtime_trace.arrows").exists()


@pytest.mark.slow
def test_hil_replay_names_a_changed_hpipm_build(demo_run, tmp_path, capsys, monkeypatch):
    """A log recorded with one HPIPM/BLASFEO build and replayed with the other says so (the requests may
    then differ in the last bits); with the same build there is no such line."""
    from hil_runtime.nmpc import blas_builds
    missing = blas_builds.cpu_missing()
    if missing:
        pytest.skip(f"only one HPIPM/BLASFEO build on this machine: the CPU lacks {', '.join(missing)}")
    log = str(demo_run.files["bus_log"])
    used = demo_run.summary["runtime"]["solver"]["hpipm"]
    other = "casadi" if used.startswith("acados") else "acados"
    monkeypatch.setenv("HIL_BLASFEO", other)
    main(["replay", log, "--out", str(tmp_path / "other")])
    out = capsys.readouterr().out
    assert f"note: the recorded run solved its QPs with {used}, this replay with {other} (" in out
    monkeypatch.delenv("HIL_BLASFEO")
    assert main(["replay", log, "--out", str(tmp_path / "same")]) == 0
    assert "note: the recorded run solved its QPs" not in capsys.readouterr().out


@pytest.mark.slow
def test_hil_replay_names_a_changed_qp_form(demo_run, tmp_path, capsys):
    """Replayed with the slack inputs kept in the QP (not HPIPM soft constraints): the replay says the QP
    form differs from the recorded run's, and the requests are the same on the bus (the DBC's 0.1 Nm steps
    are far coarser than the two QPs' difference, measured bit for bit)."""
    recorded = demo_run.summary["runtime"]["solver"]
    assert recorded["soft_slacks"] == 2
    log = str(demo_run.files["bus_log"])
    rc = main(["replay", log, "--check", "--set", "qp_soft_slacks=false", "--out", str(tmp_path / "form")])
    out = capsys.readouterr().out
    assert "note: the recorded run's QP form was " in out and "soft_slacks 2" in out and "soft_slacks 0" in out
    assert "note: the recorded run solved its QPs with" not in out
    assert rc == 0 and "check: identical: " in out and "runtime frames, bit for bit" in out


def test_hil_replay_errors_name_what_is_missing(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "nope.log")]) == 2
    assert "nope.log: no such bus log" in capsys.readouterr().err
    lone = tmp_path / "lone.log"
    lone.write_text("(0.000000) can0 001#0000000000000000 R\n")
    assert main(["replay", str(lone)]) == 2
    assert "give --scenario NAME" in capsys.readouterr().err


@pytest.mark.slow
def test_a_log_of_another_vehicle_layout_replays_through_its_map(scenario, tmp_path, capsys):
    """`hil replay LOG --check` on the example layout's log (profile-5 requests, Motorola signals): the map
    comes from the run's summary, every request is reproduced bit for bit; a changed setting names the
    example DBC's message and signal."""
    res = run_lockstep(resolve(scenario("mu_step", duration_s=0.6), "pre_nmpc", interface="example_vehicle"),
                       tmp_path / "run")
    log = str(res.files["bus_log"])
    assert main(["replay", log, "--check", "--out", str(tmp_path / "same")]) == 0
    assert "check: identical" in capsys.readouterr().out
    assert main(["replay", log, "--map", "example_vehicle", "--check", "--set", "delay_margin_s=0.05",
                 "--out", str(tmp_path / "changed")]) == 1
    out = capsys.readouterr().out
    assert "check: DIFFERENT: first at tick" in out and "RCP_MOT_CMD.RCP_TrqReq" in out, out
