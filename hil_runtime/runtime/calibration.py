"""Live calibration of a running node: which config objects are tunable, and applying new values.

The groups are the controller's config (group "controller") and the safety backup's ("backup").
New values are applied only at a tick boundary, all of one tick together (``apply``): the config
object is replaced (``dataclasses.replace``) and the owner's ``retuned`` hook, if it has one,
moves derived state (e.g. the NMPC's slip-angle bounds). Calibration files are YAML
``{name: value}`` in the names of the image (``hil a2l``'s CHARACTERISTICs).
"""
from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import yaml

from ..canio.protocol import BITRATE_BPS
from ..config.loader import ConfigError
from ..config.tunable import tunable_fields
from ..control.registry import config_class
from ..safety.backup import BackupConfig
from ..xcp.image import MemoryImage


def calibration_groups(controller: str) -> dict[str, type]:
    """Group name -> config class of the tunable objects of ``controller`` (the image layout)."""
    groups: dict[str, type] = {}
    cls = config_class(controller)
    if cls is not None and tunable_fields(cls):
        groups["controller"] = cls
    if controller != "passive":
        groups["backup"] = BackupConfig
    return groups


class Calibration:
    """The node's tunable objects (group -> object with a ``cfg``) and its memory image."""

    def __init__(self, targets: dict[str, object], ident: str = "hil_runtime"):
        self.targets = {g: t for g, t in targets.items()
                        if dataclasses.is_dataclass(getattr(t, "cfg", None)) and tunable_fields(t.cfg)}
        self.image = MemoryImage({g: t.cfg for g, t in self.targets.items()}, ident=ident)

    def apply(self, staged: dict[str, float]) -> list[tuple[str, float, float]]:
        """Set the staged values (image names -> value) all together; returns (name, old, new) per change.
        A config object or ``retuned`` hook that refuses (TypeError/ValueError): none of them is set."""
        by_group: dict[str, dict] = {}
        changes = []
        for name, value in staged.items():
            e = self.image.by_name[name]
            old = getattr(self.targets[e.group].cfg, e.field)
            by_group.setdefault(e.group, {})[e.field] = value
            changes.append((name, float(old), float(value)))
        new = {g: dataclasses.replace(self.targets[g].cfg, **values) for g, values in by_group.items()}
        old = {g: self.targets[g].cfg for g in by_group}
        for g, cfg in new.items():
            self.targets[g].cfg = cfg
        try:
            for g, values in by_group.items():
                hook = getattr(self.targets[g], "retuned", None)
                if hook is not None:
                    hook(values)
        except (TypeError, ValueError):          # all or nothing: the old objects (and derived state) back
            for g, cfg in old.items():
                self.targets[g].cfg = cfg
                hook = getattr(self.targets[g], "retuned", None)
                if hook is not None:
                    hook({f: getattr(cfg, f) for f in by_group[g]})
            raise
        return changes

    def values(self) -> dict[str, float]:
        """Every calibration value as the objects hold it now."""
        return {e.name: float(getattr(self.targets[e.group].cfg, e.field)) for e in self.image.cal}

    def stage_file(self, path: str | Path) -> None:
        """Stage every value of a calibration file (applied at the next tick boundary)."""
        path = Path(path)
        try:
            data = yaml.safe_load(path.read_text()) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise ConfigError(str(path), "", f"cannot read calibration file: {exc}") from None
        if not isinstance(data, dict):
            raise ConfigError(str(path), "", "expected a mapping {name: value}")
        for name, value in data.items():
            try:
                self.image.stage(str(name), float(value))
            except (TypeError, ValueError) as exc:
                raise ConfigError(str(path), str(name), str(exc)) from None


def write_cal_file(path: str | Path, values: dict[str, float], entries) -> Path:
    """A calibration file (YAML name: value, unit and meaning as comments) that ``--cal`` loads."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    lines = ["# hil_runtime calibration: name: value  # [unit] meaning (load with --cal)"]
    lines += [f"{e.name}: {float(values[e.name])!r}    # [{e.tunable.unit}] {e.tunable.doc}" for e in entries]
    path.write_text("\n".join(lines) + "\n")
    return path


class LiveCalibration:
    """What the node does for calibration and measurement at its tick boundaries: stage the
    scheduled values of tick k, apply everything staged (``at_tick``); after transmitting, write
    the measurements and sample the DAQ of event "control tick" (``after_transmit``, XCP only), sent
    once the tick's tasks are done (``end_of_tick``)."""

    def __init__(self, cal: Calibration, server=None, schedule: dict[int, dict[str, float]] | None = None,
                 tick_s: float = 0.01):
        self.cal, self.server, self.tick_s = cal, server, tick_s
        self.schedule = {int(k): dict(v) for k, v in (schedule or {}).items()}
        self.changes: list[tuple[float, str, float, float]] = []     # (t [s], name, old, new)
        self._t0 = self._t = None                                     # first and last tick [s]
        self._last = None                     # the last tick's (k, estimate, driver, output, gate result)
        self.cost_s: list[float] = []         # XCP: the control thread's time per tick in after_transmit [s]
        self._sampled = None                  # this tick's DAQ sample, dispatched at the end of the tick

    def at_tick(self, k: int, t: float, event) -> None:
        self._t0 = t if self._t0 is None else self._t0
        self._t = t
        for name, value in self.schedule.get(k, {}).items():
            self.cal.image.stage(name, value)
        staged = self.cal.image.take_staged()
        if not staged:
            return
        try:
            applied = self.cal.apply(staged)
        except (TypeError, ValueError) as exc:       # a config object refused the set: nothing of it applies
            applied = []
            event(t, "WARN", f"calibration refused by the controller: {exc}")
        self.cal.image.sync(self.cal.values())         # the page holds what the controller runs with
        for name, old, new in applied:
            self.changes.append((t, name, old, new))
            e = self.cal.image.by_name[name]
            event(t, "INFO", f"calibration: {name} {old:g} -> {new:g} {e.tunable.unit}")

    def after_transmit(self, k: int, est, driver, out, gate) -> None:
        if self.server is None:
            return
        w = time.perf_counter()
        self._last = (k, est, driver, out, gate)
        if self.server.slave.connected:      # no master: nothing packed (``refresh`` does it at CONNECT)
            self.cal.image.measure(measurements(k, est, driver, out, gate))
        self._sampled = self.server.sample_event(0)   # every tick: the DTO load window counts ticks
        if len(self.cost_s) < 1_000_000:
            self.cost_s.append(time.perf_counter() - w)

    def end_of_tick(self) -> None:
        """The tick's tasks are done: its DAQ sample goes to the DAQ thread (XCP only)."""
        if self._sampled is not None:
            self.server.dispatch(self._sampled)
            self._sampled = None

    def refresh(self) -> None:
        """The last tick's measurements into the image (a master connects: its first reads are current)."""
        last = self._last
        if last is not None:
            self.cal.image.measure(measurements(*last))

    def summary(self) -> dict:
        d = {"values": self.cal.values(), "changes": [list(c) for c in self.changes]}
        if self.server is not None:
            span = (self._t - self._t0 + self.tick_s) if self._t is not None else 0.0
            srv = self.server
            d["xcp"] = {"commands": srv.commands, "dto_frames": srv.dto_frames, "dto_overruns": srv.dto_overruns,
                        "refused_writes": srv.slave.refused, "locked_refusals": srv.slave.locked_refusals,
                        "failed_unlocks": srv.slave.access.failed_unlocks, "send_errors": srv.send_errors,
                        "dto_thread_cpu_s": srv.dto_cpu_s,
                        # share of a BITRATE_BPS bus the DAQ frames took (worst-case stuffing): the largest
                        # over any second of ticks, and over the whole run
                        "dto_bus_load_peak": srv.peak_bus_load(),
                        "dto_bus_load_mean": srv.dto_bits / span / BITRATE_BPS if span > 0 else 0.0}
        return d


def measurements(k: int, est, driver, out, gate) -> list[float]:
    """This tick's values in ``MEASUREMENTS`` order (NaN where unknown)."""
    nan = float("nan")
    w, sl = est.wheel_speed_rad_s, est.slip_ratio
    return [float(k), est.speed_mps, est.distance_m, *w, *sl, est.yaw_rate_rad_s, est.sideslip_rad, est.ax_mps2,
            est.ay_mps2, est.motor_torque_Nm, est.brake_pressure_bar, driver.motor_torque_Nm,
            out.motor_torque_Nm if out is not None else nan, out.brake_pressure_bar if out is not None else nan,
            gate.motor_torque_Nm if gate is not None else nan, gate.brake_pressure_bar if gate is not None else nan,
            float(out.solver_status) if out is not None else nan, out.solve_time_s * 1e6 if out is not None else nan,
            float(gate.mode) if gate is not None else nan]


__all__ = ["Calibration", "LiveCalibration", "calibration_groups", "measurements", "write_cal_file"]
