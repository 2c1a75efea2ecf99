"""Fault injection for users (what CANoe's fault-injection blocks give): parsing and the fault-injecting bus.

A ``faults:`` list in a scenario or run file, e.g.::

    faults:
      - {type: drop, message: WHEEL_SPEEDS_FRONT, start_s: 1.0, end_s: 3.0, rate: 0.1, seed: 3}
      - {type: silence, message: WHEEL_SPEEDS_FRONT, start_s: 1.5, end_s: 2.0}
      - {type: foreign_traffic, frames_per_s: 1000}          # whole run

Every fault is active in the simulated-time window [start_s, end_s) (end_s None = to the end) and,
with ``count``, for at most that many frames (or controller calls).

``FaultyBus`` wraps the simulated ECU's python-can bus. ``send()`` applies, per frame (time =
``msg.timestamp``, the simulated time the sim encodes with), in this fixed order:

1. payload, at the sender: stale_payload (signal values frozen at the window's first frame),
   out_of_range (raw value written into the signal), counter_skip (the alive counter jumps once by
   ``by`` extra values and continues from there), counter_freeze (the counter stays at its value
   of the window's first frame; afterwards it continues from that value + 1); any of these
   re-protects the frame with the message's protection (the interface map's counter and CRC);
   then crc_corrupt (bit 0 of byte 2 flipped after the CRC) and wrong_dlc (data truncated to ``dlc``);
2. loss on the bus: silence, then drop (one draw per frame in the window, also for silenced frames,
   so a fault's random stream never depends on another fault);
3. duplicate (``copies`` extra copies right after the frame) and delay (frame and copies held for
   ``delay_s``; frames of one ID never overtake each other, so a frame sent behind a delayed one
   waits for it).

``on_tick(t_s)`` (once per base tick, before that tick's frames) releases delayed frames that are
due, then sends foreign traffic and error frames for (last call, t_s], N = floor(rate x active
time) - already sent, and starts ``interface_down`` once at start_s. ``recv()`` applies request_drop
to the runtime's frames at the time of the last ``on_tick``. Every random number comes from one
``numpy.random.default_rng(seed)`` per fault, drawn in frame order: a lockstep run with faults is
bit-reproducible. ``faults.controller.FaultyController`` wraps a controller for the runtime-side types
(this module knows no controller: the simulated ECU builds on it).
"""
from __future__ import annotations

import dataclasses
import difflib
import heapq
import logging
import math
import re
import subprocess
import threading
import time
from dataclasses import dataclass
from typing import Any

import can
import numpy as np

from ..canio.e2e import COUNTER_MODULO
from ..canio.protocol import MessageSpec
from ..canio.resilient import BusWrapper, bus_stats
from ..config.loader import ConfigError, from_dict
from ..interface import Interface, load_interface

log = logging.getLogger("hil_runtime.faults")

EPS_S = 1e-9
DEFAULT_FOREIGN_IDS = (0x0A5, 0x1A0, 0x3B3, 0x6F1)   # standard IDs not in dbc/hil_vehicle.dbc
ERROR_FRAME_ID = 0x008                     # SocketCAN error class CAN_ERR_PROT (protocol violation)
MAX_FRAMES_PER_S = 10_000.0                # more than a 1 Mbit/s classic CAN bus carries
CHANNEL_RE = re.compile(r"^v?can[0-9]+$")  # interface_down only ever touches vcanN / canN
CRC_FLIP = (2, 0x01)                       # crc_corrupt: byte 2, bit 0 (a payload bit, not the CRC)

_COMMON = ("type", "start_s", "end_s")
KEYS: dict[str, tuple[str, ...]] = {       # type -> keys besides type/start_s/end_s
    "drop": ("message", "rate", "seed", "count"),
    "silence": ("message", "count"),
    "delay": ("message", "delay_s", "count"),
    "duplicate": ("message", "copies", "count"),
    "stale_payload": ("message", "signal", "count"),
    "counter_skip": ("message", "by"),
    "counter_freeze": ("message", "count"),
    "crc_corrupt": ("message", "count"),
    "wrong_dlc": ("message", "dlc", "count"),
    "out_of_range": ("message", "signal", "raw_value", "count"),
    "foreign_traffic": ("frames_per_s", "ids", "seed"),
    "error_frames": ("frames_per_s",),
    "request_drop": ("message", "rate", "seed", "count"),
    "interface_down": ("channel", "duration_s"),
    "solver_failure": ("count",),
    "solver_exception": ("count",),
    "nan_plan": ("count",),
    "overrun": ("extra_s", "count"),
}
REQUIRED = {"drop": ("message", "rate"), "request_drop": ("message", "rate"), "delay": ("message", "delay_s"),
            "out_of_range": ("message", "signal"), "foreign_traffic": ("frames_per_s",),
            "error_frames": ("frames_per_s",), "interface_down": ("duration_s",), "overrun": ("extra_s",)}
RUNTIME_TYPES = ("solver_failure", "solver_exception", "nan_plan", "overrun")
SIM_TYPES = tuple(t for t in KEYS if t not in RUNTIME_TYPES)
PROTECTED_ONLY = ("counter_skip", "counter_freeze", "crc_corrupt")
_TX_ORDER = ("stale_payload", "out_of_range", "counter_skip", "counter_freeze", "crc_corrupt", "wrong_dlc",
             "silence", "drop", "duplicate", "delay")


@dataclass(frozen=True)
class FaultSpec:
    """One fault, resolved (defaults filled in). Times [s] are simulated time."""
    type: str
    message: str | None = None        # DBC message name (per-message types)
    start_s: float = 0.0
    end_s: float | None = None        # None: to the end of the run
    rate: float | None = None         # drop / request_drop: probability per frame
    seed: int = 0
    delay_s: float | None = None      # delay
    copies: int = 1                   # duplicate: extra copies per frame
    count: int | None = None          # max frames (controller calls) affected; None = all in the window
    by: int = 1                       # counter_skip: extra counter values skipped, once
    signal: str | None = None         # out_of_range (required), stale_payload (None = all payload signals)
    raw_value: int | None = None      # out_of_range: raw value written (default: largest the bit length allows)
    dlc: int = 5                      # wrong_dlc: truncated length [bytes]
    frames_per_s: float | None = None # foreign_traffic, error_frames
    ids: tuple[int, ...] | None = None  # foreign_traffic: arbitration IDs (none in the DBC)
    extra_s: float | None = None      # overrun: extra wall time per control call
    channel: str | None = None        # interface_down: vcanN/canN (default: the bus's channel)
    duration_s: float | None = None   # interface_down: time the interface stays down (wall time)
    index: int = -1                   # position in the faults list (stats key)
    source: str = ""                  # file it came from

    @property
    def where(self) -> str:
        return f"{self.source}: faults[{self.index}]"

    def in_window(self, t_s: float) -> bool:
        return t_s >= self.start_s - EPS_S and (self.end_s is None or t_s < self.end_s - EPS_S)

    def describe(self) -> str:
        """Short label, e.g. ``drop WHEEL_SPEEDS_FRONT rate=0.1 seed=3 [1-3 s]``."""
        parts = [self.type] + ([self.message] if self.message else [])
        for key in KEYS[self.type]:
            if key == "message" or key == "ids" and self.ids == DEFAULT_FOREIGN_IDS:
                continue
            value = getattr(self, key)
            default = _DEFAULTS[key]
            if value is not None and value != default or key in REQUIRED.get(self.type, ()):
                parts.append(f"{key}={_fmt_value(value)}")
        end = "end" if self.end_s is None else f"{self.end_s:g}"
        if self.type != "interface_down":
            parts.append(f"[{self.start_s:g}-{end} s]")
        else:
            parts.append(f"[at {self.start_s:g} s]")
        return " ".join(parts)


_DEFAULTS = {f.name: f.default for f in dataclasses.fields(FaultSpec)}


def _fmt_value(v: Any) -> str:
    if isinstance(v, tuple):
        return ",".join(f"0x{x:X}" for x in v)
    return f"{v:g}" if isinstance(v, float) else str(v)


# ---------------------------------------------------------------------------------------- parsing
def parse_faults(data: Any, source: str, path: str = "faults", iface: Interface | None = None
                 ) -> tuple[FaultSpec, ...]:
    """Check a YAML ``faults:`` list against the interface map and its DBC; every error is a ConfigError
    naming file and key."""
    if data is None:
        return ()
    if not isinstance(data, (list, tuple)):
        raise ConfigError(source, path, f"expected a list of faults, got {data!r}")
    iface = iface or load_interface()
    return tuple(_parse_one(item, i, source, f"{path}[{i}]", iface) for i, item in enumerate(data))


def _did_you_mean(word: Any, options) -> str:
    """`` (did you mean 'X'?)``: the closest option, compared without case."""
    by_lower = {str(o).lower(): o for o in options}
    close = difflib.get_close_matches(str(word).lower(), list(by_lower), n=1, cutoff=0.5)
    return f" (did you mean {by_lower[close[0]]!r}?)" if close else ""


def _parse_one(item: Any, index: int, source: str, path: str, iface: Interface) -> FaultSpec:
    if not isinstance(item, dict):
        raise ConfigError(source, path, f"expected a mapping with a 'type' key, got {item!r}")
    kind = item.get("type")
    if kind is None:
        raise ConfigError(source, f"{path}.type", f"missing required key; expected one of: {', '.join(KEYS)}")
    if kind not in KEYS:
        raise ConfigError(source, f"{path}.type",
                          f"unknown fault type {kind!r}{_did_you_mean(kind, KEYS)}; expected one of: {', '.join(KEYS)}")
    allowed = _COMMON + KEYS[kind]
    if kind == "interface_down":
        allowed = ("type", "start_s") + KEYS[kind]
    for key in item:
        if key not in allowed:
            used_by = [t for t, keys in KEYS.items() if key in keys]
            why = f"not used by type {kind}" if used_by or key in _COMMON else \
                f"unknown key{_did_you_mean(key, allowed)}"
            raise ConfigError(source, f"{path}.{key}", f"{why}; keys for {kind}: {', '.join(allowed)}")
    for key in REQUIRED.get(kind, ("message",) if "message" in KEYS[kind] else ()):
        if key not in item:
            raise ConfigError(source, f"{path}.{key}", f"missing required key for type {kind}")
    spec = from_dict(FaultSpec, item, source=source, path=path)
    return _resolve(dataclasses.replace(spec, index=index, source=str(source)), source, path, iface)


def _resolve(f: FaultSpec, source: str, path: str, iface: Interface) -> FaultSpec:
    protocol = iface.protocol

    def bad(key: str, text: str):
        return ConfigError(source, f"{path}.{key}", text)

    if f.start_s < 0:
        raise bad("start_s", f"expected a time >= 0 s, got {f.start_s:g}")
    if f.end_s is not None and f.end_s <= f.start_s:
        raise bad("end_s", f"expected end_s > start_s ({f.start_s:g} s), got {f.end_s:g}")
    if f.rate is not None and not 0.0 < f.rate <= 1.0:
        raise bad("rate", f"expected a probability in (0, 1], got {f.rate:g}")
    if f.seed < 0:
        raise bad("seed", f"expected an integer >= 0, got {f.seed}")
    if f.count is not None and f.count < 1:
        raise bad("count", f"expected an integer >= 1 (or leave it out: every frame in the window), got {f.count}")
    for key in ("delay_s", "extra_s", "duration_s"):
        v = getattr(f, key)
        if v is not None and not v > 0:
            raise bad(key, f"expected a time > 0 s, got {v:g}")
    if f.duration_s is not None and f.duration_s > 60:
        raise bad("duration_s", f"expected at most 60 s, got {f.duration_s:g}")
    if f.extra_s is not None and f.extra_s > 10:
        raise bad("extra_s", f"expected at most 10 s per control call, got {f.extra_s:g}")
    if f.copies < 1:
        raise bad("copies", f"expected an integer >= 1, got {f.copies}")
    if not 1 <= f.by <= COUNTER_MODULO - 2:
        raise bad("by", f"expected 1..{COUNTER_MODULO - 2} extra counter values (4-bit alive counter), got {f.by}")
    if f.frames_per_s is not None and not 0 < f.frames_per_s <= MAX_FRAMES_PER_S:
        raise bad("frames_per_s", f"expected a rate in (0, {MAX_FRAMES_PER_S:g}] frames/s, got {f.frames_per_s:g}")
    if f.channel is not None and not CHANNEL_RE.match(f.channel):
        raise bad("channel", f"expected a SocketCAN interface vcanN or canN, got {f.channel!r}")
    if f.type == "foreign_traffic":
        f = _resolve_ids(f, protocol, bad)
    if f.message is None:
        return f
    spec = _message(f, iface, bad)
    if f.type == "wrong_dlc" and not 0 <= f.dlc < spec.length:
        raise bad("dlc", f"expected a length 0..{spec.length - 1} bytes (shorter than {spec.name}'s {spec.length}), "
                         f"got {f.dlc}")
    if f.signal is not None:
        names = [s.name for s in iface.messages[spec.name].payload_signals]
        if f.signal not in names:
            raise bad("signal", f"no payload signal {f.signal!r} in {spec.name}{_did_you_mean(f.signal, names)}; "
                                f"expected one of: {', '.join(names)}")
    if f.type == "out_of_range":
        f = _resolve_raw(f, iface.messages[spec.name], bad)
    return f


def _message(f: FaultSpec, iface: Interface, bad) -> MessageSpec:
    protocol = iface.protocol
    if f.message not in protocol.by_name:
        raise bad("message", f"no message {f.message!r} in {protocol.path}"
                             f"{_did_you_mean(f.message, protocol.by_name)}")
    spec = protocol.by_name[f.message]
    runtime = [m.name for m in iface.sent_by_runtime()]
    vehicle = [m.name for m in iface.sent_by_vehicle()]
    if f.type == "request_drop":
        if spec.name not in runtime:
            raise bad("message", f"request_drop acts on frames the runtime sends; {iface.source} does not map "
                                 f"{spec.name} as one (expected one of: {', '.join(runtime)})")
    elif spec.name not in vehicle:
        raise bad("message", f"{f.type} acts on frames the simulated ECU sends; {spec.name} is not one of them in "
                             f"{iface.source} (use request_drop for the runtime's frames)")
    prot = iface.messages[spec.name].protection
    if f.type in PROTECTED_ONLY and not (prot.has_crc if f.type == "crc_corrupt" else prot.has_counter):
        raise bad("message", f"{f.type} needs an E2E-protected message; {spec.name} has no "
                             f"{'CRC signal' if f.type == 'crc_corrupt' else 'alive counter'} in {iface.source}")
    return spec


def _resolve_ids(f: FaultSpec, protocol, bad) -> FaultSpec:
    if f.ids is None:
        return dataclasses.replace(f, ids=tuple(i for i in DEFAULT_FOREIGN_IDS if i not in protocol.by_id))
    if not f.ids:
        raise bad("ids", "expected at least one arbitration ID")
    for j, i in enumerate(f.ids):
        if not 0 <= i <= 0x1FFFFFFF:
            raise bad(f"ids[{j}]", f"expected a CAN ID 0..0x1FFFFFFF, got {i}")
        if i in protocol.by_id:
            raise bad(f"ids[{j}]", f"0x{i:X} is {protocol.by_id[i].name} in {protocol.path}; "
                                   "foreign traffic needs IDs that are not in the DBC")
    return f


def _raw_limits(sig) -> tuple[int, int]:
    if sig.is_signed:
        return -(1 << (sig.length - 1)), (1 << (sig.length - 1)) - 1
    return 0, (1 << sig.length) - 1


def _resolve_raw(f: FaultSpec, mb, bad) -> FaultSpec:
    spec = mb.spec
    sig = next(s for s in mb.payload_signals if s.name == f.signal)
    lo, hi = _raw_limits(sig)
    raw = hi if f.raw_value is None else f.raw_value
    if not lo <= raw <= hi:
        raise bad("raw_value", f"expected a raw value {lo}..{hi} ({sig.length}-bit "
                               f"{'signed' if sig.is_signed else 'unsigned'} {spec.name}.{sig.name}), got {raw}")
    phys = raw * sig.scale + sig.offset
    tol = 1e-9 * max(1.0, abs(phys))
    inside = (sig.minimum is None or phys >= sig.minimum - tol) and (sig.maximum is None or phys <= sig.maximum + tol)
    if inside:
        what = "the largest raw value" if f.raw_value is None else "raw value"
        raise bad("raw_value", f"{what} {raw} of {spec.name}.{sig.name} decodes to {phys:g}, inside the DBC range "
                               f"[{sig.minimum:g}, {sig.maximum:g}]; give a raw_value {lo}..{hi} that decodes "
                               "outside it")
    return dataclasses.replace(f, raw_value=raw)


def sim_side(faults) -> tuple[FaultSpec, ...]:
    """Faults the bus wrapper of the simulated ECU applies (frames, traffic, interface)."""
    return tuple(f for f in faults if f.type in SIM_TYPES)


def runtime_side(faults) -> tuple[FaultSpec, ...]:
    """Faults the controller wrapper applies inside the runtime."""
    return tuple(f for f in faults if f.type in RUNTIME_TYPES)


# ---------------------------------------------------------------------------------------- bus side
class State:
    """Run-time state of one fault."""

    def __init__(self, spec: FaultSpec):
        self.spec = spec
        self.rng = np.random.default_rng(spec.seed)
        self.affected = 0          # frames / calls the fault acted on (the ``count`` limit)
        self.fired = False         # counter_skip, interface_down: done once
        self.frozen: dict | None = None   # stale_payload: raw values at the window's first frame
        self.frozen_counter: int | None = None
        self.injected = 0          # foreign_traffic / error_frames: frames sent so far
        self.id_cursor = 0

    def active(self, t_s: float) -> bool:
        s = self.spec
        return s.in_window(t_s) and (s.count is None or self.affected < s.count)

    def target(self, t_s: float) -> int:
        """Injected frames due by t_s: floor(rate x active time so far)."""
        s = self.spec
        end = t_s if s.end_s is None else min(t_s, s.end_s)
        return int(math.floor(s.frames_per_s * max(0.0, end - s.start_s) + 1e-9))


def _frame(arb_id: int, data, t_s: float, *, error: bool = False) -> can.Message:
    data = bytes(data)
    return can.Message(arbitration_id=arb_id, is_extended_id=arb_id > 0x7FF, data=data, dlc=len(data),
                       timestamp=t_s, is_fd=False, is_error_frame=error)


def interface_down(channel: str, duration_s: float, ip_cmd=("ip",), report=None) -> bool:
    """``ip link set CHANNEL down``, sleep ``duration_s``, ``ip link set CHANNEL up``; True if both worked.

    Only a CAN interface named vcanN/canN is touched (checked by name and by ``ip -d link show``
    reporting ``link/can``). Problems go to ``report(text)`` (default: the log) and never raise."""
    report = report or log.error
    if not CHANNEL_RE.match(channel):
        report(f"interface_down: refusing to touch {channel!r} (only vcanN/canN)")
        return False

    def ip(*args) -> tuple[bool, str, str]:
        try:
            r = subprocess.run([*ip_cmd, *args], capture_output=True, text=True, timeout=10)
        except (OSError, subprocess.TimeoutExpired) as exc:
            return False, "", str(exc)
        return r.returncode == 0, r.stdout, r.stderr.strip()

    ok, out, err = ip("-d", "link", "show", "dev", channel)
    if not ok or "link/can" not in out:
        report(f"interface_down: {channel} is not a CAN interface here ({err or 'no link/can'}); not touched")
        return False
    ok, _, err = ip("link", "set", channel, "down")
    if not ok:
        hint = " (needs root or CAP_NET_ADMIN)" if re.search(r"permit|denied", err, re.I) else ""
        report(f"interface_down: `ip link set {channel} down` failed: {err}{hint}")
        return False
    up = False
    try:
        time.sleep(duration_s)
    finally:
        up, _, err = ip("link", "set", channel, "up")
        if not up:
            report(f"interface_down: `ip link set {channel} up` FAILED: {err}; bring it up by hand")
    return up


class FaultyBus(BusWrapper):
    """The simulated ECU's python-can bus with the sim-side faults applied (a ``canio.resilient.BusWrapper``).

    ``send(msg)`` returns the frames put on the bus now (python-can callers ignore it; a bus log
    can write exactly those); ``on_tick(t_s)`` returns the frames it sent. Errors of the wrapped
    bus on the sim's own frames propagate; on frames the wrapper sends itself (delayed, foreign,
    error frames) they are counted in ``stats[i]["tx_errors"]`` and kept in ``last_error``.
    ``bus`` is the wrapped bus (a ResilientBus in ``hil sim``: it reopens the interface itself);
    ``failures`` and ``reopens`` are the wrapped bus's (``canio.resilient.bus_stats``). Filters
    (``set_filters``) act before request_drop, as an acceptance filter would: a filtered-out frame
    draws no random number, wherever the filter sits. Whoever opened the wrapped bus closes it;
    ``shutdown()`` waits for a running interface_down, then shuts the wrapped bus down (once)."""

    def __init__(self, bus, iface: Interface, faults, *, ip_cmd=("ip",)):
        self.iface = iface
        protocol = iface.protocol
        self._by_id = protocol.by_id
        self.ip_cmd = tuple(ip_cmd)
        faults = sim_side(faults)
        self.faults = faults
        self._tx: dict[int, list[State]] = {}
        self._rx: dict[int, list[State]] = {}
        self._traffic: list[State] = []
        self._ifdown: list[tuple[State, str]] = []
        order = {t: i for i, t in enumerate(_TX_ORDER)}
        for f in faults:
            st = State(f)
            if f.type == "request_drop":
                self._rx.setdefault(protocol[f.message].frame_id, []).append(st)
            elif f.type in ("foreign_traffic", "error_frames"):
                self._traffic.append(st)
            elif f.type == "interface_down":
                self._ifdown.append((st, self._channel(f, bus)))
            else:
                self._tx.setdefault(protocol[f.message].frame_id, []).append(st)
        for states in self._tx.values():
            states.sort(key=lambda s: (order[s.spec.type], s.spec.index))
        self.stats = {f.index: {"type": f.type, "message": f.message, "seen": 0, "dropped": 0, "delayed": 0,
                                "duplicated": 0, "corrupted": 0, "injected": 0, "tx_errors": 0} for f in faults}
        self.events: list[tuple[float, str]] = []   # (t_s, text): interface_down outcomes, problems
        self.last_error: Exception | None = None
        self.t_s: float | None = None               # simulated time of the last on_tick
        self._offset: dict[int, int] = {}           # per ID: counter offset (counter_skip / after a freeze)
        self._queue: list = []                      # heap of (due_s, seq, arb_id, [frames])
        self._last_due: dict[int, float] = {}
        self._queued: dict[int, int] = {}
        self._seq = 0
        self._threads: list[threading.Thread] = []
        super().__init__(bus)

    @staticmethod
    def _channel(f: FaultSpec, bus) -> str:
        inner = bus
        while isinstance(inner, BusWrapper) and inner.bus is not None:   # e.g. a ResilientBus: its bus
            inner = inner.bus
        module = type(inner).__module__
        if module.startswith("can.interfaces.") and not module.startswith("can.interfaces.socketcan"):
            raise ConfigError(f.source, f"faults[{f.index}].type",
                              f"interface_down needs a socketcan bus; this run's bus is {type(inner).__name__}")
        channel = f.channel or getattr(inner, "channel", None)
        if not isinstance(channel, str) or not CHANNEL_RE.match(channel):
            got = repr(channel) if isinstance(channel, str) else "no channel name"
            raise ConfigError(f.source, f"faults[{f.index}].channel",
                              f"interface_down needs a SocketCAN channel vcanN/canN; the bus gives {got}")
        return channel

    # ------------------------------------------------------------------ python-can interface
    @property
    def failures(self) -> int:
        """The wrapped bus's failures (a ResilientBus's; 0 for a plain python-can bus)."""
        return bus_stats(self.bus).failures

    @property
    def reopens(self) -> int:
        return bus_stats(self.bus).reopens

    def shutdown(self) -> None:
        """Wait for a running interface_down (so the interface is up again), then shut the bus down (once)."""
        for th in self._threads:
            th.join()
        super().shutdown()

    def __del__(self) -> None:
        """No "not properly shut down" warning: the wrapped bus belongs to whoever opened it (``nodeio.node_io``,
        the lockstep harness), who shuts it down; a bus left open warns by itself."""

    def send(self, msg: can.Message, timeout: float | None = None) -> list[can.Message]:
        states = self._tx.get(msg.arbitration_id)
        if states is None or msg.is_error_frame or msg.is_remote_frame:
            self.bus.send(msg, timeout)
            return [msg]
        group, delay_s = self._apply(msg, states)
        if not group:
            return []
        aid = msg.arbitration_id
        if delay_s > 0 or self._queued.get(aid):
            group = [_frame(aid, m.data, m.timestamp) if m is msg else m for m in group]  # own objects
            due = max(float(msg.timestamp) + delay_s, self._last_due.get(aid, -math.inf))
            self._last_due[aid] = due
            self._queued[aid] = self._queued.get(aid, 0) + 1
            heapq.heappush(self._queue, (due, self._seq, aid, group))
            self._seq += 1
            return []
        for m in group:
            self.bus.send(m, timeout)
        return group

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        """The next frame the filters accept and request_drop keeps (python-can's ``recv`` calls this)."""
        if not self._rx:
            return super()._recv_internal(timeout)       # python-can's software filter in recv, if any
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
            m = self._recv_wrapped(remaining)             # None from the wrapped bus: recv returns None
            if (self._filters_below or self._matches_filters(m)) and self.keep_received(m):
                return m, True

    def keep_received(self, msg: can.Message) -> bool:
        """request_drop on one frame from the runtime (time: the last on_tick); False = dropped."""
        states = self._rx.get(msg.arbitration_id)
        if not states or msg.is_error_frame:
            return True
        t = 0.0 if self.t_s is None else self.t_s
        keep = True
        for st in states:
            if st.active(t):
                self.stats[st.spec.index]["seen"] += 1
                if st.rng.random() < st.spec.rate:
                    st.affected += 1
                    self.stats[st.spec.index]["dropped"] += 1
                    keep = False
        return keep

    # ------------------------------------------------------------------ per tick
    def on_tick(self, t_s: float) -> list[can.Message]:
        """Release due delayed frames, send foreign traffic / error frames since the last call, start interface_down."""
        t_s = float(t_s)
        first = self.t_s is None
        self.t_s = t_s
        for st, channel in self._ifdown:
            if not st.fired and t_s >= st.spec.start_s - EPS_S:
                st.fired = True
                self._start_ifdown(st, channel, t_s)
        sent = []
        while self._queue and self._queue[0][0] <= t_s + EPS_S:
            _, _, aid, group = heapq.heappop(self._queue)
            self._queued[aid] -= 1
            for m in group:
                m.timestamp = t_s
                if self._send_own(m, None):
                    sent.append(m)
        for st in self._traffic:
            target = st.target(t_s)
            if first:
                st.injected = target     # no burst for the time before the first call
                continue
            n, st.injected = target - st.injected, target
            for m in self._traffic_frames(st, n, t_s):
                if self._send_own(m, st):
                    sent.append(m)
                    self.stats[st.spec.index]["injected"] += 1
        return sent

    def _traffic_frames(self, st: State, n: int, t_s: float) -> list[can.Message]:
        if n <= 0:
            return []
        if st.spec.type == "error_frames":
            return [_frame(ERROR_FRAME_ID, bytes(8), t_s, error=True) for _ in range(n)]
        ids = st.spec.ids
        payloads = st.rng.integers(0, 256, size=(n, 8), dtype=np.uint8)
        out = []
        for row in payloads:
            out.append(_frame(ids[st.id_cursor % len(ids)], row.tobytes(), t_s))
            st.id_cursor += 1
        return out

    def _send_own(self, m: can.Message, st: State | None) -> bool:
        try:
            self.bus.send(m)
            return True
        except can.CanError as exc:
            self.last_error = exc
            if st is not None:
                self.stats[st.spec.index]["tx_errors"] += 1
            return False

    def _start_ifdown(self, st: State, channel: str, t_s: float) -> None:
        def report(text: str) -> None:
            self.events.append((t_s, text))
            log.error("%s", text)

        def run() -> None:
            if interface_down(channel, st.spec.duration_s, self.ip_cmd, report):
                self.events.append((t_s, f"interface_down: {channel} was down for {st.spec.duration_s:g} s"))
                st.affected += 1

        self.events.append((t_s, f"interface_down: {channel} down for {st.spec.duration_s:g} s"))
        th = threading.Thread(target=run, name=f"fault-interface-down-{channel}", daemon=True)
        self._threads.append(th)
        th.start()

    # ------------------------------------------------------------------ one frame
    def _apply(self, msg: can.Message, states: list[State]) -> tuple[list[can.Message], float]:
        """The frames (original first, then copies) this send puts out, and their delay [s]."""
        t = float(msg.timestamp)
        spec = self._by_id[msg.arbitration_id]
        aid = spec.frame_id
        data = bytes(msg.data)
        mb = self.iface.messages[spec.name]
        prot = mb.protection
        protected = prot.kind != "none" and len(data) == spec.length
        counter_in = prot.counter_bits.read(data) if protected and prot.has_counter else 0
        COUNTER_MODULO = prot.counter_modulo   # noqa: N806 - this message's counter range
        counter = (counter_in + self._offset.get(aid, 0)) % COUNTER_MODULO
        raw = None
        reprotect = counter != counter_in
        flip = truncate = None
        lost = False
        delay_s = 0.0
        copies = 0
        for st in states:
            f, stats = st.spec, self.stats[st.spec.index]
            kind = f.type
            if kind == "counter_freeze" and st.frozen_counter is not None and not st.active(t):
                # the freeze is over: the counter continues from the frozen value + 1
                counter = (st.frozen_counter + 1) % COUNTER_MODULO
                self._offset[aid] = (counter - counter_in) % COUNTER_MODULO
                reprotect = counter != counter_in
                st.frozen_counter = None
            if kind == "counter_skip":
                if st.fired or not f.in_window(t):
                    continue
                st.fired = True
                self._offset[aid] = (self._offset.get(aid, 0) + f.by) % COUNTER_MODULO
                counter = (counter + f.by) % COUNTER_MODULO
                reprotect = True
                stats["seen"] += 1
                stats["corrupted"] += 1
                continue
            if not st.active(t):
                continue
            stats["seen"] += 1
            if kind == "stale_payload":
                raw = raw if raw is not None else self._decode_raw(spec, data)
                if st.frozen is None:
                    names = [f.signal] if f.signal else [s.name for s in mb.payload_signals]
                    st.frozen = {n: raw[n] for n in names}
                raw.update(st.frozen)
            elif kind == "out_of_range":
                raw = raw if raw is not None else self._decode_raw(spec, data)
                raw[f.signal] = f.raw_value
            elif kind == "counter_freeze":
                if st.frozen_counter is None:
                    st.frozen_counter = counter
                counter = st.frozen_counter
                reprotect = True
            elif kind == "crc_corrupt":
                flip = CRC_FLIP
            elif kind == "wrong_dlc":
                truncate = f.dlc
            elif kind == "silence":
                lost = True
                stats["dropped"] += 1
            elif kind == "drop":
                if st.rng.random() < f.rate:
                    lost = True
                    stats["dropped"] += 1
                else:
                    continue      # not affected: does not count against ``count``
            elif kind == "duplicate":
                copies += f.copies
                stats["duplicated"] += f.copies
            elif kind == "delay":
                delay_s = max(delay_s, f.delay_s)
                stats["delayed"] += 1
            if kind in ("stale_payload", "out_of_range", "counter_freeze", "crc_corrupt", "wrong_dlc"):
                stats["corrupted"] += 1
            st.affected += 1
        if lost:
            return [], 0.0
        changed = raw is not None or reprotect or flip is not None or truncate is not None
        if not changed and not copies:
            return [msg], delay_s
        if raw is not None or reprotect:
            buf = bytearray(spec.message.encode(raw, scaling=False, padding=False, strict=False)) \
                if raw is not None else bytearray(data)
            if protected:
                prot.seal(buf, counter if prot.has_counter else None)
            data = bytes(buf)
        if flip is not None and len(data) > flip[0]:
            buf = bytearray(data)
            buf[flip[0]] ^= flip[1]
            data = bytes(buf)
        if truncate is not None:
            data = data[:truncate]
        first = _frame(aid, data, t) if changed else msg
        return [first] + [_frame(aid, data, t) for _ in range(copies)], delay_s

    @staticmethod
    def _decode_raw(spec: MessageSpec, data: bytes) -> dict:
        return dict(spec.message.decode(data, decode_choices=False, scaling=False))

    def summary(self) -> dict:
        """JSON-able: per fault index its label and counts, interface_down events."""
        by_index = {f.index: f for f in self.faults}
        return {"faults": {str(i): dict(s, label=by_index[i].describe()) for i, s in self.stats.items()},
                "events": [{"t_s": t, "text": x} for t, x in self.events],
                "pending_delayed": sum(len(g) for *_, g in self._queue)}


__all__ = ["FaultSpec", "parse_faults", "sim_side", "runtime_side", "FaultyBus", "State",
           "interface_down", "KEYS", "SIM_TYPES", "RUNTIME_TYPES", "DEFAULT_FOREIGN_IDS"]
