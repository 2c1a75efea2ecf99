"""Check a recorded bus log against an interface map (``hil interface check MAP --log FILE``).

Every frame of a mapped message (inputs, outputs, the lockstep pair) is checked with the map, stricter
than the receive monitor (``canio/monitor.py``), which tolerates single faults: the length (a remote
frame is a wrong length), the checksum or CRC (expected vs found), the alive counter (the step modulo
the counter's modulo must be 1: a repeat or a jump is named; a frame whose checksum fails carries no
trustworthy counter, so the next frame is not compared with it), the SecOC MAC and freshness (only
with the key), the DBC range of every mapped signal, and the "no value" conventions (a VAL_ SNA value,
a validity flag that is not set: ``MessageBinding.rx_rule()``). Per message, the median period of
its frames in the log is compared with the map's cycle time: more than ``CYCLE_TOLERANCE`` off, or a
cyclic message with no cycle time at all, is a finding; event messages are exempt. Frames of IDs the
map does not use are counted as other traffic, never a failure; a mapped message that is not in the
log is listed, not failed.

The checks are pure functions over python-can frames (``can.Message``: ``timestamp`` [s],
``arbitration_id``, ``data``), in one pass over any iterable (a log of hours is not held in memory).
The edges, marked below, read the log, the SecOC key and the map's YAML, and write ``--write-cycles``.
"""
from __future__ import annotations

import copy
import math
import statistics
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import can
import yaml

from ..canio.protection import Protection
from ..canio.protocol import Protocol
from ..canio.secoc import (KEY_ENV, KEY_FILE_ENV, RUN_KEY_FILE, SecOCReceiver, attach_properties, key_from_environment,
                           run_key_beside)
from ..config.loader import ConfigError, load_yaml
from ..paths import dbc_dir
from .resolve import LOCKSTEP_DBC, dbc_paths

CYCLE_TOLERANCE = 0.2            # a median period more than 20 % off the map's cycle time is a finding
CYCLE_ROUND_S = 0.001            # --write-cycles: periods rounded to 1 ms
_SHOWN_IDS = 8                   # other traffic: the IDs listed by number (the rest counted)


# ---------------------------------------------------------------------------- results
@dataclass(frozen=True)
class Finding:
    """One failed check of one frame: ``check`` ("length", "checksum", "E2E CRC", "counter", "MAC", "freshness",
    "decode", "no value", "validity", "range") and what was found."""
    check: str
    detail: str


@dataclass(frozen=True)
class FirstFailure:
    """The first failing frame of a message: its position in the log (1 = the first frame), time [s], findings."""
    index: int
    t_s: float
    findings: tuple[Finding, ...]


@dataclass(frozen=True)
class Cycle:
    """A message's timing in the log: median period [s] (None with fewer than two frames) vs the map's cycle
    [s] (None: none given, or an event message)."""
    median_s: float | None
    map_s: float | None
    event: bool
    finding: str | None = None


@dataclass(frozen=True)
class MessageResult:
    name: str
    frame_id: int
    role: str                               # "input", "output", "tick" or "ack"
    frames: int                             # frames of this ID in the log
    ok: int                                 # frames that passed every frame check
    failed: dict                            # check -> frames that failed it
    first: FirstFailure | None
    cycle: Cycle
    checked: tuple[str, ...]                # what was checked per frame, e.g. ("tesla checksum", "counter mod 16")
    notes: tuple[str, ...] = ()             # what was not checked, and why

    @property
    def present(self) -> bool:
        return self.frames > 0

    @property
    def passed(self) -> bool:
        """True when every frame passed and the timing fits (a message not in the log passes)."""
        return not self.present or (not self.failed and self.cycle.finding is None)


@dataclass(frozen=True)
class LogReport:
    source: str                             # the map file
    dbc: str                                # its DBC files
    messages: tuple[MessageResult, ...]
    frames: int                             # all frames of the log
    t_first_s: float | None
    t_last_s: float | None
    other_frames: int                       # frames of IDs the map does not use
    other_ids: tuple[int, ...]
    error_frames: int
    warnings: tuple[str, ...]               # the map's caveats (non-strict DBC loads, unit overrides)

    @property
    def failed(self) -> tuple[MessageResult, ...]:
        return tuple(m for m in self.messages if not m.passed)

    @property
    def passed(self) -> bool:
        """Every mapped message in the log passes; a log without any frame of the map fails (the wrong log?)."""
        return any(m.present for m in self.messages) and not self.failed


# ---------------------------------------------------------------------------- frame checks (pure)
@dataclass(frozen=True)
class _Rules:
    """What is checked on one message's frames (from its MessageBinding)."""
    length: int
    protection: Protection
    counter: object                         # data -> raw counter, or None
    decode: object                          # cantools decode_simple
    invalid: tuple                          # (signal, values meaning "no value")
    validity: tuple                         # (flag signal, values meaning valid)
    ranges: tuple                           # (signal, lo, hi) of the mapped signals [DBC units]


def _rules(m) -> _Rules:
    rule = m.rx_rule()
    ranges = tuple((b.signal, b.lo, b.hi) for b in m.bindings if b.lo is not None)
    return _Rules(m.spec.length, m.protection, m.protection.counter_reader(), m.spec.message.decode_simple,
                  rule.invalid, rule.validity, ranges)


def length_finding(length: int, msg: can.Message) -> Finding | None:
    """A frame whose data is not the DBC's ``length`` bytes (or a remote frame)."""
    if msg.is_remote_frame:
        return Finding("length", f"remote frame, expected {length} data bytes")
    if len(msg.data) != length:
        return Finding("length", f"{len(msg.data)} bytes, expected {length}")
    return None


def checksum_finding(p: Protection, data) -> Finding | None:
    """The checksum or E2E CRC a frame carries vs the one the protection computes (None: it matches, or none)."""
    if not p.has_crc:
        return None
    expected, found = p.expected_checksum(data), p.found_checksum(data)
    if expected == found:
        return None
    bits = p.checksum_bits.mask.bit_length() if p.checksum_bits is not None else (8 if p.kind == "e2e_profile2" else 16)
    digits = (bits + 3) // 4
    return Finding("checksum" if p.checksum is not None else "E2E CRC",
                   f"expected 0x{expected:0{digits}X} found 0x{found:0{digits}X}")


def counter_finding(counter: int, last: int | None, modulo: int) -> Finding | None:
    """The alive counter's step from the previous frame's ``last`` (None: none to compare) must be 1 mod ``modulo``."""
    if last is None:
        return None
    step = (counter - last) % modulo
    if step == 1:
        return None
    if step == 0:
        return Finding("counter", f"repeat: {counter} again")
    return Finding("counter", f"jump: {counter} after {last} (step {step}, expected 1)")


def value_findings(r: _Rules, data) -> list[Finding]:
    """Decoding, the "no value" conventions and the DBC ranges of the mapped signals (a signal at a value
    that means "no value" is not range-checked: SNA often lies outside the range)."""
    try:
        values = r.decode(bytes(data), decode_choices=False)
    except Exception as exc:  # noqa: BLE001 - cantools raises several types for undecodable data
        return [Finding("decode", f"cantools cannot decode it: {exc}")]
    out, none = [], set()                      # a signal a multiplexer leaves out of this frame is not checked
    for sig, vals in r.invalid:
        if sig in values and values[sig] in vals:
            out.append(Finding("no value", f"{sig} = {values[sig]:g} means no value"))
            none.add(sig)
    for sig, vals in r.validity:
        if sig in values and values[sig] not in vals:
            out.append(Finding("validity", f"{sig} = {values[sig]:g}, valid: {', '.join(f'{v:g}' for v in vals)}"))
    for sig, lo, hi in r.ranges:
        v = values.get(sig, lo)
        if sig not in none and not (lo - 1e-9 <= v <= hi + 1e-9):      # also true for NaN
            out.append(Finding("range", f"{sig} = {v:g} outside [{lo:g}, {hi:g}]"))
    return out


def secoc_finding(result: str) -> Finding | None:
    """A ``SecOCReceiver.check`` result as a finding."""
    if result == "ok":
        return None
    if result == "stale":
        return Finding("freshness", "a valid MAC for an old freshness value (a replayed frame)")
    return Finding("MAC", "does not verify (forged, corrupted or another key)")


def frame_findings(r: _Rules, msg: can.Message, last_counter: int | None, mac=None) -> tuple[list[Finding], int | None]:
    """(findings, the counter the next frame is compared with) of one frame; ``mac``: data -> SecOC result or None."""
    bad = length_finding(r.length, msg)
    if bad is not None:
        return [bad], None
    data = msg.data
    crc = checksum_finding(r.protection, data)
    out = [crc] if crc is not None else []
    if mac is not None:
        out += [f for f in (secoc_finding(mac(data)),) if f is not None]
    counter = None
    if r.counter is not None and crc is None:
        counter = r.counter(data)
        step = counter_finding(counter, last_counter, r.protection.counter_modulo)
        out += [step] if step is not None else []
    return out + value_findings(r, data), counter


def cycle_check(times: list[float], map_s: float | None, event: bool) -> Cycle:
    """The median period of frames at ``times`` [s] vs the map's cycle ``map_s`` [s]."""
    periods = [b - a for a, b in zip(times, times[1:])]
    median = statistics.median(periods) if periods else None
    if event or median is None:
        return Cycle(median, map_s, event)
    if not map_s:
        return Cycle(median, None, False, f"cyclic ({1e3 * median:.1f} ms in the log) but no cycle time in the DBC "
                                          "or the map (--write-cycles fills it)")
    off = median / map_s - 1.0
    if abs(off) > CYCLE_TOLERANCE:
        return Cycle(median, map_s, False, f"cycle {1e3 * median:.1f} ms in the log vs {1e3 * map_s:g} ms in the map "
                                           f"({100 * off:+.0f} %)")
    return Cycle(median, map_s, False)


def _map_entry(spec, key: str):
    """The MessageMap of ``key`` ("inputs.NAME", "lockstep.tick") in the map's schema, or None."""
    side, _, name = key.partition(".")
    if side in ("inputs", "outputs"):
        return getattr(spec, side).get(name)
    return getattr(spec.lockstep, name, None) if side == "lockstep" and spec.lockstep is not None else None


def is_event(iface, m) -> bool:
    """A message sent on events (no cycle time; the map's ``event: true`` or the DBC's GenMsgSendType Event)."""
    entry = _map_entry(iface.spec, m.key)
    return m.cycle_s is None and (m.spec.send_type == "Event" or bool(getattr(entry, "event", False)))


def _checked(r: _Rules, secoc: bool) -> tuple[str, ...]:
    p = r.protection
    what = [f"{p.kind} checksum" if p.checksum is not None else f"{p.kind} CRC"] if p.has_crc else []
    what += ["SecOC MAC"] if secoc else []
    what += [f"counter mod {p.counter_modulo}"] if r.counter is not None else []
    what += ["length"] + (["ranges"] if r.ranges else []) + (["no value"] if r.invalid or r.validity else [])
    return tuple(what)


# ---------------------------------------------------------------------------- one pass over the log
@dataclass
class _Tally:
    """What one message's frames gave so far (the accumulator of ``check_log``)."""
    rules: _Rules
    mac: object = None                      # SecOC: data -> "ok" / "bad_mac" / "stale"
    frames: int = 0
    ok: int = 0
    failed: dict = field(default_factory=dict)
    first: FirstFailure | None = None
    times: list = field(default_factory=list)
    last_counter: int | None = None

    def add(self, index: int, msg: can.Message) -> None:
        self.frames += 1
        self.times.append(float(msg.timestamp))
        findings, self.last_counter = frame_findings(self.rules, msg, self.last_counter, self.mac)
        if not findings:
            self.ok += 1
            return
        for check in dict.fromkeys(f.check for f in findings):
            self.failed[check] = self.failed.get(check, 0) + 1
        if self.first is None:
            self.first = FirstFailure(index, float(msg.timestamp), tuple(findings))


def _secoc_mac(m, key: bytes | None):
    """data -> SecOC check result for a SecOC message with a key, else None."""
    if m.protection.kind != "secoc" or key is None:
        return None
    attach_properties(m.spec.message, m.protection.data_id, m.protection.secoc_layout)
    return SecOCReceiver(m.spec.message, key).check


def _result(iface, m, t: _Tally, secoc_key: bytes | None) -> MessageResult:
    secoc = m.protection.kind == "secoc"
    notes = ("MAC not checked: no key",) if secoc and secoc_key is None else ()
    return MessageResult(m.name, m.frame_id, m.role, t.frames, t.ok, dict(t.failed), t.first,
                         cycle_check(t.times, m.cycle_s, is_event(iface, m)), _checked(t.rules, secoc and bool(t.mac)),
                         notes)


def check_log(iface, frames: Iterable[can.Message], secoc_key: bytes | None = None) -> LogReport:
    """Check every frame of a mapped message of ``iface`` (a resolved Interface) in ``frames`` (one pass);
    ``secoc_key``: the 128-bit SecOC key (None: MACs are not checked)."""
    tallies = {m.frame_id: _Tally(_rules(m), _secoc_mac(m, secoc_key)) for m in iface.messages.values()}
    n = other = errors = 0
    others: set[int] = set()
    t0 = t1 = None
    for n, msg in enumerate(frames, 1):
        t0 = msg.timestamp if t0 is None else t0
        t1 = msg.timestamp
        tally = tallies.get(msg.arbitration_id)
        if msg.is_error_frame:
            errors += 1
        elif tally is None:
            other += 1
            others.add(msg.arbitration_id)
        else:
            tally.add(n, msg)
    results = tuple(_result(iface, m, tallies[m.frame_id], secoc_key) for m in iface.messages.values())
    return LogReport(iface.source, iface.protocol.path, results, n, t0, t1, other, tuple(sorted(others)), errors,
                     tuple(iface.warnings))


def median_periods(frames: Iterable[can.Message]) -> dict[int, float]:
    """Frame ID -> the median period [s] of its frames (IDs with at least two frames)."""
    times: dict[int, list[float]] = {}
    for msg in frames:
        if not msg.is_error_frame:
            times.setdefault(msg.arbitration_id, []).append(float(msg.timestamp))
    return {i: statistics.median(b - a for a, b in zip(ts, ts[1:])) for i, ts in times.items() if len(ts) > 1}


# ---------------------------------------------------------------------------- the report (pure)
def _fmt_cycle(c: Cycle) -> str:
    if c.event:
        return "event"
    if c.median_s is None:
        return "1 frame: no period"
    return f"{1e3 * c.median_s:.1f} ms" + (f" (map {1e3 * c.map_s:g} ms)" if c.map_s else " (map: none)")


def _fmt_status(r: MessageResult, log_name: str) -> str:
    if r.passed:
        return "ok [" + ", ".join(r.checked) + "]" + "".join(f"; {n}" for n in r.notes)
    parts = [f"{check} x{count}" for check, count in r.failed.items()] + ([r.cycle.finding] if r.cycle.finding else [])
    text = "FAILED " + ", ".join(parts)
    if r.first is not None:
        f = r.first
        text += f"; first: {log_name} frame {f.index} at t = {f.t_s:.6f} s: " + \
            "; ".join(f"{x.check} {x.detail}" for x in f.findings)
    return text + "".join(f"; {n}" for n in r.notes)


def format_line(r: MessageResult, log_name: str = "log") -> str:
    """One message's line: role, ID, name, frames, frames ok, median period, verdict and the first failure."""
    head = f"{r.role:<6} 0x{r.frame_id:03X} {r.name:<26}"
    if not r.present:
        return f"{head} not in the log"
    return f"{head} {r.frames:>6} frames {r.ok:>6} ok  {_fmt_cycle(r.cycle):<22} {_fmt_status(r, log_name)}"


def _other_line(rep: LogReport) -> str:
    ids = ", ".join(f"0x{i:03X}" for i in rep.other_ids[:_SHOWN_IDS])
    more = f", {len(rep.other_ids) - _SHOWN_IDS} more" if len(rep.other_ids) > _SHOWN_IDS else ""
    text = f"other traffic: {rep.other_frames} frames of {len(rep.other_ids)} IDs" + (f" ({ids}{more})" if ids else "")
    return text + (f"; error frames: {rep.error_frames}" if rep.error_frames else "")


def _verdict(rep: LogReport) -> str:
    present = [m for m in rep.messages if m.present]
    absent = len(rep.messages) - len(present)
    tail = f", {absent} not in the log" if absent else ""
    if not present:
        return f"verdict: FAILED: none of the map's {len(rep.messages)} messages is in the log (a log of another bus?)"
    if rep.passed:
        return f"verdict: ok: all {len(present)} mapped messages in the log pass{tail}"
    names = ", ".join(m.name for m in rep.failed)
    return f"verdict: FAILED: {len(rep.failed)} of {len(present)} mapped messages in the log ({names}){tail}"


def format_report(rep: LogReport, log: str | Path = "log", key_source: str | None = None) -> str:
    """The report of ``hil interface check MAP --log FILE``: one line per message, other traffic, the map's
    warnings and the verdict."""
    span = f", t {rep.t_first_s:.6f} .. {rep.t_last_s:.6f} s" if rep.t_first_s is not None else ""
    rows = [f"log {log}: {rep.frames} frames{span}", f"interface {rep.source} on {rep.dbc}"]
    rows += [f"SecOC key: {key_source}"] if key_source else []
    rows += [""] + [format_line(m, Path(log).name) for m in rep.messages] + ["", _other_line(rep)]
    rows += [f"warning: {w}" for w in rep.warnings]
    return "\n".join(rows + [_verdict(rep)])


# ---------------------------------------------------------------------------- --write-cycles (pure)
def _entries(raw: dict) -> Iterator[tuple[str, dict, str]]:
    """(key, the entry's dict, DBC message) of every message of a raw map (inputs, outputs, lockstep pair)."""
    for side in ("inputs", "outputs"):
        for name, entry in (raw.get(side) or {}).items():
            yield f"{side}.{name}", entry, name
    lockstep = raw.get("lockstep")
    if isinstance(lockstep, dict):
        for role in ("tick", "ack"):
            entry = lockstep.get(role)
            if isinstance(entry, dict) and entry.get("message"):
                yield f"lockstep.{role}", entry, entry["message"]


def cycle_gaps(raw: dict, protocol) -> list[tuple[str, str]]:
    """(key, DBC message) of the cyclic messages of a raw map with no cycle time in the map or the DBC."""
    gaps = []
    for key, entry, name in _entries(raw):
        spec = protocol.by_name.get(name)
        entry = entry or {}
        if spec is None or entry.get("cycle_s") is not None or spec.cycle_time_s or entry.get("event") \
                or spec.send_type == "Event":
            continue
        gaps.append((key, name))
    return gaps


def _set_cycle(raw: dict, key: str, cycle_s: float) -> None:
    """``cycle_s`` as the first key of the entry at ``key`` ("inputs.NAME", "lockstep.tick"), in place."""
    side, _, name = key.partition(".")
    entries = raw[side]
    entries[name] = {"cycle_s": cycle_s, **{k: v for k, v in (entries[name] or {}).items() if k != "cycle_s"}}


def fill_cycles(raw: dict, protocol, periods: dict[int, float]) -> tuple[dict, list, list]:
    """(a copy of the raw map with ``cycle_s`` filled, [(key, cycle [s])] filled, [(key, message)] not measurable)
    from the log's median ``periods`` (frame ID -> [s]) rounded to 1 ms."""
    out, filled, unmeasured = copy.deepcopy(raw), [], []
    for key, name in cycle_gaps(raw, protocol):
        period = periods.get(protocol.by_name[name].frame_id)
        if period is None or not math.isfinite(period) or period <= 0:
            unmeasured.append((key, name))
            continue
        cycle = max(CYCLE_ROUND_S, round(period / CYCLE_ROUND_S) * CYCLE_ROUND_S)
        cycle = round(cycle, 6)
        _set_cycle(out, key, cycle)
        filled.append((key, cycle))
    return out, filled, unmeasured


def portable_dbc(raw: dict, map_path: Path, out_dir: Path) -> dict:
    """The raw map with ``dbc:`` entries that lie next to ``map_path`` made absolute when the copy goes to another
    folder (``opendbc:`` names and files under dbc/ are found from anywhere)."""
    names = raw.get("dbc")
    if names is None or map_path.parent.resolve() == out_dir.resolve():
        return raw

    def absolute(name: str) -> str:
        p = map_path.parent / name
        return str(p.resolve()) if not name.startswith("opendbc:") and p.exists() else name

    out = dict(raw)
    out["dbc"] = absolute(names) if isinstance(names, str) else [absolute(n) for n in names]
    return out


# ---------------------------------------------------------------------------- the edges: files and keys
def iter_log(path: str | Path) -> Iterator[can.Message]:
    """The frames of a bus log in any format python-can reads (``can.LogReader``), opened now and read as they are
    taken; errors name the file (and the frame that cannot be read)."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(2, "no such bus log", str(p))
    try:
        reader = can.LogReader(str(p))
    except ValueError as exc:
        raise ValueError(f"{p}: cannot read this bus log: {exc}") from None
    return _frames(reader, p)


def _frames(reader, p: Path) -> Iterator[can.Message]:
    n = 0
    with reader:
        try:
            for msg in reader:
                n += 1
                yield msg
        except (ValueError, IndexError, KeyError, OSError) as exc:
            raise ValueError(f"{p}: frame {n + 1}: cannot read it: {exc}") from None


def log_key(iface, log: str | Path) -> tuple[bytes | None, str | None]:
    """(SecOC key, where it came from) for a map with SecOC messages: the run folder's ``v2x_key.hex`` beside the
    log, else ``$HIL_V2X_KEY`` / ``$HIL_V2X_KEY_FILE``; (None, None) without SecOC messages or a key."""
    if not any(m.protection.kind == "secoc" for m in iface.messages.values()):
        return None, None
    key = run_key_beside(log)
    if key is not None:
        return key, f"{Path(log).parent / RUN_KEY_FILE} (beside the log)"
    key = key_from_environment()
    if key is not None:
        return key, f"${KEY_ENV} / ${KEY_FILE_ENV}"
    return None, "none (set $HIL_V2X_KEY or $HIL_V2X_KEY_FILE, or keep v2x_key.hex beside the log): MACs not checked"


def map_protocol(raw: dict, map_path: Path, dbc: str | Path | None):
    """The Protocol of a raw map's DBC files (``--dbc`` replaces the first), as ``load_interface`` finds them."""
    paths = dbc_paths(dbc, raw.get("dbc"), map_path, str(map_path))
    if raw.get("lockstep") is None:
        paths.append(dbc_dir() / LOCKSTEP_DBC)
    try:
        return Protocol.load_many(paths)
    except ValueError as exc:
        raise ConfigError(str(map_path), "dbc", str(exc)) from None


def write_cycles(map_path: Path, dbc: str | Path | None, log: str | Path, out: Path) -> list[str]:
    """Write ``out``: the map at ``map_path`` (yaml.safe_dump of its YAML: comments are lost) with ``cycle_s`` from
    the log for every cyclic message that has none in the DBC or the map; returns what it wrote, one line each."""
    raw = load_yaml(map_path)
    new, filled, unmeasured = fill_cycles(raw, map_protocol(raw, map_path, dbc), median_periods(iter_log(log)))
    if unmeasured:
        key, name = unmeasured[0]
        raise ConfigError(str(map_path), f"{key}.cycle_s", f"no cycle time in the DBC or the map, and {log} has fewer "
                          f"than two frames of {name} to measure one; give cycle_s (or event: true)")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(yaml.safe_dump(portable_dbc(new, map_path, out.parent), sort_keys=False))
    lines = [f"{out}: {key}.cycle_s = {cycle:g} (median period of {log}, rounded to 1 ms)" for key, cycle in filled]
    return lines or [f"{out}: a copy of {map_path}; every cyclic message already has a cycle time"]


__all__ = ["CYCLE_TOLERANCE", "Cycle", "Finding", "FirstFailure", "LogReport", "MessageResult", "check_log",
           "checksum_finding", "counter_finding", "cycle_check", "cycle_gaps", "fill_cycles", "format_line",
           "format_report", "frame_findings", "is_event", "iter_log", "length_finding", "log_key", "map_protocol",
           "median_periods", "portable_dbc", "secoc_finding", "value_findings", "write_cycles"]
