"""The sweep's Dask cluster: the client (a local cluster or the scheduler at ``--scheduler``), and what the
sweep says about its workers while it runs: a lost worker and the runs that go again, no worker at all.

A worker's loss comes from the scheduler's own ``remove-worker`` event (``Client.subscribe_topic("all")``):
it names the tasks the worker was running (rerun elsewhere) and the finished results only it held
(their tasks go again, but return the row the scheduler kept: ``runner.run_case``).
"""
from __future__ import annotations

import contextlib
import importlib.util
import logging
import os
import queue
import time
from dataclasses import dataclass
from typing import Callable


class SchedulerUnreachable(ConnectionError):
    """The Dask scheduler could not be reached; one line with the address, the cause and what to do."""


class NoWorkers(RuntimeError):
    """No worker joined the scheduler for the time the sweep was told to wait."""


@dataclass(frozen=True)
class ClusterWait:
    """How long the sweep waits on its cluster [s]: the connect to ``--scheduler``; no worker until it says so
    (again every ``no_worker_repeat_s``); no worker until it gives up (None: until Ctrl-C)."""
    connect_s: float = 30.0
    no_worker_s: float = 10.0
    no_worker_repeat_s: float = 60.0
    no_worker_give_up_s: float | None = None


@contextlib.contextmanager
def open_client(workers: int | None, scheduler: str | None, n_cases: int, log: Callable[[str], None],
                wait: ClusterWait = ClusterWait()):
    """(client, worker slots): the scheduler at ``scheduler`` (or $DASK_SCHEDULER_ADDRESS), else a
    LocalCluster on 127.0.0.1 of ``workers`` processes (default: the CPU count), one thread each.
    A scheduler that cannot be reached within ``wait.connect_s`` raises :class:`SchedulerUnreachable`;
    its first worker is waited for ``wait.no_worker_s`` here, then ``WorkerWatch`` says there is none."""
    from distributed import Client, LocalCluster   # deferred: dask/distributed loads only to run a sweep
    address = scheduler or os.environ.get("DASK_SCHEDULER_ADDRESS")
    if address:
        try:
            client = Client(address, timeout=f"{wait.connect_s}s")
        except (OSError, TimeoutError) as exc:
            cause = " ".join(str(exc).split()) or type(exc).__name__
            raise SchedulerUnreachable(
                f"cannot reach the Dask scheduler at {address} within {wait.connect_s:g} s ({cause}); start one "
                "(`dask scheduler`) and give its address, or drop --scheduler/$DASK_SCHEDULER_ADDRESS for a "
                "local cluster") from None
        with client:
            with contextlib.suppress(TimeoutError):      # none yet: said by WorkerWatch while the sweep waits
                client.wait_for_workers(1, timeout=wait.no_worker_s)
            slots = sum(client.nthreads().values())
            log(f"cluster: scheduler {address}, {slots} worker thread(s); {_dashboard(client)}")
            yield client, slots
        return
    w = max(1, min(int(workers or os.cpu_count() or 1), max(n_cases, 1)))
    with LocalCluster(n_workers=w, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address="127.0.0.1:8787", silence_logs=logging.ERROR) as cluster, \
            Client(cluster) as client:
        log(f"cluster: {w} local worker process(es) on 127.0.0.1; {_dashboard(client, local=True)}")
        yield client, w


def _dashboard(client, local: bool = False) -> str:
    """The dashboard's link; locally without bokeh its pages are missing (say so)."""
    try:
        if not client.scheduler_info(n_workers=0).get("services", {}).get("dashboard"):
            return "dashboard: off"
        link = client.dashboard_link
    except Exception:  # noqa: BLE001 - only the link
        return "dashboard: off"
    return f"dashboard: {link}" + (" (its pages need bokeh: pip install bokeh)"
                                   if local and importlib.util.find_spec("bokeh") is None else "")


class WorkerWatch:
    """The sweep's view of its workers: lost ones (with the runs that go again) and none at all.

    ``names``: task key -> a run's text (``case-id controller``) for this sweep's tasks; ``check(pending)``
    returns the lines to print now and raises :class:`NoWorkers` after ``wait.no_worker_give_up_s`` (never
    before it said that no worker is there)."""

    def __init__(self, client, names: dict[str, str], wait: ClusterWait = ClusterWait(),
                 clock: Callable[[], float] = time.monotonic):
        self.client, self.names, self.wait, self.clock = client, names, wait, clock
        self.lost: list[dict] = []                   # the remove-worker events of this sweep's workers
        self._events: queue.Queue = queue.Queue()    # filled in the client's event-loop thread
        self._no_worker_since: float | None = None
        self._said_at: float | None = None
        self._last_poll = -float("inf")
        self._names: dict[str, str] = {}               # worker address -> name
        client.subscribe_topic("all", self._events.put)

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.client.unsubscribe_topic("all")

    def _workers(self) -> int:
        """The number of workers now (their names noted for a later loss); 0 if the scheduler does not answer."""
        try:
            workers = self.client.scheduler_info(n_workers=-1).get("workers", {})
        except Exception:  # noqa: BLE001 - a scheduler that does not answer: as good as no worker
            return 0
        self._names.update({addr: str(w.get("name", addr)) for addr, w in workers.items()})
        return len(workers)

    def check(self, pending: int, poll_s: float = 1.0) -> list[str]:
        """Lines about the workers since the last call (the scheduler asked at most every ``poll_s``)."""
        lines = []
        while True:
            try:
                _, msg = self._events.get_nowait()
            except queue.Empty:
                break
            if isinstance(msg, dict) and msg.get("action") == "remove-worker":
                line = self._lost_line(msg)
                if line:
                    lines.append(line)
        now = self.clock()
        if now - self._last_poll < poll_s:
            return lines
        self._last_poll = now
        if self._workers():
            if self._no_worker_since is not None and self._said_at is not None:
                lines.append(f"workers back after {now - self._no_worker_since:.0f} s; the sweep goes on")
            self._no_worker_since = self._said_at = None
            return lines
        if self._no_worker_since is None:
            self._no_worker_since = now
        waited = now - self._no_worker_since
        w = self.wait
        if self._said_at is not None and w.no_worker_give_up_s is not None and waited >= w.no_worker_give_up_s:
            raise NoWorkers(f"no worker for {waited:.0f} s: gave up with {pending} run(s) not done; the finished "
                            "ones are in table.csv (run again with the same --out to go on)")
        due = w.no_worker_s if self._said_at is None else self._said_at - self._no_worker_since + w.no_worker_repeat_s
        if waited >= due:
            self._said_at = now
            lines.append(f"no worker on the scheduler for {waited:.0f} s: {pending} run(s) wait; start one "
                         "(`dask worker ADDRESS`) or Ctrl-C (the finished runs are in table.csv; the same --out "
                         "goes on)")
        return lines

    def _lost_line(self, msg: dict) -> str | None:
        rerun = sorted(self.names[k] for k in msg.get("processing-tasks", ()) if k in self.names)
        recomputed = sorted(self.names[k] for k in msg.get("lost-computed-tasks", ()) if k in self.names)
        if not (rerun or recomputed) and msg.get("expected"):
            return None                               # a worker closed on purpose, with nothing of ours
        self.lost.append(msg)
        again = f"{len(rerun)} run(s) it had taken go again elsewhere ({', '.join(rerun)})" if rerun else \
            "it had none of this sweep's runs"
        lost = f"; {len(recomputed)} finished result(s) only it held come from the scheduler's copy, not run " \
            f"again ({', '.join(recomputed)})" \
            if recomputed else "; no finished run is lost (their rows are in table.csv)"
        addr = msg.get("worker", "?")
        name = self._names.get(addr, addr)
        return f"worker {name}{f' ({addr})' if name != addr else ''} lost: {again}{lost}"


__all__ = ["ClusterWait", "NoWorkers", "SchedulerUnreachable", "WorkerWatch", "open_client"]
