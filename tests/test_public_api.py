"""The public names users import: a rename or a changed parameter list must fail here first.

Changing one of these on purpose is fine: update this file in the same commit and say so in the
docs, since scripts written against the old name break.
"""

from __future__ import annotations

import importlib
import inspect

import pytest

import deformap


def test_package_exports() -> None:
    assert sorted(deformap.__all__) == sorted(["Config", "DeformapError", "InputError", "Map", "MapFileError",
                                               "__version__"])
    for name in deformap.__all__:
        assert hasattr(deformap, name), name
    assert isinstance(deformap.__version__, str) and deformap.__version__.count(".") == 2


# (module, function, its parameters in order)
ENTRY_POINTS = [
    ("deformap.retrieval", "retrieve", ["query", "reference", "config", "brute_force"]),
    ("deformap.methods", "naive", ["query", "reference", "retrieval", "config"]),
    ("deformap.methods", "single", ["query", "reference", "retrieval", "config"]),
    ("deformap.methods", "multiple", ["query", "reference", "retrieval", "config"]),
    ("deformap.methods", "run_method", ["name", "query", "reference", "retrieval", "config"]),
    ("deformap.evaluation", "evaluate_hypothesis",
     ["query_gt", "reference_gt", "merged_query", "merged_reference", "correspondences", "radius_m",
      "apart_in_travel_m"]),
    ("deformap.evaluation", "top_x_means", ["ranked", "top_x"]),
    ("deformap.consistency", "chain_covariance", ["m"]),
    ("deformap.consistency", "pairwise_mahalanobis_sq", ["query", "reference", "a_pairs", "b_pairs", "config"]),
    ("deformap.consistency", "consistency_matrix", ["query", "reference", "pairs", "config"]),
    ("deformap.io.map", "read_map", ["path"]),
    ("deformap.io.map", "write_map", ["path", "m", "compress"]),
    ("deformap.io.descriptors", "read_descriptors", ["path"]),
    ("deformap.io.descriptors", "write_descriptors", ["path", "ds"]),
    ("deformap.io.match", "read_match", ["path"]),
    ("deformap.io.match", "write_match", ["path", "result", "config", "keep_poses", "extra", "verdict"]),
    ("deformap.io.tum", "read_tum", ["path", "plane"]),
    ("deformap.io.tum", "write_tum", ["path", "poses", "timestamps", "plane"]),
    ("deformap.io.kitti", "read_kitti", ["path", "plane", "times_path"]),
    ("deformap.io.kitti", "write_kitti", ["path", "poses", "plane"]),
    ("deformap.io.kitti", "write_kitti_times", ["path", "timestamps"]),
    ("deformap.io.g2o", "read_g2o", ["path"]),
    ("deformap.io.g2o", "write_g2o", ["path", "poses", "edges", "ids", "fixed"]),
    ("deformap.io.csv", "read_csv", ["path"]),
    ("deformap.io.csv", "write_csv", ["path", "poses", "timestamps"]),
    ("deformap.io.trajectory", "read_trajectory", ["path", "format", "plane", "times_path"]),
    ("deformap.synthetic.world", "build_world", ["config", "seed"]),
    ("deformap.synthetic.world", "write_world", ["world", "out_dir"]),
]


@pytest.mark.parametrize("module, name, params", ENTRY_POINTS, ids=[f"{m}.{n}" for m, n, _ in ENTRY_POINTS])
def test_entry_point_names_and_parameters(module: str, name: str, params: list[str]) -> None:
    func = getattr(importlib.import_module(module), name)
    assert callable(func)
    assert list(inspect.signature(func).parameters) == params


def test_method_registry_and_retrieval_exports() -> None:
    from deformap import methods, retrieval

    assert methods.method_names()[:3] == ("naive", "single", "multiple")
    assert methods.get_method("naive").function is methods.naive
    assert methods.get_method("multiple").function is methods.multiple
    for name in ("register_method", "get_method", "method_names", "run_method", "MethodSpec", "RankedHypotheses"):
        assert name in methods.__all__, name
    assert "retrieve" in retrieval.__all__


def test_error_hierarchy() -> None:
    from deformap import errors

    for name in ("InputError", "MapFileError", "MapValidationError", "ConfigError", "RetrievalError", "OutputError"):
        assert issubclass(getattr(errors, name), deformap.DeformapError), name
    for name in ("MapFileError", "MapValidationError", "ConfigError", "RetrievalError", "OutputError"):
        assert issubclass(getattr(errors, name), deformap.InputError), name  # the CLI's exit 2


def test_cli_commands() -> None:
    from deformap.cli.app import cli, main

    assert callable(main)
    assert {"world", "retrieve", "match", "evaluate", "demo", "features"} <= set(cli.commands)
