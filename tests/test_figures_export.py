"""`hil plot`, `hil export --csv|--mf4`, .mf4 bus logs and `hil compare`'s progress lines, on real
short closed-loop runs (mu_step passive, 0.5 s; no NMPC compile)."""
import csv
import struct
from pathlib import Path

import can
import numpy as np
import pytest

from hil_runtime.canio.buslog import BusLog
from hil_runtime.cli import main
from hil_runtime.config.scenario import load_scenario
from hil_runtime.analysis.export import unit_of
from hil_runtime.analysis.figures import load_run, merge_identical, merge_labels
from hil_runtime.runtime.trace import load_trace
from hil_runtime.plan import RunOptions, resolve
from hil_runtime.harness.lockstep import run_lockstep


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Two identical passive runs, one logging the bus as .log, one as .mf4."""
    root = tmp_path_factory.mktemp("runs")
    key = bytes(range(16))          # the same SecOC key: the same V2X frames
    a = run_lockstep(resolve(load_scenario("mu_step", duration_s=0.5), "passive"), root / "run_log",
                     RunOptions(secoc_key=key))
    b = run_lockstep(resolve(load_scenario("mu_step", duration_s=0.5), "passive"), root / "run_mf4",
                     RunOptions(bus_log_name="bus.mf4", secoc_key=key))
    return a, b


def _png_size(path):
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n", path
    return struct.unpack(">II", head[16:24])


@pytest.mark.slow
def test_plot_two_runs_writes_the_figures(runs, tmp_path, capsys):
    a, b = runs
    assert main(["plot", str(a.out_dir), str(b.out_dir), "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    png = tmp_path / "fig3_mu_step.png"
    assert str(png) in out.splitlines()                       # the path is printed on its own line
    w, h = _png_size(png)
    assert 900 <= w <= 1400 and 600 <= h <= 1000              # fits a laptop screen at 100 %
    assert main(["plot", str(a.out_dir)]) == 0                # default: into the first run folder
    assert (a.out_dir / "fig3_mu_step.png").exists()


def test_identical_runs_share_one_label():
    assert merge_labels(["dt_nmpc, a 6°", "dt_nmpc, a 9°"]) == "dt_nmpc, a 6° = 9°"


def test_identical_saved_runs_merge(runs):
    a, b = runs
    ra, rb = load_run(a.out_dir), load_run(b.out_dir)
    rb.label = "passive again"
    merged = merge_identical([ra, rb], ("motor_torque_Nm", "speed_mps", "slip_ratio_FR"))
    assert len(merged) == 1 and "passive = passive again" in merged[0].label
    rb.truth = {**rb.truth, "speed_mps": rb.truth["speed_mps"] + 0.01}
    assert len(merge_identical([ra, rb], ("speed_mps",))) == 2


def test_plot_missing_run_folder_is_one_line(tmp_path, capsys):
    assert main(["plot", str(tmp_path / "nope")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope" in err[0] and "Traceback" not in err[0]


def test_export_csv_columns_and_values_equal_the_traces(runs, tmp_path):
    a, _ = runs
    assert main(["export", str(a.out_dir), "--csv", "--out", str(tmp_path)]) == 0
    for name in ("runtime_trace", "truth_trace"):
        tr = load_trace(a.out_dir / f"{name}.arrows")
        with open(tmp_path / f"{name}.csv") as f:
            rows = list(csv.reader(f))
        assert rows[0] == list(tr)
        data = np.array([[float(v) for v in r] for r in rows[1:]])
        assert data.shape == (len(tr["t_s"]), len(tr))
        for j, k in enumerate(tr):
            assert np.array_equal(data[:, j], tr[k], equal_nan=True), k


def test_export_mf4_reads_back_with_asammdf(runs, tmp_path):
    from asammdf import MDF
    a, _ = runs
    assert main(["export", str(a.out_dir), "--mf4", "--out", str(tmp_path)]) == 0
    mdf = MDF(tmp_path / "traces.mf4")
    try:
        for group in ("runtime", "truth"):
            tr = load_trace(a.out_dir / f"{group}_trace.arrows")
            for k, v in tr.items():
                if k == "t_s":
                    continue
                sig = mdf.get(f"{group}.{k}")
                assert np.array_equal(sig.samples, v, equal_nan=True), k
                assert np.array_equal(sig.timestamps, tr["t_s"]), k
                assert sig.unit == unit_of(k)
        assert mdf.get("truth.speed_mps").unit == "m/s"
        masters = {mdf.groups[i].channels[mdf.masters_db[i]].name for i in range(len(mdf.groups))}
        assert masters == {"t_s"}                          # the time base is named as the README says
        t = mdf.get("t_s", group=0)
        assert np.array_equal(t.samples, load_trace(a.out_dir / "runtime_trace.arrows")["t_s"])
    finally:
        mdf.close()


def test_export_without_format_is_an_error(runs, capsys):
    assert main(["export", str(runs[0].out_dir)]) == 2
    assert "--csv" in capsys.readouterr().err


def test_mf4_bus_log_reads_back_like_the_log(runs):
    a, b = runs
    log = list(can.LogReader(a.files["bus_log"]))
    mf4 = list(can.LogReader(b.files["bus_log"]))
    assert b.files["bus_log"].suffix == ".mf4" and len(log) > 100
    assert len(mf4) == len(log)
    key = lambda m: (round(m.timestamp, 6), m.arbitration_id, bytes(m.data), m.is_rx)   # noqa: E731
    assert sorted(map(key, mf4)) == sorted(map(key, log))   # same frames, same simulated timestamps


def test_unknown_bus_log_suffix_is_one_line(tmp_path):
    with pytest.raises(ValueError) as e:
        BusLog(tmp_path / "bus.xyz")
    msg = str(e.value)
    assert "\n" not in msg and "bus.xyz" in msg and ".mf4" in msg and ".log" in msg
    with pytest.raises(ValueError, match="cannot be gzipped"):
        BusLog(tmp_path / "bus.mf4.gz")
    assert not (tmp_path / "bus.xyz").exists()


def test_compare_prints_one_line_per_run_and_where_the_files_are(tmp_path, capsys):
    set_file = tmp_path / "tiny_set.yaml"
    set_file.write_text("name: tiny\nscenario: mu_step\nduration_s: 0.5\nfig3_delay_ms: 100\n"
                        "full: {controllers: [passive], delays_ms: [0, 100]}\n")
    out = tmp_path / "cmp"
    assert main(["compare", str(set_file), "--out", str(out)]) == 0
    lines = capsys.readouterr().out.splitlines()
    runs = [ln for ln in lines if ln.startswith("[")]
    assert [ln.split("]")[0] for ln in runs] == ["[1/2", "[2/2"]
    assert all("s wall" in ln and "peak FR slip" in ln for ln in runs)
    assert f"table: {out / 'table.txt'}" in lines and (out / "table.txt").exists()
    plots = next(ln for ln in lines if ln.startswith("plots: "))
    for p in plots[len("plots: "):].split(", "):
        assert _png_size(Path(p))
    assert {"fig3_N10.png", "fig4_N10.png"} <= {p.name for p in out.glob("*.png")}


@pytest.mark.slow
def test_plot_braking_run_writes_fig5_6_7(tmp_path, capsys):
    r = run_lockstep(resolve(load_scenario("iso3888_2", duration_s=4.0), "passive"), tmp_path / "iso")
    assert main(["plot", str(r.out_dir)]) == 0
    printed = capsys.readouterr().out.splitlines()
    for n in (5, 6, 7):
        png = r.out_dir / f"fig{n}_iso3888_2.png"
        assert str(png) in printed
        w, h = _png_size(png)
        assert 900 <= w <= 1400 and 500 <= h <= 1000
