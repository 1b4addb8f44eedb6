"""The retrieval benchmark script runs end to end on a small folder of maps."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

from deformap.io.map import write_map
from deformap.testing.retrieval_data import planted_maps

REPO = Path(__file__).resolve().parents[1]


def test_benchmark_script_on_two_maps(tmp_path: Path) -> None:
    query, reference, _ = planted_maps(n_query=150, n_reference=300, dim=160, noise=0.02, seed=5)
    world = tmp_path / "world"
    write_map(world / "a.npz", query)
    write_map(world / "b.npz", reference)
    out = tmp_path / "bench.json"
    env = {**os.environ, "PYTHONPATH": str(REPO / "src")}
    run = subprocess.run([sys.executable, str(REPO / "benchmarks" / "retrieval.py"), "--world", str(world),
                          "--out", str(out), "--no-scale", "--no-nordland"], capture_output=True, text=True, env=env, timeout=120)
    assert run.returncode == 0, run.stderr
    result = json.loads(out.read_text())
    assert [(r["query"], r["reference"]) for r in result["pairs"]] == [("a", "b"), ("b", "a")]
    first = result["pairs"][0]
    assert first["brute_force"]["candidates_per_query"] == 300
    assert 0.0 < first["recall_of_brute_force_top"] <= 1.0
    assert first["hash"]["seed_precision"] == 1.0  # planted duplicates are the best pairs
    if importlib.util.find_spec("faiss") is not None:  # the 'bench' extra: our table and faiss agree
        assert first["probe"]["same_candidates"] is True and result["probe_stress"]["same_candidates"] is True
    else:  # without faiss the comparison is skipped, not faked
        assert first["probe"]["same_candidates"] is None
    assert result["memory"]["b"]["index_bytes_per_reference"] > 0
    assert "recall of the brute-force top-N" in run.stdout
