"""The memory image an XCP master sees: calibration values, measurement values and the slave's ID.

Addresses are fixed by the order of the entries, so the A2L written for a controller matches the
image the runtime builds for it. Calibration values are float64 (exactly what the config holds);
measurements are float32 (what DAQ carries, 4 bytes each). A write is atomic: it must start at a
value and cover whole values, each inside its range; then all its values go into the page and are
*staged* together, else nothing changes. The node applies the staged values at its next tick
boundary (``take_staged``) and writes what it applied back (``sync``), so the page always holds the
values the controller runs with from that boundary on. All methods are thread-safe: the XCP server
thread reads and writes while the control thread measures and applies.
"""
from __future__ import annotations

import math
import struct
import threading
from dataclasses import dataclass

from ..config.tunable import Tunable, tunable_fields

CAL_BASE = 0x0001_0000     # calibration segment (float64 little endian, 8 bytes per value)
MEAS_BASE = 0x0002_0000    # measurement segment (float32 little endian, 4 bytes per value)
ID_BASE = 0x0003_0000      # GET_ID's ASCII identification, then the event channel names (uploads)
EVENTS = ("control tick",)  # DAQ event channel 0: after the control task of every tick

# measurement name -> (unit, meaning); the node fills these every tick (NaN where not known)
MEASUREMENTS: dict[str, tuple[str, str]] = {
    "tick_index": ("-", "control tick number"),
    "est_speed_mps": ("m/s", "estimated longitudinal speed V"),
    "est_distance_m": ("m", "estimated distance along the path S"),
    **{f"est_wheel_speed_{w}_rad_s": ("rad/s", f"wheel speed {w}") for w in ("FL", "FR", "RL", "RR")},
    **{f"est_slip_{w}": ("-", f"slip ratio {w}") for w in ("FL", "FR", "RL", "RR")},
    "est_yaw_rate_rad_s": ("rad/s", "yaw rate"),
    "est_sideslip_rad": ("rad", "sideslip angle beta"),
    "est_ax_mps2": ("m/s^2", "longitudinal acceleration"),
    "est_ay_mps2": ("m/s^2", "lateral acceleration"),
    "est_motor_torque_Nm": ("Nm", "motor torque, actual"),
    "est_brake_pressure_bar": ("bar", "brake pressure, actual"),
    "driver_motor_torque_Nm": ("Nm", "driver torque demand"),
    "ctrl_motor_torque_Nm": ("Nm", "controller's torque request (before the safety gate)"),
    "ctrl_brake_pressure_bar": ("bar", "controller's brake request (before the safety gate)"),
    "req_motor_torque_Nm": ("Nm", "torque request sent (after the safety gate)"),
    "req_brake_pressure_bar": ("bar", "brake request sent (after the safety gate)"),
    "solver_status": ("-", "controller solver status code"),
    "solve_time_us": ("us", "controller step wall time"),
    "mode": ("-", "safety gate mode code"),
}


class CalibrationError(ValueError):
    """A calibration value cannot be taken: names the value and why."""


class NotWritable(CalibrationError):
    """A write outside the calibration segment (measurements, identification, no memory)."""


class NotWholeValues(CalibrationError):
    """A write that does not start at a calibration value or does not cover whole values."""


class OutOfLimits(CalibrationError):
    """A complete value outside its range (or not finite)."""


@dataclass(frozen=True)
class CalEntry:
    """One tunable value: ``name`` in the image and the A2L, ``group`` (config object) and ``field``."""
    name: str
    group: str
    field: str
    tunable: Tunable
    address: int
    size: int = 8


@dataclass(frozen=True)
class MeasEntry:
    """One measurement: ``name``, its ``unit`` and meaning, float32 at ``address``."""
    name: str
    unit: str
    doc: str
    address: int
    size: int = 4


def calibration_entries(groups: dict[str, object]) -> list[CalEntry]:
    """``groups``: group name -> config dataclass (or instance); its tunable fields become entries,
    named ``field`` for the group "controller" and ``group_field`` otherwise."""
    out, addr = [], CAL_BASE
    for group, cfg in groups.items():
        for field, t in tunable_fields(cfg).items():
            out.append(CalEntry(field if group == "controller" else f"{group}_{field}", group, field, t, addr))
            addr += 8
    return out


def measurement_entries() -> list[MeasEntry]:
    return [MeasEntry(n, u, d, MEAS_BASE + 4 * i) for i, (n, (u, d)) in enumerate(MEASUREMENTS.items())]


class MemoryImage:
    """``groups``: group name -> config instance (the values the image starts from)."""

    def __init__(self, groups: dict[str, object], ident: str = "hil_runtime"):
        self.cal = calibration_entries(groups)
        self.meas = measurement_entries()
        self.ident = ident.encode("ascii")
        self._id_seg = self.ident + "".join(EVENTS).encode("ascii")
        self.by_name = {e.name: e for e in [*self.cal, *self.meas]}
        self.lock = threading.Lock()
        self._page = bytearray(8 * len(self.cal))          # the working page (what uploads read)
        for e in self.cal:
            struct.pack_into("<d", self._page, e.address - CAL_BASE, float(getattr(groups[e.group], e.field)))
        self._meas = bytearray(4 * len(self.meas))
        self._meas_fmt = struct.Struct(f"<{len(self.meas)}f")
        self._staged: dict[str, float] = {}

    # -- memory access (XCP) ---------------------------------------------------------------
    def _segments(self):
        return {CAL_BASE: self._page, MEAS_BASE: self._meas, ID_BASE: self._id_seg}

    def locate(self, address: int, n: int) -> tuple[int, int] | None:
        """(segment base, offset) of ``n`` bytes at ``address``, or None outside every segment."""
        for base, buf in self._segments().items():
            if base <= address and address + n <= base + len(buf):
                return base, address - base
        return None

    def snapshot(self) -> dict[int, bytes]:
        """Every segment's bytes at one instant (segment base -> bytes): what one DAQ event samples."""
        with self.lock:
            return {CAL_BASE: bytes(self._page), MEAS_BASE: bytes(self._meas), ID_BASE: self._id_seg}

    def read(self, address: int, n: int) -> bytes:
        with self.lock:
            where = self.locate(address, n)
            if where is None:
                raise CalibrationError(f"0x{address:08X}+{n}: outside the image")
            base, off = where
            return bytes(self._segments()[base][off:off + n])

    def write(self, address: int, data: bytes) -> list[str]:
        """Write whole calibration values at once; returns their names, now staged. Raises (nothing
        changed) NotWritable outside the calibration segment, NotWholeValues for a partial or
        misaligned write, OutOfLimits when any value is outside its range."""
        n = len(data)
        if not (CAL_BASE <= address and address + n <= CAL_BASE + 8 * len(self.cal)) or n == 0:
            raise NotWritable(f"0x{address:08X}+{n}: not in the calibration segment")
        off = address - CAL_BASE
        if off % 8 or n % 8:
            first = self.cal[off // 8]
            raise NotWholeValues(f"0x{address:08X}+{n}: not whole calibration values (8 bytes each; "
                                 f"{first.name} is at 0x{first.address:08X})")
        entries = self.cal[off // 8:(off + n) // 8]
        values = struct.unpack(f"<{len(entries)}d", data)
        for e, v in zip(entries, values):
            problem = _out_of_range(e, v)
            if problem:
                raise OutOfLimits(problem)
        with self.lock:
            self._page[off:off + n] = data
            for e, v in zip(entries, values):
                self._staged[e.name] = v
        return [e.name for e in entries]

    def sync(self, values: dict[str, float]) -> None:
        """The values the node applied (name -> value) into the page, except those staged again since."""
        with self.lock:
            for e in self.cal:
                if e.name in values and e.name not in self._staged:
                    struct.pack_into("<d", self._page, e.address - CAL_BASE, float(values[e.name]))

    # -- by name (cal files, tests, the node) ---------------------------------------------
    def stage(self, name: str, value: float) -> None:
        """Stage ``value`` for the calibration value ``name`` (range-checked), as a write would."""
        e = self.by_name.get(name)
        if not isinstance(e, CalEntry):
            known = ", ".join(c.name for c in self.cal)
            raise CalibrationError(f"{name}: not a calibration value of this controller (known: {known})")
        self.write(e.address, struct.pack("<d", float(value)))

    def value(self, name: str) -> float:
        e = self.by_name[name]
        raw = self.read(e.address, e.size)
        return struct.unpack("<d" if isinstance(e, CalEntry) else "<f", raw)[0]

    def event_name_address(self, event: int) -> int:
        return ID_BASE + len(self.ident) + sum(len(e) for e in EVENTS[:event])

    def take_staged(self) -> dict[str, float]:
        """The values staged since the last call (name -> value), cleared."""
        with self.lock:
            staged, self._staged = self._staged, {}
            return staged

    def measure(self, values: list[float]) -> None:
        """This tick's measurements, in ``MEASUREMENTS`` order."""
        with self.lock:
            self._meas_fmt.pack_into(self._meas, 0, *values)


def _out_of_range(e: CalEntry, value: float) -> str | None:
    t = e.tunable
    if not math.isfinite(value) or not t.minimum <= value <= t.maximum:
        return f"{e.name} = {value:g} {t.unit}: outside [{t.minimum:g}, {t.maximum:g}] {t.unit}"
    return None


__all__ = ["MemoryImage", "CalEntry", "MeasEntry", "CalibrationError", "NotWritable", "NotWholeValues", "OutOfLimits",
           "MEASUREMENTS", "CAL_BASE", "MEAS_BASE",
           "ID_BASE", "EVENTS", "calibration_entries", "measurement_entries"]
