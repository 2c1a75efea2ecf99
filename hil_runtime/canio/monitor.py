"""Receive monitor: the one place that owns counters, checksums, lengths and staleness.

In the spirit of opendbc's ``CANParser``/``can_valid``: every expected message has a timeout
(``TimeoutFactor`` x its DBC cycle time, configurable), a last-valid timestamp, counts of good
frames, counter errors, CRC errors, wrong lengths, decode (range / non-finite) errors; unknown
IDs and bus error frames are counted, never fatal. A message is ``valid`` when a good frame
arrived within its timeout and the last ``recovery_frames`` frames were good; ``all_valid``
is the overall flag. The alive counter must advance by 1 to ``max_counter_delta`` (default 2,
one lost frame tolerated as in AUTOSAR E2E P2); a repeat or a larger jump is a counter error.
The first frame after start or after a timeout resynchronises the counter. Times are the
caller's clock (simulated time in lockstep, monotonic seconds in real time), never the frames' own timestamps, so lockstep runs stay deterministic.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import can

from .e2e import COUNTER_MODULO, Profile2Crc
from .protocol import MessageSpec, Protocol

REJECT_UNKNOWN = "unknown_id"
REJECT_LENGTH = "wrong_length"
REJECT_CRC = "crc_error"
REJECT_COUNTER = "counter_error"
REJECT_DECODE = "decode_error"


@dataclass
class MessageHealth:
    name: str
    timeout_s: float | None          # None: event frame, never times out
    good: int = 0
    counter_errors: int = 0
    crc_errors: int = 0
    wrong_length: int = 0
    decode_errors: int = 0
    timeouts: int = 0                # transitions valid -> invalid by timeout
    invalid_transitions: int = 0     # all transitions valid -> invalid
    last_valid_s: float | None = None
    last_counter: int | None = None
    good_streak: int = 0
    valid: bool = False
    values: dict = field(default_factory=dict)

    @property
    def rejected(self) -> int:
        return self.counter_errors + self.crc_errors + self.wrong_length + self.decode_errors


@dataclass(frozen=True)
class RxFrame:
    name: str
    values: dict
    t_s: float


class ReceiveMonitor:
    """Checks and decodes received frames; tracks per-message health.

    ``expected``: names of the messages this node listens to (default: every message whose
    receivers include ``node``). Frames of other known messages are ignored (not errors).
    """

    def __init__(self, protocol: Protocol, node: str = "HIL_RUNTIME", expected: list[str] | None = None,
                 timeout_factor: float | None = None, recovery_frames: int = 2,
                 check_counter: bool = True, max_counter_delta: int = 2):
        self.protocol = protocol
        names = expected if expected is not None else [m.name for m in protocol.messages if node in m.receivers]
        self.specs: dict[int, MessageSpec] = {}
        self.health: dict[str, MessageHealth] = {}
        self._crc: dict[str, Profile2Crc] = {}
        self._ranges: dict[str, tuple] = {}
        for name in names:
            spec = protocol[name]
            factor = timeout_factor if timeout_factor is not None else spec.timeout_factor
            timeout = factor * spec.cycle_time_s if spec.cycle_time_s and spec.send_type == "Cyclic" else None
            self.specs[spec.frame_id] = spec
            self.health[name] = MessageHealth(name, timeout)
            if spec.protected:
                self._crc[name] = Profile2Crc(spec.e2e_data_id)
            self._ranges[name] = tuple((s.name, s.minimum - 1e-9, s.maximum + 1e-9) for s in spec.payload_signals
                                       if s.minimum is not None)
        # hot-path lookup: frame ID -> (spec, health, crc, ranges, decode)
        self._entries = {fid: (spec, self.health[spec.name], self._crc.get(spec.name),
                               self._ranges[spec.name], spec.message.decode_simple)
                         for fid, spec in self.specs.items()}
        self.recovery_frames = max(1, int(recovery_frames))
        self.check_counter = check_counter
        self.max_counter_delta = max(1, min(int(max_counter_delta), COUNTER_MODULO - 1))
        self.unknown_ids = 0
        self.error_frames = 0
        self.ignored = 0
        self.last_reject: tuple[str, str] | None = None  # (message or id, reason)

    # -- per frame -----------------------------------------------------------------------
    def process(self, msg: can.Message, now_s: float) -> RxFrame | None:
        """Check one frame; return the decoded frame if it is good, else None (and count why)."""
        entry = self._entries.get(msg.arbitration_id)
        if entry is None or msg.is_error_frame:
            return self._not_expected(msg)
        spec, h, crc, ranges, decode = entry
        data = msg.data
        if len(data) != spec.length or msg.is_remote_frame:
            h.wrong_length += 1
            return self._reject(h, REJECT_LENGTH)
        if crc is not None:
            if crc(data) != data[0]:
                h.crc_errors += 1
                return self._reject(h, REJECT_CRC)
            counter = data[1] & 0x0F
            last, h.last_counter = h.last_counter, counter
            # AUTOSAR P2 style: +1 is nominal, up to max_counter_delta tolerates lost frames,
            # 0 (a repeated / frozen frame) or a larger jump is an error
            if last is not None and self.check_counter and \
                    not 0 < (counter - last) % COUNTER_MODULO <= self.max_counter_delta:
                h.counter_errors += 1
                return self._reject(h, REJECT_COUNTER)
        try:
            values = decode(data, decode_choices=False)
        except Exception:
            h.decode_errors += 1
            return self._reject(h, REJECT_DECODE)
        for name, lo, hi in ranges:
            if not (lo <= values[name] <= hi):  # also false for NaN
                h.decode_errors += 1
                return self._reject(h, REJECT_DECODE)
        h.good += 1
        h.good_streak += 1
        h.last_valid_s = now_s
        h.values = values
        if not h.valid and h.good_streak >= self.recovery_frames:
            h.valid = True
        return RxFrame(spec.name, values, now_s)

    def _not_expected(self, msg: can.Message) -> None:
        if msg.is_error_frame:
            self.error_frames += 1
        elif msg.arbitration_id in self.protocol.by_id:
            self.ignored += 1
        else:
            self.unknown_ids += 1
            self.last_reject = (f"0x{msg.arbitration_id:X}", REJECT_UNKNOWN)
        return None

    def _reject(self, h: MessageHealth, reason: str) -> None:
        h.good_streak = 0
        if h.valid:
            h.valid = False
            h.invalid_transitions += 1
        self.last_reject = (h.name, reason)
        return None

    # -- per tick ------------------------------------------------------------------------
    def update(self, now_s: float) -> bool:
        """Apply timeouts at time ``now_s``; returns ``all_valid``."""
        for h in self.health.values():
            if h.valid and h.timeout_s is not None and now_s - h.last_valid_s > h.timeout_s + 1e-9:
                h.valid = False
                h.good_streak = 0
                h.last_counter = None  # resynchronise the counter after an outage
                h.timeouts += 1
                h.invalid_transitions += 1
        return self.all_valid

    def valid(self, name: str) -> bool:
        return self.health[name].valid

    @property
    def all_valid(self) -> bool:
        return all(h.valid for h in self.health.values() if h.timeout_s is not None)

    def invalid_names(self) -> list[str]:
        return [h.name for h in self.health.values() if h.timeout_s is not None and not h.valid]

    def totals(self) -> dict[str, int]:
        hs = self.health.values()
        return {
            "good": sum(h.good for h in hs),
            "counter_errors": sum(h.counter_errors for h in hs),
            "crc_errors": sum(h.crc_errors for h in hs),
            "wrong_length": sum(h.wrong_length for h in hs),
            "decode_errors": sum(h.decode_errors for h in hs),
            "timeouts": sum(h.timeouts for h in hs),
            "unknown_ids": self.unknown_ids,
            "error_frames": self.error_frames,
        }

    @property
    def rejected(self) -> int:
        t = self.totals()
        return t["counter_errors"] + t["crc_errors"] + t["wrong_length"] + t["decode_errors"] + t["unknown_ids"]

    def format(self) -> str:
        """A short per-message table: good, rejected by reason, times invalid."""
        rows = [f"{'message':<24}{'good':>8}{'cnt':>6}{'crc':>6}{'len':>6}{'dec':>6}{'tmo':>6}{'invalid':>8}"]
        for h in self.health.values():
            rows.append(f"{h.name:<24}{h.good:>8}{h.counter_errors:>6}{h.crc_errors:>6}{h.wrong_length:>6}"
                        f"{h.decode_errors:>6}{h.timeouts:>6}{h.invalid_transitions:>8}")
        rows.append(f"unknown IDs {self.unknown_ids}, error frames {self.error_frames}")
        return "\n".join(rows)

