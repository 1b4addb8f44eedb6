"""The retrieval benchmark script runs end to end on a small folder of maps."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

from deformap.io.map import write_map as save_map
from deformap.testing.retrieval_data import planted_maps

REPO = Path(__file__).resolve().parents[2]


def test_benchmark_script_on_two_maps(tmp_path: Path) -> None:
    query, reference, _ = planted_maps(n_query=150, n_reference=300, dim=160, noise=0.02, seed=5)
    world = tmp_path / "world"
    save_map(world / "a.npz", query)
    save_map(world / "b.npz", reference)
    out = tmp_path / "bench.json"
    env = {**os.environ, "PYTHONPATH": str(REPO / "src")}
    run = subprocess.run([sys.executable, str(REPO / "benchmarks" / "retrieval.py"), "--world", str(world),
                          "--out", str(out), "--no-tasks", "--no-nordland", "--no-scale"],
                         capture_output=True, text=True, env=env, timeout=120)
    assert run.returncode == 0, run.stderr
    result = json.loads(out.read_text())
    pairs = result["sessions"]["pairs"]
    assert [(r["query"], r["reference"]) for r in pairs] == [("a", "b"), ("b", "a")]
    first = pairs[0]
    assert first["exact"]["candidates_per_query"] == 300 and first["exact"]["recall_of_exact"] == 1.0
    for fe in result["front_ends"]:
        assert 0.0 <= first[fe]["recall_of_exact"] <= 1.0
        assert first[fe]["true_pairs"] >= 0 and first[fe]["seconds_fit"] >= 0.0
    # planted near-duplicates are the best pairs: the exact seeds are all right
    assert first["exact"]["seed_precision"] == 1.0 and first["paper"]["seed_precision"] == 1.0
    assert set(result["sessions"]["summary"]) == set(result["front_ends"])
    assert "whole sessions" in run.stdout and "true/task" in run.stdout


def test_hash_probe_script_agrees_with_faiss(tmp_path: Path) -> None:
    import importlib.util

    query, reference, _ = planted_maps(n_query=150, n_reference=300, dim=160, noise=0.02, seed=5)
    world = tmp_path / "world"
    save_map(world / "a.npz", query)
    save_map(world / "b.npz", reference)
    out = tmp_path / "probe.json"
    env = {**os.environ, "PYTHONPATH": str(REPO / "src")}
    run = subprocess.run([sys.executable, str(REPO / "benchmarks" / "hash_probe.py"), "--world", str(world),
                          "--out", str(out)], capture_output=True, text=True, env=env, timeout=120)
    assert run.returncode == 0, run.stderr
    result = json.loads(out.read_text())
    if importlib.util.find_spec("faiss") is not None:  # the 'bench' extra: our table and faiss agree
        assert all(r["same_candidates"] is True for r in result["pairs"]) and result["stress"]["same_candidates"] is True
    else:  # without faiss the comparison is skipped, not faked
        assert result["stress"]["same_candidates"] is None
