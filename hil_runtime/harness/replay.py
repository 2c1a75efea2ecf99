"""Replay a recorded bus log through the runtime: regression by replaying logs (openpilot's process_replay).

The log is read lazily with ``can.LogReader`` (any python-can format: .log, .asc, .blf, .trc, .mf4, ...).
The vehicle side's frames (every message the interface map does not list as sent by the runtime) go to a
lockstep runtime node in log order; it runs tick k when SIM_TICK k comes, as in the recorded run. A
log without SIM_TICK frames (a test drive, a real-time run) gets ticks at the recorded timestamps:
tick k at t0 + k tick_s, with every frame up to that time. The node's requests go out on a private
virtual bus and are read back there; the runtime's frames in the log (if any) are the reference for
``check``: per arbitration ID, the n-th replayed frame against the n-th recorded one, bytes first,
the first differing signal named. Memory stays bounded: only the frames of the ticks in flight are held.
"""
from __future__ import annotations

import itertools
import json
import time
from collections import defaultdict, deque
from dataclasses import asdict, dataclass, field
from pathlib import Path

import can
from cantools.database.errors import DecodeError

from ..canio.buslog import BusLog
from ..canio.secoc import key_from_environment, run_key_beside
from ..interface import Interface
from ..plan import NodeWiring, RunOptions, RunPlan
from ..runtime.build import build_runtime



@dataclass(frozen=True)
class Difference:
    """The first place where the replayed requests differ from the recorded ones."""
    tick: int
    message: str
    signal: str
    recorded: object
    replayed: object

    def __str__(self) -> str:
        return f"tick {self.tick}: {self.message}.{self.signal} recorded {self.recorded}, replayed {self.replayed}"


@dataclass
class ReplayReport:
    log: str
    frames_read: int = 0               # every frame of the log
    frames_fed: int = 0                # vehicle-side frames given to the runtime
    ticks: int = 0
    synthetic_ticks: bool = False      # no SIM_TICK in the log: ticks at the recorded timestamps
    frames_sent: int = 0               # what the replayed runtime sent
    recorded_runtime_frames: int = 0   # the runtime's frames in the log (the reference)
    compared: int = 0
    differing: int = 0                 # compared frames whose bytes differ
    unmatched_recorded: int = 0        # recorded runtime frames the replay did not send
    unmatched_replayed: int = 0        # replayed frames the log has no counterpart for
    first_difference: Difference | None = None
    wall_s: float = 0.0                # build + replay [s]
    build_s: float = 0.0               # runtime node built (controller compiled or loaded) [s]
    recorded_s: float = 0.0            # time span of the replayed ticks [s]
    by_message: dict = field(default_factory=dict)   # message -> [compared, differing]

    @property
    def real_time_factor(self) -> float:
        """Recorded time per wall time of the replay loop (build excluded)."""
        loop = self.wall_s - self.build_s
        return self.recorded_s / loop if loop > 0 else float("inf")

    @property
    def identical(self) -> bool:
        return self.compared > 0 and self.differing == 0 and not self.unmatched_recorded \
            and not self.unmatched_replayed

    def to_dict(self) -> dict:
        d = asdict(self)
        d["first_difference"] = str(self.first_difference) if self.first_difference else None
        d["identical"] = self.identical
        d["real_time_factor"] = self.real_time_factor
        return d


class _Comparator:
    """Per arbitration ID, FIFOs of recorded and replayed frames, paired as both arrive. A FIFO holds
    at most ``MAX_LAG`` frames (a log without the runtime's frames would otherwise grow one without
    bound); older ones count as unmatched."""
    MAX_LAG = 1000

    def __init__(self, iface: Interface, report: ReplayReport):
        self.iface, self.protocol, self.report = iface, iface.protocol, report
        self.recorded: dict[int, deque] = defaultdict(lambda: deque(maxlen=self.MAX_LAG))
        self.replayed: dict[int, deque] = defaultdict(lambda: deque(maxlen=self.MAX_LAG))
        self.dropped = {"recorded": 0, "replayed": 0}

    def add(self, side: str, msg: can.Message, tick: int) -> None:
        mine, other = (self.recorded, self.replayed) if side == "recorded" else (self.replayed, self.recorded)
        q = other[msg.arbitration_id]
        if q:
            rec, rep = (msg, q.popleft()[0]) if side == "recorded" else (q.popleft()[0], msg)
            self._compare(rec, rep, tick)
        else:
            q = mine[msg.arbitration_id]
            if len(q) == self.MAX_LAG:
                self.dropped[side] += 1
                self._unmatched(side, *q[0])
            q.append((msg, tick))

    def _compare(self, rec: can.Message, rep: can.Message, tick: int) -> None:
        r = self.report
        r.compared += 1
        name = self._name(rec.arbitration_id)
        counts = r.by_message.setdefault(name, [0, 0])
        counts[0] += 1
        if bytes(rec.data) == bytes(rep.data):
            return
        r.differing += 1
        counts[1] += 1
        if r.first_difference is None:
            r.first_difference = self._first_signal(name, rec, rep, tick)

    def _name(self, arb_id: int) -> str:
        spec = self.protocol.by_id.get(arb_id)
        return spec.name if spec else f"0x{arb_id:X}"

    def _first_signal(self, name: str, rec: can.Message, rep: can.Message, tick: int) -> Difference:
        """The first payload signal (then counter, CRC) that differs; the bytes if none decodes apart."""
        as_bytes = Difference(tick, name, "data", bytes(rec.data).hex(), bytes(rep.data).hex())
        try:
            message = self.protocol.by_id[rec.arbitration_id].message      # of whichever of the map's DBCs
            a = message.decode(bytes(rec.data), decode_choices=False)
            b = message.decode(bytes(rep.data), decode_choices=False)
            mb = self.iface.messages.get(name)
            payload = [s.name for s in mb.payload_signals] if mb else []
            for sig in [*payload, *(s for s in a if s not in payload)]:   # values first, then counter and CRC
                if a[sig] != b.get(sig):
                    return Difference(tick, name, sig, a[sig], b.get(sig))
        except (DecodeError, KeyError, ValueError):     # undecodable bytes
            return as_bytes
        return as_bytes

    def _unmatched(self, side: str, msg: can.Message, tick: int) -> None:
        if self.report.first_difference is None:
            there = "present" if side == "recorded" else "missing"
            here = "missing" if side == "recorded" else "present"
            self.report.first_difference = Difference(tick, self._name(msg.arbitration_id), "frame", there, here)

    def finish(self) -> None:
        r = self.report
        r.unmatched_recorded = self.dropped["recorded"] + sum(len(q) for q in self.recorded.values())
        r.unmatched_replayed = self.dropped["replayed"] + sum(len(q) for q in self.replayed.values())
        for side, queues in (("recorded", self.recorded), ("replayed", self.replayed)):
            for q in queues.values():
                if q:
                    self._unmatched(side, *q[0])


def runtime_frame_ids(iface: Interface) -> set[int]:
    """Arbitration IDs of the messages the runtime sends (its requests, status, acknowledgements)."""
    return {m.frame_id for m in iface.sent_by_runtime()}


class _Capture(can.BusABC):
    """The replayed runtime's bus: every frame it sends is kept for the comparison, nothing is received.
    (A python-can virtual bus pair would deep-copy each frame and hand it over through a queue: a
    tenth of a long replay's time, for frames that never leave this process.)"""

    def __init__(self):
        super().__init__(channel="replay")
        self.sent: deque = deque()

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append(msg)

    def _recv_internal(self, timeout):
        return None, False


def replay(log: str | Path, plan: RunPlan, out_dir: Path, *, recorder=None, duration_s: float | None = None,
           progress=None) -> tuple[ReplayReport, object]:
    """Replay ``log`` through the runtime of ``plan``; (report, runtime node). The node's bus log
    (``out_dir/bus.log``: what it sent) is written here, its traces by the caller through the node
    (``runtime.app.write_run_files``)."""
    log = Path(log)
    if not log.exists():
        raise FileNotFoundError(f"bus log {log}: no such file")
    iface = plan.interface
    if iface.tick is None:
        raise ValueError(f"{iface.source}: replay runs the runtime in lockstep and needs the map's lockstep: section")
    report = ReplayReport(log=str(log))
    cmp = _Comparator(iface, report)
    out_dir.mkdir(parents=True, exist_ok=True)
    t_wall = time.perf_counter()
    with _Capture() as node_bus:
        buslog = BusLog(out_dir / "bus.log", log_rx=False)
        try:
            node = build_runtime(plan, NodeWiring(bus=node_bus, buslog=buslog, recorder=recorder),
                                 RunOptions(secoc_key=key_from_environment() or run_key_beside(log)))
            report.build_s = time.perf_counter() - t_wall
            node.trace.stream_to(out_dir / "runtime_trace.arrows")   # a long log: rows go to disk as they come
            max_ticks = round(duration_s / plan.scenario.tick_s) if duration_s else None
            _Feeder(plan, node, node_bus.sent, cmp, report, max_ticks, progress).run(can.LogReader(str(log)))
        finally:
            buslog.close()
    cmp.finish()
    report.wall_s = time.perf_counter() - t_wall
    return report, node


class _Feeder:
    """Feeds a log's frames to the runtime node tick by tick (the log's own tick frames, or synthetic ones at
    the recorded timestamps) and hands what the node sends to the comparison."""

    def __init__(self, plan: RunPlan, node, sent, cmp: "_Comparator", report: ReplayReport, max_ticks, progress):
        self.plan, self.node, self.sent, self.cmp, self.report = plan, node, sent, cmp, report
        self.max_ticks, self.progress = max_ticks, progress
        self.rt_ids = runtime_frame_ids(plan.interface)
        self.tick = -1

    def done(self) -> bool:
        return self.max_ticks is not None and self.report.ticks >= self.max_ticks

    def collect(self, k: int) -> None:
        while self.sent:
            self.report.frames_sent += 1
            self.cmp.add("replayed", self.sent.popleft(), k)

    def feed(self, msg: can.Message) -> None:
        self.report.frames_fed += 1
        k = self.node.handle(msg)
        if k is not None:
            self.tick = k
            self.report.ticks += 1
            self.collect(k)
            if self.progress and k % 1000 == 0:
                self.progress(k)

    def sim_tick(self) -> None:
        """A log without lockstep ticks: tick k at t0 + k tick_s."""
        k, iface, tick_s = self.tick + 1, self.plan.interface, self.plan.scenario.tick_s
        name = iface.tick.name
        self.feed(self.node.codec.encode(name, iface.encode_values(name, {"tick_index": k, "sim_time": k * tick_s},
                                                                   saturate=True)))

    def run(self, reader) -> None:
        report, tick_s = self.report, self.plan.scenario.tick_s
        frames = iter(reader)
        head = list(itertools.islice(frames, 2000))      # does the log carry the lockstep ticks?
        report.synthetic_ticks = not any(m.arbitration_id == self.plan.interface.tick.frame_id for m in head)
        t0 = None
        for msg in itertools.chain(head, frames):
            report.frames_read += 1
            if msg.arbitration_id in self.rt_ids:
                report.recorded_runtime_frames += 1
                self.cmp.add("recorded", msg, self.tick)
                continue
            if report.synthetic_ticks:
                t0 = msg.timestamp if t0 is None else t0
                while not self.done() and msg.timestamp > t0 + (self.tick + 1) * tick_s + 1e-9:
                    self.sim_tick()            # every frame up to the tick's time is in
            if self.done():
                break
            self.feed(msg)
        if report.synthetic_ticks and t0 is not None and not self.done():
            self.sim_tick()
        self.collect(self.tick)
        report.recorded_s = report.ticks * tick_s


def _summary_beside(log: Path) -> dict:
    """The summary of the run folder the log lies in (summary.json of `hil demo`, run_summary.json of
    `hil run`), else {}."""
    for name in ("summary.json", "run_summary.json"):
        p = log.parent / name
        if p.exists():
            try:
                return json.loads(p.read_text())
            except ValueError:
                continue
    return {}


def scenario_of_log(log: Path) -> tuple[str | None, str | None]:
    """(scenario, controller) of the run the log comes from, else (None, None)."""
    d = _summary_beside(log)
    return d.get("scenario"), d.get("controller")


def solver_of_log(log: Path) -> dict | None:
    """How the NMPC of the run beside the log computed (its summary's ``runtime.solver``), else None."""
    return _summary_beside(log).get("runtime", {}).get("solver")


QP_FORM = ("condensing", "cond_stages", "soft_slacks")   # runtime.solver keys that shape the QP


def solver_note(recorded: dict | None, replayed: dict | None) -> str | None:
    """A line saying that the recorded run and the replay solved their QPs with different HPIPM/BLASFEO
    builds (whose roundoff differs in the last bits) or in another QP form (condensing, soft slacks:
    the same solution within the IPM's tolerance), or None when not or when one is not known."""
    if not recorded or not replayed:
        return None
    if recorded.get("hpipm") != replayed.get("hpipm"):
        return (f"note: the recorded run solved its QPs with {recorded.get('hpipm') or recorded.get('qp_interface')}, "
                f"this replay with {replayed.get('hpipm') or replayed.get('qp_interface')}: NMPC requests can differ "
                "in the last bits; $HIL_BLASFEO (auto, acados, casadi) picks the build")
    form = lambda d: ", ".join(f"{k} {d.get(k, '?')}" for k in QP_FORM)
    if any(recorded.get(k) != replayed.get(k) for k in QP_FORM):
        return (f"note: the recorded run's QP form was {form(recorded)}, this replay's {form(replayed)}: NMPC "
                "requests can differ within the QP solver's tolerance (qp_condensing, qp_soft_slacks in the "
                "controller config)")
    return None


def map_of_log(log: Path) -> tuple[str | None, str | None]:
    """(interface map, DBC) the run beside the log spoke, from its summary; (None, None) if not said."""
    d = _summary_beside(log)
    d = d.get("runtime", d)
    dbc = d.get("dbc")
    return d.get("interface_map"), dbc if isinstance(dbc, str) else None   # several: the map names them


def format_report(r: ReplayReport, check: bool) -> str:
    lines = [f"replayed {r.log}: {r.frames_read} frames read, {r.frames_fed} fed to the runtime, {r.ticks} ticks"
             f"{' (at the recorded timestamps: no tick frames in the log)' if r.synthetic_ticks else ''}, "
             f"{r.frames_sent} frames sent, in {r.wall_s:.1f} s ({r.build_s:.1f} s building the runtime; "
             f"{r.real_time_factor:.1f}x real time)"]
    if check:
        if not r.recorded_runtime_frames:
            lines.append("check: the log holds no frames of the runtime to compare with")
        elif r.identical:
            lines.append(f"check: identical: {r.compared} runtime frames, bit for bit "
                         f"({', '.join(f'{k} {v[0]}' for k, v in sorted(r.by_message.items()))})")
        else:
            lines.append(f"check: DIFFERENT: first at {r.first_difference}; {r.differing} of {r.compared} compared "
                         f"frames differ, {r.unmatched_recorded} recorded frames not replayed, "
                         f"{r.unmatched_replayed} replayed frames not in the log")
    return "\n".join(lines)


__all__ = ["Difference", "ReplayReport", "replay", "runtime_frame_ids", "scenario_of_log", "map_of_log",
           "format_report"]
