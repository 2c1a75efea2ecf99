"""Receive monitor: the one place that owns counters, checksums, lengths, ranges and staleness.

Which messages it watches, their protection (``protection.Protection``: counter and CRC
signals, E2E profile) and their timeouts come from the interface map (``RxRule`` per message).
Per message with a counter, every received frame gets an AUTOSAR E2E check result:
OK, OK_SOME_LOST (counter advanced by 2..max_counter_delta), REPEATED (same counter: the frame is
discarded, not an error), WRONG_SEQUENCE (a larger jump), ERROR (CRC, length, a value out of
the DBC range / non-finite, a value that means "no value" (VAL_ SNA ...), a validity flag not set).
The results feed an E2E state machine with a window (AUTOSAR E2E_SM: NODATA -> INIT -> VALID <->
INVALID; thresholds in ``E2EWindow``), so one lost, duplicated or corrupted frame is tolerated and
a burst is not. A message without a good frame for its timeout goes to NODATA. A message is ``valid`` in state
VALID; it is ``held`` (its values are older than 1.5 cycles) when frames are briefly missing.
Unknown IDs and error frames are counted, never a fault. The first frame after NODATA or after
an ERROR frame resynchronises the counter (the errored frames consumed counter values).
Times are the caller's clock (simulated time in lockstep, monotonic seconds in real time), never
the frames' own timestamps, so lockstep runs stay deterministic.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import can

from .e2e import COUNTER_MODULO
from .protection import NONE, Protection
from .protocol import MessageSpec, Protocol
from .secoc import SecOCReceiver, attach_properties

# E2E check results of one frame (AUTOSAR E2E_P02CheckStatusType, without INITIAL)
E2E_OK, E2E_OK_SOME_LOST, E2E_REPEATED, E2E_WRONG_SEQUENCE, E2E_ERROR = range(5)

# E2E state machine states (AUTOSAR E2E_SMStateType)
SM_NODATA, SM_INIT, SM_VALID, SM_INVALID = range(4)
SM_NAMES = ("NODATA", "INIT", "VALID", "INVALID")

# window entries: OK frames, errors, and frames that count as neither (WRONG_SEQUENCE, as in AUTOSAR)
_W_OK, _W_ERROR, _W_NEITHER = 1, 2, 0


@dataclass(frozen=True)
class E2EWindow:
    """E2E state-machine thresholds of one message (AUTOSAR E2E_SMConfigType), counts of frames."""
    window_size: int = 4          # last frames considered
    min_ok_init: int = 2          # INIT -> VALID: at least this many OK frames in the window ...
    max_error_init: int = 0       # ... and at most this many errors
    min_ok_valid: int = 1         # VALID stays VALID with at least this many OK frames ...
    max_error_valid: int = 1      # ... and at most this many errors (one bad frame is tolerated)
    min_ok_invalid: int = 2       # INVALID -> VALID: at least this many OK frames ...
    max_error_invalid: int = 1    # ... and at most this many errors
    max_counter_delta: int = 2    # counter step accepted as OK_SOME_LOST (2: one lost frame)

    def validate(self):
        if not 1 <= self.window_size <= 64:
            return ("window_size", f"expected 1 to 64 frames, got {self.window_size}")
        for key in ("min_ok_init", "min_ok_valid", "min_ok_invalid", "max_error_init", "max_error_valid",
                    "max_error_invalid"):
            if not 0 <= getattr(self, key) <= self.window_size:
                return (key, f"expected 0 to window_size ({self.window_size}), got {getattr(self, key)}")
        if not 1 <= self.max_counter_delta < COUNTER_MODULO:
            return ("max_counter_delta", f"expected 1 to {COUNTER_MODULO - 1}, got {self.max_counter_delta}")


@dataclass(frozen=True)
class RxRule:
    """How one received message is checked: protection, cycle [s] (None: event) and timeout [s]."""
    protection: Protection = NONE
    cycle_s: float | None = None
    timeout_s: float | None = None       # None: never times out (event frames)
    invalid: tuple = ()                  # (signal, frozenset of values meaning "no value", e.g. VAL_ SNA) per signal
    validity: tuple = ()                 # (flag signal, frozenset of its values meaning valid) per flag


@dataclass
class MessageHealth:
    name: str
    timeout_s: float | None          # None: event frame, never times out
    cycle_s: float | None
    good: int = 0                    # OK and OK_SOME_LOST frames (WRONG_SEQUENCE data is taken too)
    repeated: int = 0                # discarded repeats (frozen counter, duplicates)
    lost: int = 0                    # frames missing by the counter
    counter_errors: int = 0          # WRONG_SEQUENCE
    crc_errors: int = 0
    wrong_length: int = 0
    decode_errors: int = 0           # out of the DBC range or non-finite
    auth_errors: int = 0             # SecOC: MAC does not verify (forged, corrupted, another key, no key here)
    stale_frames: int = 0            # SecOC: a valid MAC for an old freshness value (a replay)
    no_value: int = 0                # a signal at a value that means "no value" (SNA, INVALID, ...), or its
    #                                  validity flag not set
    timeouts: int = 0                # transitions to NODATA by timeout
    invalid_transitions: int = 0     # VALID -> not VALID
    last_valid_s: float | None = None
    last_counter: int | None = None
    resync: bool = True              # the next frame resynchronises the counter
    state: int = SM_NODATA
    last_status: int | None = None
    errors_in_window: int = 0
    window: list = field(default_factory=list)
    values: dict = field(default_factory=dict)

    @property
    def valid(self) -> bool:
        return self.state == SM_VALID

    @property
    def rejected(self) -> int:
        return self.counter_errors + self.crc_errors + self.wrong_length + self.decode_errors + self.auth_errors \
            + self.stale_frames + self.no_value

    def age_s(self, now_s: float) -> float:
        return float("inf") if self.last_valid_s is None else now_s - self.last_valid_s

    def held(self, now_s: float) -> bool:
        """Values older than 1.5 cycles (frames briefly missing): usable, but not fresh."""
        return self.cycle_s is not None and self.age_s(now_s) > 1.5 * self.cycle_s + 1e-9


@dataclass(frozen=True)
class RxFrame:
    name: str
    values: dict
    t_s: float


def _secoc_check(spec: MessageSpec, prot, key: bytes | None, h: MessageHealth):
    """data -> bool for a SecOC message: MAC and freshness verified (``secoc.SecOCReceiver``); a
    refused frame counts in ``h.auth_errors`` or ``h.stale_frames``. Without a key nothing verifies."""
    if key is None:
        def check(_data) -> bool:
            h.auth_errors += 1
            check.last = "secoc_no_key"
            return False
    else:
        attach_properties(spec.message, prot.data_id, prot.secoc_layout)
        receiver = SecOCReceiver(spec.message, key)

        def check(data) -> bool:
            result = receiver.check(data)
            if result == "ok":
                return True
            if result == "stale":
                h.stale_frames += 1
            else:
                h.auth_errors += 1
            check.last = "secoc_" + result
            return False
        check.receiver = receiver
    check.secoc = True
    check.last = ""
    return check


class ReceiveMonitor:
    """Checks and decodes received frames; tracks per-message health with an E2E state machine.

    ``rules``: message name -> RxRule for every message this node listens to (the interface map's
    receive side); frames of other known messages are ignored (not errors). ``timeout_factor``
    overrides every timeout as that multiple of the cycle. ``window``: default thresholds;
    ``windows``: per-message overrides (name -> E2EWindow).
    """

    def __init__(self, protocol: Protocol, rules: dict[str, RxRule], timeout_factor: float | None = None,
                 window: E2EWindow | None = None, windows: dict[str, E2EWindow] | None = None,
                 secoc_key: bytes | None = None):
        self.protocol = protocol
        names = list(rules)
        self.window = window or E2EWindow()
        self.windows = {n: (windows or {}).get(n, self.window) for n in names}
        unknown = set(windows or {}) - set(names)
        if unknown:
            raise KeyError(f"E2E window for {sorted(unknown)[0]!r}: not a received message "
                           f"({', '.join(names)})")
        self.specs: dict[int, MessageSpec] = {}
        self.health: dict[str, MessageHealth] = {}
        self._entries = {}
        for name, rule in rules.items():
            spec = protocol[name]
            timeout = rule.timeout_s
            if timeout_factor is not None and rule.cycle_s and timeout is not None:
                timeout = timeout_factor * rule.cycle_s
            h = MessageHealth(name, timeout, rule.cycle_s)
            self.specs[spec.frame_id] = spec
            self.health[name] = h
            prot = rule.protection
            own = set(prot.own_signals)
            ranges = tuple((s.name, s.minimum - 1e-9, s.maximum + 1e-9) for s in spec.signals
                           if s.minimum is not None and s.name not in own)
            counter = prot.counter_reader()
            check = prot.crc_checker() if prot.kind != "secoc" else _secoc_check(spec, prot, secoc_key, h)
            # "no value" checks: (signal, values that mean none, True if the set lists the valid ones instead)
            conventions = tuple((sig, vals, False) for sig, vals in rule.invalid) + \
                tuple((sig, vals, True) for sig, vals in rule.validity)
            # hot-path lookup: frame ID -> (spec, health, crc / MAC check, counter read, modulo, ranges, decode, window,
            # conventions)
            self._entries[spec.frame_id] = (spec, h, check, counter, prot.counter_modulo, ranges,
                                            spec.message.decode_simple, self.windows[name], conventions)
        self.unknown_ids = 0
        self.error_frames = 0
        self.ignored = 0
        self.last_reject: tuple[str, str] | None = None  # (message or id, reason)

    # -- per frame -----------------------------------------------------------------------
    def process(self, msg: can.Message, now_s: float) -> RxFrame | None:
        """Check one frame; return the decoded frame if its data is taken, else None (and count why)."""
        entry = self._entries.get(msg.arbitration_id)
        if entry is None or msg.is_error_frame:
            return self._not_expected(msg)
        spec, h, crc_ok, read_counter, modulo, ranges, decode, w, conventions = entry
        data = msg.data
        if len(data) != spec.length or msg.is_remote_frame:
            h.wrong_length += 1
            return self._error(h, w, "wrong_length")
        status = E2E_OK
        if crc_ok is not None and not crc_ok(data):
            if getattr(crc_ok, "secoc", False):      # the SecOC check counted why (bad MAC or stale)
                return self._error(h, w, crc_ok.last)
            h.crc_errors += 1
            return self._error(h, w, "crc_error")
        if read_counter is not None:
            counter = read_counter(data)
            last, h.last_counter = h.last_counter, counter
            if last is not None:
                delta = (counter - last) % modulo
                if delta == 0:
                    h.repeated += 1
                    h.last_status = E2E_REPEATED
                    return None                      # a repeat: discarded, not an error
                if h.resync:
                    status = E2E_OK if delta == 1 else E2E_OK_SOME_LOST
                elif delta == 1:
                    status = E2E_OK
                elif delta <= w.max_counter_delta:
                    status = E2E_OK_SOME_LOST
                else:
                    status = E2E_WRONG_SEQUENCE
                    h.counter_errors += 1
                if delta > 1 and not h.resync:
                    h.lost += delta - 1
            h.resync = False
        try:
            values = decode(data, decode_choices=False)
        except Exception:  # noqa: BLE001 - cantools raises several types for undecodable data
            h.decode_errors += 1
            return self._error(h, w, "decode_error", keep_counter=True)
        for name, vals, listed_valid in conventions:     # before the ranges: an SNA value may lie outside them
            if (values[name] in vals) != listed_valid:
                h.no_value += 1
                return self._error(h, w, "invalid_flag" if listed_valid else "no_value", keep_counter=True)
        for name, lo, hi in ranges:
            if not (lo <= values[name] <= hi):  # also false for NaN
                h.decode_errors += 1
                return self._error(h, w, "decode_error", keep_counter=True)
        if status != E2E_WRONG_SEQUENCE:
            h.good += 1
        h.last_valid_s = now_s
        h.values = values
        h.last_status = status
        self._enter(h, w, _W_NEITHER if status == E2E_WRONG_SEQUENCE else _W_OK)
        return RxFrame(spec.name, values, now_s)

    def _not_expected(self, msg: can.Message) -> None:
        if msg.is_error_frame:
            self.error_frames += 1
        elif msg.arbitration_id in self.protocol.by_id:
            self.ignored += 1
        else:
            self.unknown_ids += 1
        return None

    def _error(self, h: MessageHealth, w: E2EWindow, reason: str, keep_counter: bool = False) -> None:
        # a frame whose CRC or length is wrong carries no trustworthy counter: resynchronise on the next
        if not keep_counter:
            h.resync = True
        h.last_status = E2E_ERROR
        self.last_reject = (h.name, reason)
        self._enter(h, w, _W_ERROR)
        return None

    def _enter(self, h: MessageHealth, w: E2EWindow, entry: int) -> None:
        """One frame's result into the window, then the state machine (AUTOSAR E2E_SMCheck)."""
        win = h.window
        win.append(entry)
        if len(win) > w.window_size:
            del win[0]
        errors = win.count(_W_ERROR)
        oks = win.count(_W_OK)
        h.errors_in_window = errors
        state = h.state
        if state == SM_NODATA:
            state = SM_INIT if entry != _W_ERROR else SM_NODATA
            if state == SM_INIT and oks >= w.min_ok_init and errors <= w.max_error_init:
                state = SM_VALID
        elif state == SM_INIT:
            if errors > w.max_error_init:
                state = SM_INVALID
            elif oks >= w.min_ok_init:
                state = SM_VALID
        elif state == SM_VALID:
            if not (errors <= w.max_error_valid and oks >= w.min_ok_valid):
                state = SM_INVALID
        elif errors <= w.max_error_invalid and oks >= w.min_ok_invalid:
            state = SM_VALID
        self._set_state(h, state)

    def _set_state(self, h: MessageHealth, state: int) -> None:
        if h.state == SM_VALID and state != SM_VALID:
            h.invalid_transitions += 1
        h.state = state

    # -- per tick ------------------------------------------------------------------------
    def update(self, now_s: float) -> bool:
        """Apply timeouts at time ``now_s`` (no good frame for timeout_s: NODATA); returns ``all_valid``."""
        for h in self.health.values():
            if h.timeout_s is None or h.state == SM_NODATA:
                continue
            if h.last_valid_s is None or now_s - h.last_valid_s > h.timeout_s + 1e-9:
                if h.last_valid_s is not None:
                    h.timeouts += 1
                self._set_state(h, SM_NODATA)
                h.window.clear()
                h.errors_in_window = 0
                h.resync = True
        return self.all_valid

    def valid(self, name: str) -> bool:
        return self.health[name].valid

    @property
    def all_valid(self) -> bool:
        return all(h.valid for h in self.health.values() if h.timeout_s is not None)

    def totals(self) -> dict[str, int]:
        hs = self.health.values()
        return {
            "good": sum(h.good for h in hs),
            "repeated": sum(h.repeated for h in hs),
            "lost": sum(h.lost for h in hs),
            "counter_errors": sum(h.counter_errors for h in hs),
            "crc_errors": sum(h.crc_errors for h in hs),
            "wrong_length": sum(h.wrong_length for h in hs),
            "decode_errors": sum(h.decode_errors for h in hs),
            "secoc_auth_errors": sum(h.auth_errors for h in hs),
            "secoc_stale": sum(h.stale_frames for h in hs),
            "no_value": sum(h.no_value for h in hs),
            "timeouts": sum(h.timeouts for h in hs),
            "unknown_ids": self.unknown_ids,
            "error_frames": self.error_frames,
        }

    @property
    def rejected(self) -> int:
        """Frames of monitored messages whose check failed (unknown IDs are not rejections)."""
        return sum(h.rejected for h in self.health.values())

    def format(self) -> str:
        """A short per-message table: good, rejected by reason, repeats, times invalid, state."""
        rows = [f"{'message':<24}{'good':>8}{'rep':>6}{'lost':>6}{'seq':>6}{'crc':>6}{'len':>6}{'dec':>6}"
                f"{'tmo':>6}{'invalid':>8}  state"]
        for h in self.health.values():
            rows.append(f"{h.name:<24}{h.good:>8}{h.repeated:>6}{h.lost:>6}{h.counter_errors:>6}{h.crc_errors:>6}"
                        f"{h.wrong_length:>6}{h.decode_errors:>6}{h.timeouts:>6}{h.invalid_transitions:>8}  "
                        f"{SM_NAMES[h.state]}")
        rows.append(f"unknown IDs {self.unknown_ids}, error frames {self.error_frames}")
        return "\n".join(rows)

