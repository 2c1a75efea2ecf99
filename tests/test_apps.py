"""The process-level apps in one process (fast tier): `hil run` and `hil sim` as their two main
functions on one virtual bus, the demo's summary printout, and the codec and plant benchmarks on tiny work
(the NMPC benchmarks build their own solver variants, minutes of compiling on a cold cache: `hil bench nmpc`)."""
import json
import math
import threading

import numpy as np
import pytest

from hil_runtime.benchmarks import bench_codec
from hil_runtime.canio.bus import BusConfig
from hil_runtime.nodeio import ProcessOptions
from hil_runtime.plan import resolve
from hil_runtime.analysis.report import print_summary
from hil_runtime.runtime.app import main_run
from hil_runtime.runtime.trace import load_trace
from hil_runtime.harness.lockstep import run_lockstep
from sim_ecu.app import main_sim
from sim_ecu.plant.bench import bench as plant_bench


def test_run_and_sim_apps_close_the_loop_over_one_bus(tmp_path, scenario):
    sc = scenario("mu_step", duration_s=0.5)
    cfg = BusConfig(interface="virtual", channel=f"apps-{id(tmp_path)}")
    (tmp_path / "rt").mkdir()
    (tmp_path / "sim").mkdir()
    sim_summary = {}
    th = threading.Thread(target=lambda: sim_summary.update(
        main_sim(resolve(sc).sim, cfg, None, tmp_path / "sim", process=ProcessOptions(realtime=False, wait_s=30))))
    th.start()
    rt_summary = main_run(resolve(sc, "passive"), cfg, None, tmp_path / "rt",
                          process=ProcessOptions(realtime=False, wait_s=30))
    th.join(60)
    assert rt_summary["exit_code"] == 0 and rt_summary["exit_reason"] == "completed"
    assert rt_summary["ticks"] == 50 and rt_summary["frames_rejected"] == 0
    assert sim_summary["exit_code"] == 0 and sim_summary["ticks"] == 50 and sim_summary["lost_acks"] == []
    assert json.loads((tmp_path / "rt" / "run_summary.json").read_text())["ticks"] == 50
    rt = load_trace(tmp_path / "rt" / "runtime_trace.arrows")
    tr = load_trace(tmp_path / "sim" / "truth_trace.arrows")
    assert len(rt["tick"]) == 50 and len(tr["tick"]) == 50
    # passive: the request is the driver's demand, tick for tick
    assert np.array_equal(rt["torque_request_Nm"], rt["driver_torque_Nm"])


def test_demo_summary_names_the_numbers(tmp_path, scenario, capsys):
    res = run_lockstep(resolve(scenario("mu_step", duration_s=0.5), "passive"), tmp_path)
    print_summary(res)
    out = capsys.readouterr().out
    assert f"ticks {res.summary['runtime']['ticks']} (" in out and "frames: runtime received" in out


def test_codec_and_plant_benchmarks_run_on_tiny_work(capsys):
    bench_codec(frames=500, repeats=1)
    out = capsys.readouterr().out
    assert "frames per repeat: 500" in out and "ratio ours / raw:" in out
    r = plant_bench(seconds=0.2)                    # runs and reports (its figures are timing: `hil bench`, not here)
    assert r["vehicle"] == "tell_ev" and r["compiled"] is True
    assert set(r) >= {"advance_10ms_median_ms", "advance_10ms_p99_ms", "truth_median_ms", "wall_ms_per_sim_s"}
    assert all(math.isfinite(v) for k, v in r.items() if k.endswith(("_ms", "_s")))



def test_hil_run_and_hil_sim_speak_the_same_vehicle_map_over_one_bus(tmp_path):
    """`hil sim --map M` and `hil run --map M` (the command lines, in one process): the vehicle's own
    layout on the bus, both ends checked by the same map."""
    import can

    from hil_runtime.cli import main
    from hil_runtime.interface import load_interface
    common = ["mu_step", "--duration-s", "0.5", "--map", "example_vehicle", "--interface", "virtual",
              "--channel", f"apps-map-{id(tmp_path)}"]
    rc = {}
    th = threading.Thread(target=lambda: rc.update(sim=main(["sim", *common, "--out", str(tmp_path / "sim")])))
    th.start()
    rc["run"] = main(["run", *common, "--controller", "pre_nmpc", "--out", str(tmp_path / "rt")])
    th.join(60)
    assert rc == {"sim": 0, "run": 0}
    summary = json.loads((tmp_path / "rt" / "run_summary.json").read_text())
    assert summary["ticks"] == 50 and summary["frames_rejected"] == 0 and summary["deepest_mode"] == "ACTIVE"
    assert set(summary["invalid_transitions"]) >= {"WHL_SPD", "VEH_DYN", "DRV_INPUT"}
    ids = {m.frame_id for m in load_interface("example_vehicle", wheel_radius_m=0.304).protocol.messages}
    assert {m.arbitration_id for m in can.LogReader(str(tmp_path / "rt" / "bus.log"))} <= ids


def test_nmpc_bench_work_is_each_steps_fastest_run_of_the_same_steps():
    """`hil bench nmpc`'s work column: per step the fastest of the runs, and only of runs that did the same steps
    (their first inputs equal), else an error naming the loop."""
    from hil_runtime.benchmarks.nmpc_engine import work_times
    runs = np.array([[100.0, 250.0, 90.0], [180.0, 95.0, 92.0], [101.0, 96.0, 300.0]])
    same = [np.array([[1.0], [2.0], [3.0]])] * 3
    assert np.array_equal(work_times(runs, same, "traction N=10"), [100.0, 95.0, 90.0])
    other = [same[0], same[0], np.array([[1.0], [2.5], [3.0]])]
    with pytest.raises(RuntimeError, match="traction N=10: the benchmark loop's 3 runs differ"):
        work_times(runs, other, "traction N=10")
