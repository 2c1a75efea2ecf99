"""The import graph of hil_runtime/ and sim_ecu/ follows the layers of the README's Layout section.

The graph comes from the source (ast: every ``import`` and ``from`` statement, function-level ones
included). A unit is a package (``hil_runtime.canio``) or a top-level module (``hil_runtime.cli``);
a few modules sit in another layer than their package (``faults.matrix`` is the ``hil faults`` app).
Rules: a unit imports only from layers below it or, in layers 1-4, from a unit listed before it in
its own layer (the apps of layer 6 compose each other freely); no cycle between units; the
side-by-side units of layer 5 (``runtime``, ``sim_ecu``) never import each other, ``sim_ecu`` imports
no controller or safety code; only the composition points import ``sim_ecu`` from ``hil_runtime``.
"""
from __future__ import annotations

import ast
import functools
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("hil_runtime", "sim_ecu")

# bottom up, and bottom up within layers 0-4; the README's Layout section names the same layers
LAYERS = {
    0: ("hil_runtime", "hil_runtime.paths"),                    # version, where files are
    1: ("hil_runtime.codegen", "hil_runtime.timing", "hil_runtime.canio", "hil_runtime.config", "hil_runtime.models"),
    2: ("hil_runtime.xcp", "hil_runtime.nodeio", "hil_runtime.interface"),
    3: ("hil_runtime.estimation", "hil_runtime.preview", "hil_runtime.nmpc", "hil_runtime.track",
        "hil_runtime.faults", "hil_runtime.scenario_parts"),
    4: ("hil_runtime.control", "hil_runtime.safety", "hil_runtime.faults.controller", "hil_runtime.plan"),
    5: ("hil_runtime.runtime", "sim_ecu"),                      # the two CAN nodes, side by side
    6: ("hil_runtime.recorder", "hil_runtime.analysis"),        # what a run records and what its traces say
    7: ("hil_runtime.harness",),                                # lockstep in one process, replay of a log
    8: ("hil_runtime.studies", "hil_runtime.benchmarks"),       # many runs: compare, fault matrix, sweep; timing
    9: ("hil_runtime.cli",),                                    # the command line, one module per sub-command
}
SIDE_BY_SIDE = {"hil_runtime.runtime", "sim_ecu"}               # layer 5: neither imports the other
NOT_FOR_SIM_ECU = {"hil_runtime.control", "hil_runtime.safety"}  # the vehicle knows no controller
COMPOSITION = {"hil_runtime.harness", "hil_runtime.cli"}        # may import sim_ecu (hil demo, hil sim)
FREE_WITHIN = {5}                       # layer 5: side by side (below); every other layer is ordered
LAYER_OF = {unit: n for n, units in LAYERS.items() for unit in units}
RANK = {unit: i for units in LAYERS.values() for i, unit in enumerate(units)}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def unit_of(module: str) -> str | None:
    """The longest LAYER_OF key that is ``module`` or a package above it (the bare root only as itself)."""
    parts = module.split(".")
    for n in range(len(parts), 0, -1):
        name = ".".join(parts[:n])
        if name in LAYER_OF and (n > 1 or name == module or name == "sim_ecu"):
            return name
    return None


def imports_of(path: Path, modules: set[str]):
    """(line, imported module) for every import statement of one file, relative ones resolved."""
    me = module_name(path)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield node.lineno, alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module
            subs = {f"{target}.{a.name}" for a in node.names} & modules   # `from pkg import submodule`
            for name in sorted(subs) or [target]:
                yield node.lineno, name


@functools.lru_cache(maxsize=1)
def import_graph():
    files = [p for src in SOURCES for p in sorted((ROOT / src).rglob("*.py"))]
    modules = {module_name(p) for p in files}
    edges = defaultdict(list)                         # (from unit, to unit) -> ["file:line imports module"]
    unplaced = []
    for path in files:
        me = module_name(path)
        src = unit_of(me)
        if src is None:
            unplaced.append(me)
            continue
        for line, target in imports_of(path, modules):
            dst = unit_of(target) if target.split(".")[0] in SOURCES else None
            if dst is not None and dst != src:
                edges[(src, dst)].append(f"{path.relative_to(ROOT)}:{line} imports {target}")
    return edges, unplaced


def find_cycle(edges) -> list[str] | None:
    graph = defaultdict(set)
    for a, b in edges:
        graph[a].add(b)
    state, stack = {}, []

    def visit(u):
        state[u] = 1
        stack.append(u)
        for v in sorted(graph[u]):
            if state.get(v) == 1:
                return stack[stack.index(v):] + [v]
            if v not in state and (found := visit(v)):
                return found
        stack.pop()
        state[u] = 2
        return None

    for u in sorted(graph):
        if u not in state and (found := visit(u)):
            return found
    return None


def test_every_module_has_a_layer():
    _, unplaced = import_graph()
    assert not unplaced, f"modules in no layer (add them to LAYERS and the README's Layout): {unplaced}"


def test_no_upward_or_sideways_import():
    """Prints each offending import as file:line."""
    edges, _ = import_graph()
    bad = []
    for (src, dst), where in sorted(edges.items()):
        if LAYER_OF[dst] > LAYER_OF[src]:
            why = f"upward: layer {LAYER_OF[src]} imports layer {LAYER_OF[dst]}"
        elif LAYER_OF[dst] == LAYER_OF[src] and LAYER_OF[src] not in FREE_WITHIN and RANK[dst] > RANK[src]:
            why = f"within layer {LAYER_OF[src]}: imports a unit listed after it"
        elif src in SIDE_BY_SIDE and dst in SIDE_BY_SIDE:
            why = "runtime and sim_ecu are side by side"
        elif src == "sim_ecu" and dst in NOT_FOR_SIM_ECU:
            why = "the simulated vehicle knows no controller internals"
        elif dst == "sim_ecu" and src.startswith("hil_runtime") and src not in COMPOSITION:
            why = f"only {sorted(COMPOSITION)} compose hil_runtime with sim_ecu"
        else:
            continue
        bad += [f"{w}  ({src} -> {dst}: {why})" for w in where]
    assert not bad, "imports against the layers:\n" + "\n".join(bad)


def test_the_simulated_vehicle_reaches_no_controller_code():
    """Not even through a unit it imports: sim_ecu's whole import closure is free of control and safety."""
    edges, _ = import_graph()
    graph = defaultdict(set)
    for a, b in edges:
        graph[a].add(b)
    seen, todo = set(), ["sim_ecu"]
    while todo:
        for nxt in graph[todo.pop()] - seen:
            seen.add(nxt)
            todo.append(nxt)
    assert not seen & NOT_FOR_SIM_ECU, sorted(seen)


def test_no_cycle_between_units():
    edges, _ = import_graph()
    cycle = find_cycle(edges)
    assert cycle is None, "import cycle: " + " -> ".join(cycle) + "\n" + "\n".join(
        w for a, b in zip(cycle, cycle[1:]) for w in edges[(a, b)])


def test_the_checker_sees_function_level_and_relative_imports(tmp_path):
    """The checker itself: a lazy relative import inside a function counts."""
    src = tmp_path / "hil_runtime" / "canio"
    src.mkdir(parents=True)
    f = src / "x.py"
    f.write_text("def f():\n    from ..runtime import node\n")
    global ROOT
    saved, ROOT = ROOT, tmp_path
    try:
        found = list(imports_of(f, {"hil_runtime.runtime.node"}))
    finally:
        ROOT = saved
    assert found == [(2, "hil_runtime.runtime.node")]
    assert unit_of("hil_runtime.studies.fault_matrix") == "hil_runtime.studies"
    assert unit_of("hil_runtime.faults.inject") == "hil_runtime.faults"
    assert find_cycle({("a", "b"): [], ("b", "a"): []}) == ["a", "b", "a"]


def test_no_private_name_is_imported_across_modules():
    """``from x import _name`` between two modules is a private helper leaking: make it public or keep it home."""
    bad = []
    for path in [p for src in SOURCES for p in sorted((ROOT / src).rglob("*.py"))]:
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.ImportFrom):
                bad += [f"{path.relative_to(ROOT)}:{node.lineno} imports {a.name}" for a in node.names
                        if a.name.startswith("_") and not a.name.startswith("__")]
    assert not bad, "\n".join(bad)
