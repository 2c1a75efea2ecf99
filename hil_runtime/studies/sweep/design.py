"""Sweep files (``configs/sweeps/<name>.yaml``): a base scenario, controllers and axes of dotted
scenario keys, expanded into cases.

    scenario: mu_step                    # name or path, as `hil demo` takes it
    controller: [pre_nmpc, nmpc]         # one name, or a list (then an axis)
    base: {duration_s: 3.0}              # set in every case (dotted paths allowed)
    axes:
      powertrain_delay_s: [0.05, 0.1, 0.15]
      sensors.bias.gps_position_m: {range: [-5, 5], count: 11}     # or {range: [lo, hi], step: s}
      controller_overrides.horizon_steps: {values: [10, 50], with: {controller_overrides.step_s: [0.025, 0.005]}}
    design: grid                         # grid | cases (a `cases:` list of {path: value}) | random | lhs
    count: 20                            # random / lhs: number of points; `seed:` seeds the sampling
    repeats: 1                           # per point and controller, sensors.seed = base_seed + repeat
    quick: {axes: {...}}                 # `--quick`: these keys replace the file's

``with:`` links other keys to an axis, value by value (a coupled axis). Every case gets an id: the
first 12 hex digits of sha256 over the canonical JSON of scenario name, controller, base, swept
values and seed, so a case keeps its id when other axis values are added.
"""
from __future__ import annotations

import copy
import hashlib
import itertools
import json
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np

from ...config.loader import ConfigError, from_dict, load_yaml
from ...config.scenario import Scenario
from ...control.factory import check_controller
from ...paths import resolve_config
from .keys import check_path, parse_path, section_schemas, set_path


@dataclass(frozen=True)
class SweepFile:
    """The keys of a sweep file (see the module docstring)."""
    scenario: str
    axes: dict[str, Any] = field(default_factory=dict)
    description: str = ""
    name: str = ""                                  # default: the file's stem
    controller: str | list[str] | None = None       # default: the scenario's
    base: dict[str, Any] = field(default_factory=dict)
    design: Literal["grid", "cases", "random", "lhs"] = "grid"
    cases: list[dict[str, Any]] = field(default_factory=list)
    count: int | None = None                        # random / lhs
    seed: int = 0                                   # random / lhs sampling
    repeats: int = 1
    base_seed: int | None = None                    # first sensors.seed (default: the scenario's, else 1)
    quick: dict[str, Any] | None = None

    def validate(self):
        if self.repeats < 1:
            return ("repeats", f"expected >= 1, got {self.repeats}")
        if self.design in ("random", "lhs") and (self.count is None or self.count < 1):
            return ("count", f"expected a number of points >= 1 for design {self.design}")
        if self.design != "cases" and self.cases:
            return ("cases", f"only with design: cases (this is design: {self.design})")
        if self.design == "cases" and not self.cases:
            return ("cases", "expected a list of mappings {key path: value}")
        if self.design == "cases" and self.axes:
            return ("axes", "design: cases takes its values from cases:, not axes:")
        if isinstance(self.controller, list) and not self.controller:
            return ("controller", "expected a controller name or a non-empty list")


@dataclass(frozen=True)
class Case:
    """One run of the sweep: the scenario as a YAML dict with every value set, ready to build."""
    index: int
    id: str
    controller: str
    seed: int
    values: dict[str, Any]                          # swept key path -> value (column name -> cell)
    data: dict                                      # the scenario's YAML dict for this case
    source: str                                     # the scenario file (errors name it)


@dataclass(frozen=True)
class Sweep:
    """A loaded sweep: the file's settings, the resolved cases and where they came from."""
    name: str
    source: str
    spec: SweepFile
    scenario_name: str
    controllers: list[str]
    axes: list[str]                                 # swept key paths (the design's own), in column order
    linked: list[str]                               # keys set with an axis (its with:), after the axes
    cases: list[Case]
    where: dict[str, str] = field(default_factory=dict)   # key path -> its key in the sweep file

    @property
    def columns(self) -> list[str]:
        """Every key a case sets: the table's value columns."""
        return self.axes + self.linked


def _norm(v):
    """Numbers as JSON gives them, integral floats as ints (0.0 and 0 are the same case)."""
    if isinstance(v, float) and v.is_integer():
        return int(v)
    if isinstance(v, (list, tuple)):
        return [_norm(x) for x in v]
    if isinstance(v, dict):
        return {str(k): _norm(x) for k, x in v.items()}
    return v


def case_id(scenario: str, controller: str, values: dict, seed: int, base: dict | None = None) -> str:
    """sha256 of the canonical JSON of the resolved case, first 12 hex digits."""
    doc = {"scenario": scenario, "controller": controller, "values": _norm(values), "seed": seed,
           "base": _norm(base or {})}
    return hashlib.sha256(json.dumps(doc, sort_keys=True, separators=(",", ":")).encode()).hexdigest()[:12]


def _round(x: float):
    return float(f"{x:.12g}")


def _as_int_if(values, want_int: bool):
    """Integral values as ints where the key is an int (or the range was given in ints)."""
    if want_int and all(isinstance(v, (int, float)) and float(v).is_integer() for v in values):
        return [int(v) for v in values]
    return values


def _axis_values(spec, leaf, *, source: str, key: str) -> list:
    """Grid values of one axis: a list, {values: [...]}, {range: [lo, hi], count: n} or {..., step: s}."""
    if isinstance(spec, list):
        if not spec:
            raise ConfigError(source, key, "expected at least one value")
        return spec
    if not isinstance(spec, dict):
        raise ConfigError(source, key, f"expected a list of values or {{range: [lo, hi], count: N}}, got {spec!r}")
    extra = sorted(set(spec) - {"values", "range", "count", "step", "with"})
    if extra:
        raise ConfigError(source, f"{key}.{extra[0]}", "unknown key; expected values, range, count, step or with")
    if "values" in spec:
        return _axis_values(spec["values"], leaf, source=source, key=f"{key}.values")
    rng = spec.get("range")
    if not (isinstance(rng, list) and len(rng) == 2 and all(isinstance(v, (int, float)) for v in rng)):
        raise ConfigError(source, f"{key}.range", f"expected [lo, hi], got {rng!r}")
    lo, hi = rng
    if ("count" in spec) == ("step" in spec):
        raise ConfigError(source, key, "expected one of count: or step: with range:")
    if "count" in spec:
        n = spec["count"]
        if not isinstance(n, int) or n < 1:
            raise ConfigError(source, f"{key}.count", f"expected an integer >= 1, got {n!r}")
        vals = [lo] if n == 1 else [_round(lo + (hi - lo) * i / (n - 1)) for i in range(n)]
    else:
        step = spec["step"]
        if not isinstance(step, (int, float)) or step <= 0:
            raise ConfigError(source, f"{key}.step", f"expected a positive step, got {step!r}")
        n = (hi - lo) / step
        if abs(n - round(n)) > 1e-9 * max(1.0, abs(n)) or n < 0:
            raise ConfigError(source, f"{key}.step", f"{step} does not divide the range [{lo}, {hi}]")
        vals = [_round(lo + step * i) for i in range(int(round(n)) + 1)]
    ints = isinstance(lo, int) and isinstance(hi, int) and isinstance(spec.get("step", 1), int)
    return _as_int_if(vals, ints or leaf is int)


def _sample(spec, leaf, u: float):
    """An axis value at quantile u in [0, 1): uniform over a range, or one of a list's values."""
    values = spec.get("values", spec) if isinstance(spec, dict) else spec
    if isinstance(values, list):
        return values[min(int(u * len(values)), len(values) - 1)]
    lo, hi = spec["range"]
    x = lo + (hi - lo) * u
    return int(round(x)) if leaf is int or (isinstance(lo, int) and isinstance(hi, int)) else float(x)


def _points(spec: SweepFile, axes: dict, leaves: dict, source: str) -> list[dict]:
    """The design's points: a mapping key path -> value each."""
    if spec.design == "cases":
        return [dict(c) for c in spec.cases]
    names = list(axes)
    if spec.design == "grid":
        grid = {k: _axis_values(axes[k], leaves[k], source=source, key=f"axes.{k}") for k in names}
        return [dict(zip(names, combo)) for combo in itertools.product(*(grid[k] for k in names))]
    rng = np.random.default_rng(spec.seed)
    n = spec.count
    for k in names:
        a = axes[k]
        ok = bool(a) and (isinstance(a, list) or isinstance(a, dict) and set(a) <= {"range", "values"})
        if not ok:
            raise ConfigError(source, f"axes.{k}", f"design {spec.design}: expected a list of values or "
                                                   "{range: [lo, hi]} (no count/step/with; count: is the file's)")
        if isinstance(a, dict) and "range" in a:
            _axis_values({**a, "count": 2}, leaves[k], source=source, key=f"axes.{k}")   # checks the range
    if spec.design == "random":
        u = rng.random((n, len(names)))
    else:   # lhs: one point in each of n strata per axis, strata shuffled per axis
        u = np.stack([(rng.permutation(n) + rng.random(n)) / n for _ in names], axis=1) if names else np.zeros((n, 0))
    return [{k: _sample(axes[k], leaves[k], float(u[i, j])) for j, k in enumerate(names)} for i in range(n)]


def _linked(spec, source: str, key: str) -> dict[str, list]:
    """An axis's ``with: {path: [values...]}`` (one value per axis value)."""
    w = spec.get("with") if isinstance(spec, dict) else None
    if w is None:
        return {}
    if not isinstance(w, dict) or not all(isinstance(v, list) for v in w.values()):
        raise ConfigError(source, f"{key}.with", "expected a mapping {key path: [one value per axis value]}")
    return w


def _expand_linked(points: list[dict], axes: dict, grid_values: dict, source: str) -> list[dict]:
    """Add the ``with:`` keys of each axis to every point, matched by the axis value's position."""
    for k, a in axes.items():
        link = _linked(a, source, f"axes.{k}")
        for path, vals in link.items():
            if len(vals) != len(grid_values[k]):
                raise ConfigError(source, f"axes.{k}.with.{path}", f"expected {len(grid_values[k])} values "
                                                                    f"(one per value of {k}), got {len(vals)}")
        for p in points:
            i = grid_values[k].index(p[k])
            for path, vals in link.items():
                p[path] = vals[i]
    return points


def _apply_quick(data: dict, source: str) -> dict:
    q = data.get("quick")
    if not isinstance(q, dict):
        raise ConfigError(source, "quick", "missing: --quick needs a quick: mapping of keys that replace "
                                           "the file's (e.g. axes, base, controller, repeats, count)")
    bad = sorted((set(q) - set(SweepFile.__dataclass_fields__)) | ({"quick", "scenario"} & set(q)))
    if bad:
        raise ConfigError(source, f"quick.{bad[0]}", "not a key --quick can replace")
    return {**data, **q}


def load_sweep(path, *, quick: bool = False) -> Sweep:
    """Load and expand a sweep file (a path, or a name in configs/sweeps); every key path is checked
    against the scenario, errors name the sweep file and the key."""
    p = resolve_config(path, "sweeps")
    source = str(p)
    data = load_yaml(p)
    spec = from_dict(SweepFile, _apply_quick(data, source) if quick else data, source=source)
    scen_path = resolve_config(spec.scenario, "scenarios")
    base_data = load_yaml(scen_path)
    scen_name = str(base_data.get("name") or scen_path.stem)
    controllers = _controllers(spec, base_data, source)
    schemas = section_schemas(controllers)

    def check(k, where):
        return check_path(parse_path(k, source=source, key=where), base_data, schemas, source=source, key=where)

    data0 = copy.deepcopy(base_data)
    for k, v in spec.base.items():
        set_path(data0, parse_path(k, source=source, key=f"base.{k}"), v, check(k, f"base.{k}")[1])
    for i, c in enumerate(spec.cases):
        if not isinstance(c, dict) or not c:
            raise ConfigError(source, f"cases[{i}]", f"expected a mapping {{key path: value}}, got {c!r}")
    where = {k: f"axes.{k}" for k in spec.axes}
    where.update({k: f"cases.{k}" for c in spec.cases for k in c})
    axes = list(where)
    where.update({w: f"axes.{k}.with.{w}" for k, a in spec.axes.items() for w in _linked(a, source, f"axes.{k}")
                  if w not in where})
    leaves, steps = {}, {}
    for k, key in where.items():
        if k == "sensors.seed":
            raise ConfigError(source, key, "the seed is swept with repeats: and base_seed:, not as an axis")
        leaves[k], steps[k] = check(k, key)
    where.update({k: f"base.{k}" for k in spec.base})
    points = _points(spec, spec.axes, leaves, source)
    if spec.design == "grid":
        grid = {k: _axis_values(a, leaves[k], source=source, key=f"axes.{k}") for k, a in spec.axes.items()}
        points = _expand_linked(points, spec.axes, grid, source)
    elif spec.design in ("random", "lhs"):     # a list axis can draw the same point twice: run it once
        unique = {}
        for q in points:
            unique.setdefault(json.dumps(_norm(q), sort_keys=True), q)
        points = list(unique.values())
    seed0 = spec.base_seed if spec.base_seed is not None else int((data0.get("sensors") or {}).get("seed", 1))
    cases = []
    for point in points:
        for ctrl in controllers:
            for r in range(spec.repeats):
                d = copy.deepcopy(data0)
                for k, v in point.items():
                    set_path(d, parse_path(k, source=source, key=k), v, steps[k])
                set_path(d, ["sensors", "seed"], seed0 + r)
                d["controller"] = ctrl
                cid = case_id(scen_name, ctrl, point, seed0 + r, spec.base)
                cases.append(Case(len(cases), cid, ctrl, seed0 + r, dict(point), d, str(scen_path)))
    _check_unique(cases, spec, len(controllers) * spec.repeats, source)
    linked = [k for k in where if k not in axes and k not in spec.base]
    return Sweep(spec.name or p.stem, source, spec, scen_name, controllers, axes, linked, cases, where)


def _check_unique(cases, spec: SweepFile, per_point: int, source: str) -> None:
    seen: set[str] = set()
    for c in cases:
        if c.id in seen:
            where = f"cases[{c.index // per_point}]" if spec.design == "cases" else "axes"
            raise ConfigError(source, where, f"the same case twice: {c.values} (controller {c.controller}, "
                                             f"seed {c.seed})")
        seen.add(c.id)


def _controllers(spec: SweepFile, base_data: dict, source: str) -> list[str]:
    names = spec.controller if isinstance(spec.controller, list) else [spec.controller or
                                                                        base_data.get("controller", "passive")]
    kind = base_data.get("kind", "traction")
    for i, n in enumerate(names):
        key = f"controller[{i}]" if isinstance(spec.controller, list) else "controller"
        try:
            check_controller(n, kind, source=source, flag=key)
        except ConfigError as exc:
            raise ConfigError(source, key, exc.message) from None
    if len(set(names)) != len(names):
        raise ConfigError(source, "controller", f"a controller appears twice in {names}")
    return names


def build_scenario(case: Case) -> Scenario:
    """The case's Scenario, built and checked as ``load_scenario`` does (errors name the scenario file)."""
    sc = from_dict(Scenario, case.data, source=case.source)
    sc = replace(sc, source=case.source)
    problem = sc.validate()
    if problem:
        raise ConfigError(case.source, problem[0], problem[1])
    return sc


__all__ = ["SweepFile", "Sweep", "Case", "load_sweep", "build_scenario", "case_id"]
