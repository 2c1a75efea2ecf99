"""`hil sweep`: sweep files (axes, designs, key paths, case ids), the Dask runner (1 vs 2 workers, resume,
failed runs, --scheduler) and the plots. Real runs: the passive controller on 0.3 s of mu_step."""
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from hil_runtime import cli
from hil_runtime.config.loader import ConfigError
from hil_runtime.paths import configs_dir
from hil_runtime.studies.sweep.design import build_scenario, case_id, load_sweep
from hil_runtime.studies.sweep.plots import label, plot_table
from hil_runtime.studies.sweep.runner import SweepRun, _design_error, run_case, run_sweep
from hil_runtime.studies.sweep.table import TIMING_COLUMNS, read_csv, read_parquet, same, write_csv

ROOT = Path(__file__).resolve().parents[1]
TINY = yaml.safe_load((configs_dir() / "sweeps" / "tiny.yaml").read_text())


def _sweep_file(tmp_path, name="s", **keys) -> Path:
    data = {"scenario": "mu_step", "controller": "passive", "base": {"duration_s": 0.3}, **keys}
    p = tmp_path / f"{name}.yaml"
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    return p


def _error(tmp_path, **keys) -> ConfigError:
    with pytest.raises(ConfigError) as ei:
        load_sweep(_sweep_file(tmp_path, **keys))
    assert str(tmp_path / "s.yaml") in str(ei.value)
    return ei.value


def _comparable(rows):
    return [{k: v for k, v in r.items() if k not in TIMING_COLUMNS} for r in rows]


def _assert_same_table(a, b):
    a, b = _comparable(a), _comparable(b)
    assert [r["case_id"] for r in a] == [r["case_id"] for r in b]
    for ra, rb in zip(a, b):
        assert set(ra) == set(rb)
        diff = {k: (ra[k], rb[k]) for k in ra if not same(ra[k], rb[k])}
        assert not diff, (ra["case_id"], diff)


# ---- sweep files ---------------------------------------------------------------------------------

def test_design_sizes_grid_cases_random_lhs(tmp_path):
    grid = load_sweep(_sweep_file(tmp_path, controller=["pre_nmpc", "nmpc"], repeats=2, axes={
        "powertrain_delay_s": {"range": [0.0, 0.2], "step": 0.025},
        "controller_overrides.horizon_steps": {"range": [10, 30], "count": 3}}))
    assert len(grid.cases) == 9 * 3 * 2 * 2
    assert sorted({c.values["powertrain_delay_s"] for c in grid.cases})[:3] == [0.0, 0.025, 0.05]
    assert sorted({c.values["controller_overrides.horizon_steps"] for c in grid.cases}) == [10, 20, 30]
    assert {c.seed for c in grid.cases} == {1, 2} and grid.axes == ["powertrain_delay_s",
                                                                     "controller_overrides.horizon_steps"]
    c = grid.cases[-1]
    assert c.data["sensors"]["seed"] == 2 and c.data["controller_overrides"] == {"horizon_steps": 30}
    assert isinstance(c.data["controller_overrides"]["horizon_steps"], int)

    cases = load_sweep(_sweep_file(tmp_path, design="cases", cases=[
        {"powertrain_delay_s": 0.05}, {"friction.segments[1][1]": 0.2}, {"powertrain_delay_s": 0.1, "tick_s": 0.005}]))
    assert len(cases.cases) == 3 and cases.axes == ["powertrain_delay_s", "friction.segments[1][1]", "tick_s"]
    sc = build_scenario(cases.cases[1])
    assert sc.friction.segments == [(0.0, 1.0), (3.5, 0.2)] and sc.duration_s == 0.3

    rnd = load_sweep(_sweep_file(tmp_path, design="random", count=7, seed=3,
                                 axes={"powertrain_delay_s": {"range": [0.0, 0.2]}}))
    assert len(rnd.cases) == 7 and all(0.0 <= c.values["powertrain_delay_s"] <= 0.2 for c in rnd.cases)

    lhs = load_sweep(_sweep_file(tmp_path, design="lhs", count=8, seed=1, controller=["nmpc", "pre_nmpc"], axes={
        "powertrain_delay_s": {"range": [0.0, 0.2]}, "sensors.bias.gps_position_m": {"range": [-5, 5]}}))
    assert len(lhs.cases) == 16
    delays = sorted(c.values["powertrain_delay_s"] for c in lhs.cases if c.controller == "nmpc")
    assert [int(d / 0.2 * 8) for d in delays] == list(range(8))          # one point per stratum
    again = load_sweep(tmp_path / "s.yaml")
    assert [c.values for c in again.cases] == [c.values for c in lhs.cases]   # seeded


def test_shipped_sweep_files_load():
    for name, full, quick in (("localisation_error", 198, 9), ("fig4_delay", 36, 6), ("tiny", 4, None)):
        assert len(load_sweep(name).cases) == full, name
        if quick:
            assert len(load_sweep(name, quick=True).cases) == quick, name
    fig4 = load_sweep("fig4_delay")
    assert fig4.axes == ["powertrain_delay_s", "controller_overrides.horizon_steps"]
    n50 = next(c for c in fig4.cases if c.values["controller_overrides.horizon_steps"] == 50)
    assert n50.data["controller_overrides"] == {"horizon_steps": 50, "step_s": 0.005, "substeps": 5,
                                                "substep_variants": [3, 2, 1], "implicit_substeps": 1,
                                                "localisation_margin_m": 0.0}
    assert n50.data["perfect_sensors"] is True and n50.data["friction"]["known_to_runtime"] is True   # the paper's
    loc = load_sweep("localisation_error")
    assert sorted({c.values["sensors.bias.gps_position_m"] for c in loc.cases}) == [float(v) for v in range(-5, 6)]


def test_case_ids_are_stable_and_distinct(tmp_path):
    a = load_sweep(_sweep_file(tmp_path, axes={"powertrain_delay_s": [0.05, 0.1]}))
    b = load_sweep(_sweep_file(tmp_path, axes={"powertrain_delay_s": [0.05, 0.1, 0.15]}))   # one value more
    assert len({c.id for c in b.cases}) == 3 and all(len(c.id) == 12 for c in b.cases)
    assert [c.id for c in a.cases] == [c.id for c in b.cases[:2]]
    assert a.cases[0].id == case_id("mu_step", "passive", {"powertrain_delay_s": 0.05}, 1, {"duration_s": 0.3})
    assert case_id("mu_step", "passive", {"powertrain_delay_s": 0.1}, 1) == "7a58456c31b1"   # the format is fixed
    assert case_id("mu_step", "passive", {"x": 0}, 1) == case_id("mu_step", "passive", {"x": 0.0}, 1)
    other = load_sweep(_sweep_file(tmp_path, axes={"powertrain_delay_s": [0.05, 0.1]}, base={"duration_s": 0.4}))
    assert not {c.id for c in other.cases} & {c.id for c in a.cases}     # another base: other cases


@pytest.mark.parametrize("keys, where, text", [
    ({"axes": {"powertrain_dealy_s": [0.1]}}, "axes.powertrain_dealy_s", "did you mean 'powertrain_delay_s'"),
    ({"axes": {"friction.segmnts[1][1]": [0.2]}}, "axes.friction.segmnts[1][1]", "did you mean 'segments'"),
    ({"axes": {"friction.segments[5][1]": [0.2]}}, "axes.friction.segments[5][1]", "out of range"),
    ({"axes": {"friction..segments": [0.2]}}, "axes.friction..segments", "malformed key path"),
    ({"axes": {"duration_s.x": [1]}}, "axes.duration_s.x", "single value"),
    ({"controller": "pre_nmpc", "axes": {"controller_overrides.horizon_step": [10]}},
     "axes.controller_overrides.horizon_step", "did you mean 'horizon_steps'"),
    ({"axes": {"safety.recovery_cycle": [1]}}, "axes.safety.recovery_cycle", "did you mean 'recovery_cycles'"),
    ({"base": {"duraton_s": 1.0}}, "base.duraton_s", "did you mean 'duration_s'"),
    ({"controller": ["passive", "pre_nmcp"]}, "controller[1]", "did you mean 'pre_nmpc'"),
    ({"controller": "dt_nmpc"}, "controller", "braking controller"),
    ({"axes": {"powertrain_delay_s": {"range": [0, 0.2], "step": 0.03}}}, "axes.powertrain_delay_s.step",
     "does not divide"),
    ({"design": "lhs", "axes": {"powertrain_delay_s": [0.1]}}, "count", "number of points"),
    ({"axes": {"sensors.seed": [1, 2]}}, "axes.sensors.seed", "repeats"),
    ({"axes": {"powertrain_delay_s": [0.1, 0.1]}}, "axes", "the same case twice"),
    ({"axes": {"powertrain_delay_s": {"values": [0.1, 0.2], "with": {"tick_s": [0.01]}}}},
     "axes.powertrain_delay_s.with.tick_s", "expected 2 values"),
])
def test_bad_sweep_files_name_the_file_and_key(tmp_path, keys, where, text):
    exc = _error(tmp_path, **keys)
    assert exc.path == where and text in exc.message, str(exc)


def test_quick_needs_a_quick_section(tmp_path):
    with pytest.raises(ConfigError, match="quick: missing"):
        load_sweep(_sweep_file(tmp_path, axes={"powertrain_delay_s": [0.1]}), quick=True)


def test_a_run_time_unknown_key_is_the_sweep_files_error_and_a_bad_value_a_failed_row(tmp_path):
    """In-process run_case: the simulator's own check finds the typo under sensors; the runner turns it
    into an error of the sweep file's key. An out-of-range value is just a failed row."""
    sw = load_sweep(_sweep_file(tmp_path, axes={"sensors.bias.gps_positon_m": [1.0]}))
    row = run_case(sw.cases[0])
    assert row["status"] == "failed" and "gps_positon_m" in row["error"]
    err = _design_error(row["_config"], sw)
    assert err is not None and err.path == "axes.sensors.bias.gps_positon_m"
    assert "did you mean 'gps_position_m'" in err.message and str(tmp_path / "s.yaml") in str(err)
    bad = load_sweep(_sweep_file(tmp_path, axes={"powertrain_delay_s": [0.5]}))
    row = run_case(bad.cases[0])
    assert row["status"] == "failed" and "powertrain_delay_s" in row["error"] and "0.3" in row["error"]
    assert _design_error(row["_config"], bad) is None


def test_labels_carry_units():
    assert label("powertrain_delay_s") == "powertrain_delay_s [s]"
    assert label("sensors.bias.gps_position_m") == "sensors.bias.gps_position_m [m]"
    assert label("final_speed_mps") == "final_speed_mps [m/s]" and label("horizon_steps") == "horizon_steps [-]"
    assert label("friction.segments[1][1]") == "friction.segments[1][1] [-]"


# ---- runs on Dask ----------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def tiny_file(tmp_path_factory):
    """tiny.yaml plus one out-of-range delay: 3 x 2 cases, 2 of them fail when their scenario is built."""
    d = tmp_path_factory.mktemp("tiny")
    data = dict(TINY)
    data["axes"] = {**TINY["axes"], "powertrain_delay_s": [*TINY["axes"]["powertrain_delay_s"], 0.5]}
    p = d / "tiny_fail.yaml"
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    return p


@pytest.fixture(scope="module")
def one_worker(tiny_file, tmp_path_factory):
    out = tmp_path_factory.mktemp("w1") / "sweep"
    res = run_sweep(load_sweep(tiny_file), out, SweepRun(workers=1), log=lambda s: None)
    return res, out


def test_one_worker_table_with_a_failed_case(one_worker):
    res, out = one_worker
    rows = read_csv(out / "table.csv")
    assert res.ran == 6 and res.skipped == 0 and res.failed == 2 and res.workers == 1
    assert [r["case_index"] for r in rows] == list(range(6))
    failed = [r for r in rows if r["status"] == "failed"]
    assert [r["powertrain_delay_s"] for r in failed] == [0.5, 0.5]
    assert all("powertrain_delay_s" in r["error"] for r in failed)
    ok = [r for r in rows if r["status"] == "ok"]
    assert len(ok) == 4 and all(r["error"] == "" and r["exit_reason"] == "completed" for r in ok)
    assert all(r["solver_failures"] == 0 and r["fallback_ticks_torque"] == 0 for r in ok)
    assert all(r["peak_front_slip"] > 0 and r["mean_motor_torque_Nm"] > 0 for r in ok)
    assert all(r["peak_front_slip"] != r["peak_front_slip"] for r in failed)    # NaN: no metrics
    _assert_same_table(read_parquet(out / "table.parquet"), rows)
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["axes"] == ["powertrain_delay_s", "sensors.bias.gps_position_m"] and meta["cases"] == 6
    assert res.files["plots"] and all(p.stat().st_size > 10_000 for p in res.files["plots"])


def test_two_workers_through_the_cli_give_the_same_table(one_worker, tiny_file, tmp_path, capsys):
    _, out1 = one_worker
    out2 = tmp_path / "w2"
    rc = cli.main(["sweep", str(tiny_file), "--workers", "2", "--out", str(out2), "--compare-workers", "1"])
    text = capsys.readouterr().out
    assert rc == 1                                    # a run failed
    assert re.search(r"throughput: [0-9.]+ runs/min on 2 worker\(s\), [0-9.]+ runs/min on 1: ratio [0-9.]+ "
                     r"\(6 and 6 runs\)", text), text
    assert "cluster: 2 local worker process(es) on 127.0.0.1" in text and "dashboard" in text
    assert "[6/6] failed 2, ETA 0:00" in text and "runs/min on 2 worker(s)" in text
    _assert_same_table(read_csv(out1 / "table.csv"), read_csv(out2 / "table.csv"))
    rc = cli.main(["sweep", "plot", str(out2 / "table.parquet"), "--x", "sensors.bias.gps_position_m",
                   "--y", "mean_motor_torque_Nm"])
    assert rc == 0
    png = out2 / "sweep_mean_motor_torque_Nm_vs_sensors.bias.gps_position_m.png"
    assert capsys.readouterr().out.strip() == str(png) and png.stat().st_size > 10_000


def test_resume_runs_only_the_missing_and_failed_cases(one_worker, tiny_file, tmp_path, capsys):
    _, out1 = one_worker
    out = tmp_path / "resume"
    shutil.copytree(out1, out)
    rows = read_csv(out / "table.csv")
    deleted = [rows[0]["case_id"], rows[3]["case_id"]]
    write_csv(out / "table.csv", [r for r in rows if r["case_id"] not in deleted], list(TINY["axes"]))
    res = run_sweep(load_sweep(tiny_file), out, SweepRun(workers=1, plots=False))
    text = capsys.readouterr().out
    assert "resume: 2 cases already ok in table.csv (skipped), 4 to run (2 failed before)" in text
    assert res.ran == 4 and res.skipped == 2                       # the 2 deleted + the 2 failed
    _assert_same_table(read_csv(out1 / "table.csv"), read_csv(out / "table.csv"))
    other = load_sweep(_sweep_file(tmp_path, axes={"powertrain_delay_s": [0.1]}))
    with pytest.raises(ValueError, match="rows are no case of"):
        run_sweep(other, out, SweepRun(workers=1))


def _wait_for(path: Path, proc, timeout_s=60.0):
    t0 = time.monotonic()
    while not path.exists():
        assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else "exited"
        assert time.monotonic() - t0 < timeout_s, f"no {path} after {timeout_s} s"
        time.sleep(0.2)
    time.sleep(0.3)                                   # the file is written in one go; be safe
    return json.loads(path.read_text())


@pytest.mark.slow
def test_scheduler_and_worker_as_subprocesses(tmp_path, monkeypatch, capsys):
    """`--scheduler` against `dask scheduler` + `dask worker` started here (127.0.0.1 only), then the
    same cluster through $DASK_SCHEDULER_ADDRESS for a resumed sweep."""
    dask = [str(Path(sys.executable).with_name("dask"))]
    env = dict(os.environ, PYTHONPATH=str(ROOT))      # the workers import this checkout, not an installed copy
    sfile = tmp_path / "scheduler.json"
    procs = []
    try:
        procs.append(subprocess.Popen(dask + ["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                                              "--scheduler-file", str(sfile)], cwd=ROOT, env=env,
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        address = _wait_for(sfile, procs[0])["address"]
        assert address.startswith("tcp://127.0.0.1:")
        procs.append(subprocess.Popen(dask + ["worker", "--scheduler-file", str(sfile), "--nthreads", "1",
                                              "--nworkers", "1", "--host", "127.0.0.1", "--no-dashboard"],
                                      cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        out = tmp_path / "remote"
        assert cli.main(["sweep", "tiny", "--scheduler", address, "--out", str(out)]) == 0
        text = capsys.readouterr().out
        assert f"cluster: scheduler {address}, 1 worker thread(s)" in text
        rows = read_csv(out / "table.csv")
        assert len(rows) == 4 and all(r["status"] == "ok" for r in rows)
        write_csv(out / "table.csv", rows[1:], list(TINY["axes"]))
        monkeypatch.setenv("DASK_SCHEDULER_ADDRESS", address)
        res = run_sweep(load_sweep("tiny"), out, SweepRun(plots=False))
        assert res.ran == 1 and res.skipped == 3 and res.workers == 1
        _assert_same_table(rows, read_csv(out / "table.csv"))
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


def test_plot_table_needs_the_swept_keys(tmp_path, one_worker):
    _, out1 = one_worker
    shutil.copy(out1 / "table.csv", tmp_path / "t.csv")
    with pytest.raises(ValueError, match="give --x KEY"):
        plot_table(tmp_path / "t.csv")
    (png,) = plot_table(tmp_path / "t.csv", x=["powertrain_delay_s", "sensors.bias.gps_position_m"])
    assert png.name == "sweep_peak_front_slip_over_powertrain_delay_s_sensors.bias.gps_position_m.png"
