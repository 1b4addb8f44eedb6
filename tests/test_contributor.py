"""A contributor adds one thing in one file: a throw-away retrieval front-end, trajectory format
and method, each one new module in a copy of the package with no other file touched, are found
by the command line's help, run, and named in its outputs (issue 22, "Deliver" 5)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import deformap
from deformap.io.map import write_map
from deformap.testing.roads import road_pair

FRONT_END = '''"""A contributor's front-end: exact L2 k-NN under another name."""
import dataclasses

from deformap.retrieval.exact import build_exact_index
from deformap.retrieval.registry import register_front_end


@register_front_end("throwaway-fe", "a contributor's front-end (exact k-NN renamed)")
def build(reference_descriptors, config, name="reference"):
    return dataclasses.replace(build_exact_index(reference_descriptors, config, name), front_end="throwaway-fe")
'''

METHOD = '''"""A contributor's method: naive's ranking under another name."""
import dataclasses

from deformap.methods.paper import naive
from deformap.methods.registry import register_method


@register_method("throwaway", "a contributor's method (naive's ranking renamed)")
def throwaway(query, reference, retrieval, config=None):
    return dataclasses.replace(naive(query, reference, retrieval, config), method="throwaway")
'''

FORMAT = '''"""A contributor's trajectory format: one "x y theta" line per pose."""
from pathlib import Path

import numpy as np

from deformap.atomic import write_text
from deformap.io.poses import Trajectory
from deformap.io.trajectory import register_format


def read(path, plane, times):
    poses = np.loadtxt(path, ndmin=2)
    return Trajectory(poses=poses, timestamps=None, lines=np.arange(1, len(poses) + 1), path=str(path),
                      source={"format": "xyt"})


def write(path, poses, m, plane):
    write_text(path, "".join(f"{x:.6f} {y:.6f} {t:.6f}\\n" for x, y, t in np.asarray(poses)))
    return [Path(path)]


register_format("xyt", "xyt", None, read, write)
'''


def _run(env: dict[str, str], *args: str | Path) -> str:
    done = subprocess.run([sys.executable, "-m", "deformap", *map(str, args)], env=env, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return done.stdout


@pytest.mark.slow
def test_a_front_end_a_format_and_a_method_each_in_one_new_module(tmp_path: Path) -> None:
    package = Path(deformap.__file__).resolve().parent
    copy = tmp_path / "src" / "deformap"
    shutil.copytree(package, copy, ignore=shutil.ignore_patterns("__pycache__"))
    before = sorted(p.relative_to(copy) for p in copy.rglob("*.py"))
    (copy / "retrieval" / "throwaway_front_end.py").write_text(FRONT_END)
    (copy / "methods" / "throwaway_method.py").write_text(METHOD)
    (copy / "io" / "throwaway_format.py").write_text(FORMAT)
    after = sorted(p.relative_to(copy) for p in copy.rglob("*.py"))
    assert len(after) == len(before) + 3  # three new files, nothing else changed
    env = {**os.environ, "PYTHONPATH": str(copy.parent)}

    assert "throwaway" in _run(env, "match", "--help")
    assert "throwaway-fe" in _run(env, "retrieve", "--help")
    assert "xyt" in _run(env, "export", "--help") and "xyt" in _run(env, "import", "--help")

    pair = road_pair(150.0)
    write_map(tmp_path / "q.npz", pair.query)
    write_map(tmp_path / "r.npz", pair.reference)
    (tmp_path / "c.json").write_text(json.dumps({"retrieval": {"front_end": "throwaway-fe", "pca_dim": 8}}))
    _run(env, "match", tmp_path / "q.npz", tmp_path / "r.npz", "--method", "throwaway", "--config",
         tmp_path / "c.json", "-o", tmp_path / "m.json")
    out = json.loads((tmp_path / "m.json").read_text())
    assert out["method"] == "throwaway" and out["front_end"] == "throwaway-fe"
    assert out["config"]["retrieval"]["front_end"] == "throwaway-fe" and len(out["hypotheses"]) > 0
    _run(env, "export", tmp_path / "m.json", tmp_path / "q.npz", tmp_path / "r.npz", "--rank", "1",
         "-o", tmp_path / "exported", "--format", "xyt")
    written = np.loadtxt(tmp_path / "exported" / "query.xyt", ndmin=2)
    assert written.shape == (len(pair.query), 3)
