"""kill -9 of a node at a random moment of a two-process run (udp_multicast in a private network
namespace): its streamed trace, its live summary and its .rrd read back up to within 1 s of the kill.

In a lockstep run simulated time is not wall time, so "1 s" is judged in wall time: the live summary says
when it was written (``written_unix_s``) and how many ticks had run; the run's speed (simulated s per wall
s) comes from the summaries read before the kill."""
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from netns import run_in_netns
from rerun.chunk import RrdReader

from hil_runtime.runtime.trace import load_trace

pytestmark = [pytest.mark.netns, pytest.mark.slow]
ROOT = Path(__file__).resolve().parents[1]
BUS = ["-i", "udp_multicast", "-c", "239.74.163.5"]
KEY = "00112233445566778899aabbccddeeff"
TICK_S = 0.01
FILES = {"rt": ("run_summary.json", "runtime_trace.arrows", "recording.rrd"),
         "sim": ("sim_summary.json", "truth_trace.arrows", "truth.rrd")}


def read_json(p: Path) -> dict:
    try:
        return json.loads(p.read_text())
    except (OSError, ValueError):
        return {}


def drive(out: str, realtime: bool, victim: str, seed: int) -> None:
    """Inside the namespace: both nodes, then SIGKILL of ``victim`` ("rt" or "sim") 1-4 s (seeded) into
    its run; writes out/kill.json (kill time, the victim's summaries read before)."""
    out = Path(out)
    env = {**os.environ, "HIL_V2X_KEY": KEY}
    mode = ["--realtime"] if realtime else []
    hil = [sys.executable, "-m", "hil_runtime.cli"]
    common = ["mu_step", *BUS, *mode, "--duration-s", "120", "--rerun", "save"]
    procs = {"rt": subprocess.Popen([*hil, "run", *common, "--controller", "passive", "--out", str(out / "rt")],
                                    stdout=open(out / "rt.txt", "w"), stderr=subprocess.STDOUT, env=env, cwd=ROOT)}
    if realtime:                     # the car starts once the runtime listens
        while "hil run:" not in (out / "rt.txt").read_text():
            time.sleep(0.1)
    procs["sim"] = subprocess.Popen([*hil, "sim", *common, "--out", str(out / "sim")],
                                    stdout=open(out / "sim.txt", "w"), stderr=subprocess.STDOUT, env=env, cwd=ROOT)
    summary = out / victim / FILES[victim][0]
    deadline = time.monotonic() + 120
    while read_json(summary).get("ticks", 0) < 100 and time.monotonic() < deadline:
        time.sleep(0.05)
    samples, t_kill = [], time.monotonic() + random.Random(seed).uniform(1.0, 4.0)
    while time.monotonic() < t_kill:
        d = read_json(summary)
        if d:
            samples.append((d["written_unix_s"], d["ticks"]))
        time.sleep(0.05)
    kill_unix = time.time()
    procs[victim].send_signal(signal.SIGKILL)
    procs[victim].wait()
    other = procs["sim" if victim == "rt" else "rt"]
    other.send_signal(signal.SIGTERM)
    other.wait(60)
    (out / "kill.json").write_text(json.dumps({"kill_unix_s": kill_unix, "samples": samples}))


def last_sim_time_s(rrd: Path) -> float:
    """The latest sim_time [s] of any temporal chunk of a (possibly cut short) recording."""
    last = -1.0
    for chunk in RrdReader(rrd).stream().to_chunks():
        if chunk.is_static:
            continue
        rb = chunk.to_record_batch()
        if "sim_time" in rb.schema.names:
            last = max(last, max(rb.column("sim_time").cast(pa.int64()).to_pylist()) / 1e9)
    return last


@pytest.mark.parametrize("realtime, victim", [(False, "rt"), (True, "rt"), (True, "sim")],
                         ids=["lockstep-run", "realtime-run", "realtime-sim"])
def test_a_killed_node_leaves_its_trace_summary_and_recording_up_to_a_second_before(tmp_path, realtime, victim):
    seed = random.randrange(1 << 30)
    script = (f"cd {ROOT} && PYTHONPATH={ROOT}:{ROOT / 'tests'} {sys.executable} -c "
              f"'from test_kill_recovery import drive; drive(\"{tmp_path}\", {realtime}, \"{victim}\", {seed})'")
    r = run_in_netns(script, timeout_s=300)
    assert r.returncode == 0, r.stderr + r.stdout
    kill = json.loads((tmp_path / "kill.json").read_text())
    sname, tname, rname = FILES[victim]
    summary = json.loads((tmp_path / victim / sname).read_text())
    assert summary["exit_reason"] == "running", summary["exit_reason"]       # killed: no exit was written
    lag_s = kill["kill_unix_s"] - summary["written_unix_s"]
    assert lag_s < 1.0, (lag_s, seed)
    trace = load_trace(tmp_path / victim / tname)
    rows = len(trace["t_s"])
    assert rows >= summary["ticks"] > 100                  # the trace was flushed before the summary was written
    assert np.array_equal(trace["t_s"][1:] > trace["t_s"][:-1], np.ones(rows - 1, bool))
    (w0, n0), (w1, n1) = kill["samples"][0], kill["samples"][-1]
    speed = (n1 - n0) * TICK_S / (w1 - w0)                 # simulated s per wall s
    t_at_kill_s = summary["ticks"] * TICK_S + speed * lag_s
    t_rrd_s = last_sim_time_s(tmp_path / victim / rname)
    assert t_rrd_s >= t_at_kill_s - speed * 1.0, (t_rrd_s, t_at_kill_s, speed, seed)
