"""Fixtures shared by several test modules."""

from __future__ import annotations

import importlib.util
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest

from deformap.testing.bench import CIRCUIT_CONFIG


@pytest.fixture(scope="session")
def circuit_bench(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A built benchmark of 2 tasks x 2 scenarios from two sessions driving laps of a 100 m x 50 m
    rectangle (grid appearance), in a folder tests copy before running it."""
    from deformap.experiment import build as build_mod
    from deformap.experiment.build import BuildParams, build_benchmark
    from deformap.experiment.sessions import Session
    from deformap.experiment.sources import LoadedSessions, register_data_source, unregister_data_source
    from deformap.testing.bench import circuit_poses, grid_appearance

    rect = [(0, 0), (100, 0), (100, 50), (0, 50)]
    sessions = [Session("a", circuit_poses(rect, laps=1.5), season=0),
                Session("b", circuit_poses(rect, laps=1.2, start_m=50.0), season=1)]
    out = tmp_path_factory.mktemp("circuit_bench")
    mp = pytest.MonkeyPatch()
    mp.setattr(build_mod, "simulated_appearance", lambda seed: grid_appearance(seed=seed))
    register_data_source("circuit", "two sessions round a rectangle (test only)")(lambda request: LoadedSessions(sessions))
    try:
        build_benchmark(out, data="circuit", config=CIRCUIT_CONFIG,
                        params=BuildParams(pairs=1, stride_m=50.0, min_length_m=100.0, max_length_m=200.0), seed=1)
    finally:
        mp.undo()
        unregister_data_source("circuit")
    return out


BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def _load_benchmark(name: str) -> ModuleType:
    spec = importlib.util.spec_from_file_location(f"benchmark_{name}", BENCHMARKS / f"{name}.py")
    assert spec is not None and spec.loader is not None, f"benchmarks/{name}.py: cannot be loaded"
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture
def benchmark_script() -> Callable[[str], ModuleType]:
    """``benchmark_script("merge")``: benchmarks/merge.py (the scripts are not a package) as a
    fresh module."""
    return _load_benchmark
