"""Imports run downward only: the core imports nothing from the data sources, the experiment,
plotting or the command line, and no two top-level packages or modules import each other (the
graph of top-level units is acyclic). Function-level imports count too."""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

import deformap

PACKAGE = Path(deformap.__file__).resolve().parent

CORE = {"kinds", "config_checks", "whole_params", "diagnostics", "fingerprint", "se2", "lie2", "maps", "config", "errors", "atomic", "odometry", "threads", "hugepages", "scoring", "evaluation",
        "retrieval", "hypotheses", "posegraph", "chainsolver", "consistency", "methods", "assessment", "matching",
        "trajectory_error"}
"""The computational core: geometry, maps, retrieval, hypotheses, pose graph, methods, scoring, evaluation."""

UPPER = {"io", "synthetic", "features", "experiment", "multisession", "scheduling", "demo", "plotting", "cli",
         "importer", "exporter", "testing",
         "__main__"}
"""What the core must not import: file formats and data sources, the experiment, figures, the CLI."""


def _unit(module: str) -> str:
    """The top-level unit of ``deformap.a.b`` (``a``); ``deformap`` itself is ``__init__``."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def import_graph() -> dict[str, dict[str, set[str]]]:
    """unit -> imported unit -> the modules of the unit that import it."""
    graph: dict[str, dict[str, set[str]]] = defaultdict(lambda: defaultdict(set))
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        module = ".".join(rel.parts).removesuffix(".__init__")
        source = _unit(module)
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
                if node.module == "deformap":  # from deformap import se2, cli
                    names = [f"deformap.{a.name}" for a in node.names]
            else:
                continue
            for name in names:
                if name.startswith("deformap."):
                    target = _unit(name)
                    if target != source and ((PACKAGE / target).is_dir() or (PACKAGE / f"{target}.py").is_file()):
                        graph[source][target].add(module)
    return graph


def test_every_unit_is_classified() -> None:
    units = {p.stem if p.suffix == ".py" else p.name for p in PACKAGE.iterdir()
             if (p.suffix == ".py" or (p / "__init__.py").exists()) and p.name != "__init__.py"}
    assert units <= CORE | UPPER, f"new top-level units, classify them in tests/test_layering.py: {units - CORE - UPPER}"


def test_the_core_imports_nothing_upward() -> None:
    graph = import_graph()
    bad = {f"{m} imports deformap.{target}" for unit in CORE for target, modules in graph.get(unit, {}).items()
           if target in UPPER for m in modules}
    assert not bad, sorted(bad)


def test_no_two_units_import_each_other() -> None:
    graph = import_graph()
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(unit: str) -> None:
        state[unit] = 1
        stack.append(unit)
        for target in sorted(graph.get(unit, {})):
            if state.get(target) == 1:
                cycle = stack[stack.index(target):] + [target]
                raise AssertionError("import cycle: " + " -> ".join(cycle) + "; via "
                                     + ", ".join(sorted(graph[unit][target])))
            if target not in state:
                visit(target)
        stack.pop()
        state[unit] = 2

    for unit in sorted(graph):
        if unit not in state:
            visit(unit)


def test_plotting_loads_no_files() -> None:
    graph = import_graph()
    assert not {"io", "experiment", "synthetic", "features"} & set(graph.get("plotting", {}))
