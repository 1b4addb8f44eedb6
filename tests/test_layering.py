"""Imports run downward only: the core imports nothing from the data sources, the experiment,
plotting or the command line, and no two top-level packages or modules import each other (the
graph of top-level units is acyclic). Function-level imports count too."""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

import deformap

PACKAGE = Path(deformap.__file__).resolve().parent

CORE = {"kinds", "loopmodel", "plugins", "config_checks", "whole_params", "diagnostics", "fingerprint", "geometry", "maps", "config", "errors", "atomic", "odometry", "threads", "hugepages", "scoring", "evaluation",
        "retrieval", "hypotheses", "posegraph", "chainsolver", "consistency", "methods", "assessment", "matching",
        "trajectory_error", "progress", "session_evaluation"}
"""The computational core: geometry, maps, retrieval, hypotheses, pose graph, methods, scoring, evaluation."""

UPPER = {"io", "synthetic", "features", "experiment", "multisession", "scheduling", "demo", "plotting", "cli",
         "testing", "posegraph2d",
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


def _child(package: str, module: str) -> str | None:
    """The direct child of ``package`` (``deformap.experiment``) that ``module`` lies in
    (``deformap.experiment.runner`` -> ``runner``; ``deformap.methods.robust.loops`` under
    ``deformap.methods`` -> ``robust``); None outside it or for the package's own ``__init__``."""
    if not module.startswith(package + "."):
        return None
    return module[len(package) + 1:].split(".")[0]


def package_graphs() -> dict[str, dict[str, dict[str, set[str]]]]:
    """For every package and sub-package: child -> imported child -> the modules importing it.
    A package's ``__init__`` (which re-exports its children) is not a child."""
    packages = {"deformap." + ".".join(p.parent.relative_to(PACKAGE).parts) for p in PACKAGE.rglob("__init__.py")
                if p.parent != PACKAGE}
    graphs: dict[str, dict[str, dict[str, set[str]]]] = {}
    sources = {}
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE.parent).with_suffix("")
        module = ".".join(rel.parts).removesuffix(".__init__")
        sources[module] = (path, path.name == "__init__.py")
    for package in sorted(packages):
        graph: dict[str, dict[str, set[str]]] = defaultdict(lambda: defaultdict(set))
        for module, (path, is_init) in sources.items():
            source = _child(package, module)
            if source is None:
                continue
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
                else:
                    continue
                for name in names:
                    target = _child(package, name)
                    if target is not None and target != source and (
                            (PACKAGE.parent / Path(*f"{package}.{target}".split("."))).is_dir()
                            or (PACKAGE.parent / Path(*f"{package}.{target}".split("."))).with_suffix(".py").is_file()):
                        graph[source][target].add(module)
        graphs[package] = graph
    return graphs


def _cycle(graph: dict[str, dict[str, set[str]]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(unit: str) -> list[str] | None:
        state[unit] = 1
        stack.append(unit)
        for target in sorted(graph.get(unit, {})):
            if state.get(target) == 1:
                return stack[stack.index(target):] + [target]
            if target not in state:
                found = visit(target)
                if found:
                    return found
        stack.pop()
        state[unit] = 2
        return None

    for unit in sorted(graph):
        if unit not in state:
            found = visit(unit)
            if found:
                return found
    return None


def test_no_two_modules_of_a_package_import_each_other() -> None:
    """Inside every package and sub-package (``experiment``, ``methods``, ``methods.robust``, ...)
    the modules import each other without a circle, function-level and type-only imports included."""
    graphs = package_graphs()
    assert {"deformap.experiment", "deformap.methods", "deformap.multisession", "deformap.retrieval"} <= set(graphs)
    circles = {package: " -> ".join(c) for package, graph in graphs.items() if (c := _cycle(graph))}
    assert not circles, circles


def test_the_circle_check_sees_a_circle() -> None:
    graph = {"a": {"b": {"pkg.a"}}, "b": {"c": {"pkg.b"}}, "c": {"a": {"pkg.c"}}}
    assert _cycle(graph) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b": {"pkg.a"}}, "b": {}}) is None
