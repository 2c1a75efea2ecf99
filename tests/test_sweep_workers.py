"""`hil sweep` against a real `dask scheduler` and `dask worker` processes (127.0.0.1 only): a worker killed
mid-sweep (its finished runs are not recomputed: the scheduler's log says so, and a row it held unfetched
comes from the copy the scheduler keeps; the loss and the reruns are reported; the table is complete), no
worker at all (said plainly), a scheduler that cannot be reached (nothing written)."""
import json
import os
import re
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

from hil_runtime.studies.sweep.cluster import ClusterWait, NoWorkers, SchedulerUnreachable
from hil_runtime.studies.sweep.design import load_sweep
from hil_runtime.studies.sweep.runner import SweepRun, run_sweep
from hil_runtime.studies.sweep.table import read_csv

ROOT = Path(__file__).resolve().parents[1]
DASK = [str(Path(sys.executable).with_name("dask"))]
ENV = dict(os.environ, PYTHONPATH=str(ROOT))      # the workers import this checkout, not an installed copy


class Cluster:
    """A `dask scheduler` (its log in ``log``) and named `dask worker` processes, all ended at exit."""

    def __init__(self, tmp_path: Path):
        self.sfile, self.log = tmp_path / "scheduler.json", tmp_path / "scheduler.log"
        self.procs: dict[str, subprocess.Popen] = {}
        with open(self.log, "w") as err:
            self.procs["scheduler"] = subprocess.Popen(
                DASK + ["scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                        "--scheduler-file", str(self.sfile)], cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL, stderr=err)
        t0 = time.monotonic()
        while not self.sfile.exists():
            assert self.procs["scheduler"].poll() is None, self.log.read_text()
            assert time.monotonic() - t0 < 60, "no scheduler file after 60 s"
            time.sleep(0.2)
        time.sleep(0.3)
        self.address = json.loads(self.sfile.read_text())["address"]

    def worker(self, name: str) -> None:
        self.procs[name] = subprocess.Popen(
            DASK + ["worker", "--scheduler-file", str(self.sfile), "--nthreads", "1", "--nworkers", "1",
                    "--name", name, "--host", "127.0.0.1", "--no-dashboard", "--no-nanny"],
            cwd=ROOT, env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def close(self) -> None:
        for p in reversed(list(self.procs.values())):
            if p.poll() is None:
                p.terminate()
        for p in reversed(list(self.procs.values())):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@pytest.fixture
def cluster(tmp_path):
    c = Cluster(tmp_path)
    yield c
    c.close()


def _sweep_file(tmp_path: Path, n: int) -> Path:
    """``n`` passive runs of 0.3 s of mu_step (powertrain delays)."""
    p = tmp_path / "w.yaml"
    p.write_text(yaml.safe_dump({"scenario": "mu_step", "controller": "passive", "base": {"duration_s": 0.3},
                                 "axes": {"powertrain_delay_s": [round(0.02 + 0.01 * i, 3) for i in range(n)]},
                                 "design": "grid"}))
    return p


@pytest.mark.slow
def test_a_worker_killed_mid_sweep_loses_no_finished_run(cluster, tmp_path):
    """Two workers; w1 is killed (SIGKILL) while it runs its second case, after its first row arrived. The
    scheduler recomputes nothing (no "lose already computed task" in its log: each future was released
    when its row was written), the sweep says which worker was lost and which run goes again, w2 finishes
    the sweep and the table holds every case, ok."""
    cluster.worker("w1")
    cluster.worker("w2")
    sweep = load_sweep(_sweep_file(tmp_path, 8))
    lines: list[str] = []
    killed = threading.Event()

    def kill_w1():
        cluster.procs["w1"].kill()
        killed.set()

    def log(text):
        lines.append(text)
        if "worker w1)" in text and not killed.is_set() and sum("worker w1)" in t for t in lines) == 1:
            threading.Timer(0.2, kill_w1).start()       # w1 is inside its next run (build + 0.3 s)

    res = run_sweep(sweep, tmp_path / "out", SweepRun(scheduler=cluster.address, plots=False), log=log)
    text = "\n".join(lines)
    assert killed.is_set() and cluster.procs["w1"].poll() is not None
    rows = read_csv(tmp_path / "out" / "table.csv")
    assert len(rows) == 8 and all(r["status"] == "ok" for r in rows), text
    assert res.lost_workers == 1
    lost = [t for t in lines if t.startswith("worker ") and " lost: " in t]
    assert len(lost) == 1, text
    assert lost[0].startswith("worker w1 (tcp://127.0.0.1:"), lost[0]
    # a result w1 finished in the moment before its kill, not yet fetched by the client, is lost with w1; its
    # task goes again but returns the row w1 published to the scheduler: said, and not run again
    held = re.search(r"; (\d+) finished result\(s\) only it held come from the scheduler's copy, not run again",
                     lost[0])
    assert "no finished run is lost" in lost[0] or held, lost[0]
    # every row taken from the copy is one the loss line names: held (finished, not fetched), or listed as running
    # when w1 had in fact finished and published it (its result message lost with it); at least the held ones
    copies = [t.split(" | ")[1].split()[1] for t in lines if "the scheduler's copy: not run again)" in t]
    named = re.findall(r"([0-9a-f]{12}) passive", lost[0])
    assert set(copies) <= set(named) and len(copies) >= (int(held[1]) if held else 0), text
    # w1 was running a case (and maybe had one more queued on it: saturation), or, killed in the moment between
    # two, held the one it had just finished (the copy above; a clean-clone CI run under load hit that)
    again = re.search(r"lost: (\d) run\(s\) it had taken go again elsewhere \((.+)\);", lost[0])
    assert (again and int(again[1]) >= 1) or (held and "it had none of this sweep's runs" in lost[0]), lost[0]
    if again:
        assert {t.split()[0] for t in again[2].split(", ")} <= {r["case_id"] for r in rows}
    # each of the 8 runs reached the table once and was simulated once (a copy names the worker that ran it);
    # w1 delivered at least the one before its kill (how many more it got in depends on the host's load)
    progress = [t for t in lines if re.match(r"\[\d+/8\]", t)]
    assert len(progress) == 8 and len({t.split(" | ")[1].split()[1] for t in progress}) == 8, text
    by_w1, by_w2 = (sum(f"worker {w})" in t or f"worker {w}, the scheduler's copy" in t for t in progress)
                    for w in ("w1", "w2"))
    assert by_w1 >= 1 and by_w1 + by_w2 == 8, text
    assert "1 worker(s) lost on the way" in text
    scheduler_log = cluster.log.read_text()
    assert "Remove worker" in scheduler_log or "remove worker" in scheduler_log.lower()
    # the scheduler re-runs a task key only in the race above (and that task returns the copy)
    if not held:
        assert "lose already computed" not in scheduler_log, scheduler_log


@pytest.mark.slow
def test_a_task_whose_row_the_scheduler_kept_returns_it_without_running(cluster, tmp_path):
    """The mechanism behind "not run again", on a real scheduler and worker: a finished task publishes its row
    under the sweep's topic before it returns; a task of the same key that finds a row there returns that copy
    (here one planted under the key: a row no simulation produces) instead of running the case."""
    from distributed import Client

    from hil_runtime.studies.sweep.runner import run_case
    cluster.worker("w1")
    case = load_sweep(_sweep_file(tmp_path, 1)).cases[0]
    with Client(cluster.address, timeout="30s") as client:
        client.wait_for_workers(1, timeout=60)
        row = client.submit(run_case, case, None, "hil_sweep-t1", key="k-ran").result(timeout=120)
        assert row["status"] == "ok" and row["_worker"] == "w1" and "_copy" not in row, row
        published = [m for _, m in client.get_events("hil_sweep-t1")]      # the scheduler adds the sender
        assert [(m["key"], m["worker"] in client.nthreads()) for m in published] == [("k-ran", True)]
        assert json.dumps(published[0]["row"]) == json.dumps(row)           # NaN cells: compared as text
        planted = {**row, "wall_s": 1234.5, "status": "ok"}
        client.log_event("hil_sweep-t1", {"key": "k-kept", "row": planted})
        time.sleep(0.5)
        kept = client.submit(run_case, case, None, "hil_sweep-t1", key="k-kept").result(timeout=120)
        assert json.dumps(kept) == json.dumps({**planted, "_copy": True})
        assert [m["key"] for _, m in client.get_events("hil_sweep-t1")] == ["k-ran", "k-kept"]   # nothing new


def test_no_worker_is_said_plainly_and_the_sweep_can_give_up(cluster, tmp_path):
    """A scheduler without a worker: the sweep says so after ``no_worker_s`` (here 1 s; 10 s by default), and
    with ``no_worker_give_up_s`` it ends with NoWorkers; the folder holds the (empty) table and sweep.json."""
    sweep = load_sweep(_sweep_file(tmp_path, 2))
    lines: list[str] = []
    wait = ClusterWait(no_worker_s=1.0, no_worker_give_up_s=3.0)
    with pytest.raises(NoWorkers, match=r"no worker for \d+ s: gave up with 2 run\(s\) not done"):
        run_sweep(sweep, tmp_path / "out", SweepRun(scheduler=cluster.address, plots=False, wait=wait),
                  log=lines.append)
    said = [t for t in lines if t.startswith("no worker on the scheduler for ")]
    assert len(said) == 1 and "2 run(s) wait; start one (`dask worker ADDRESS`)" in said[0], lines
    assert f"cluster: scheduler {cluster.address}, 0 worker thread(s)" in lines[1]
    assert (tmp_path / "out" / "table.csv").exists()


def test_an_unreachable_scheduler_leaves_no_sweep_folder(tmp_path):
    with socket.socket() as s:                  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    sweep = load_sweep(_sweep_file(tmp_path, 2))
    out = tmp_path / "out"
    with pytest.raises(SchedulerUnreachable, match=rf"cannot reach the Dask scheduler at tcp://127.0.0.1:{port} "
                                                   r"within 1 s \(.+\); start one"):
        run_sweep(sweep, out, SweepRun(scheduler=f"tcp://127.0.0.1:{port}", wait=ClusterWait(connect_s=1.0)),
                  log=lambda s: None)
    assert not out.exists()
