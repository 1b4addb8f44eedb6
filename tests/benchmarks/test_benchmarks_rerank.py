"""benchmarks/rerank.py on tiny road tasks: it runs, counts solves and writes its JSON."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_rerank_benchmark_smoke(tmp_path) -> None:
    out = tmp_path / "bench.json"
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    # The timeout only guards against a hang (28 s on an idle 2-core machine; it ran past 120 s
    # when six benchmark runs shared the cores): a bound on time is no part of what is tested.
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "rerank.py"), "--data", "roads", "--tasks", "1",
                           "--length", "150", "--json", str(out)], capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(out.read_text())
    rows = {r["method"]: r for r in result["rows"]}
    assert (rows["naive"]["solves"], rows["single"]["solves"], rows["multiple"]["solves"]) == (0, 10, 100)
    assert rows["multiple"]["hypotheses"] == 110 and rows["multiple"]["ms_per_solve"] > 0
    assert "ms per solve" in proc.stdout


def test_rerank_side_by_side_on_a_built_task(tmp_path) -> None:
    """--bench with --baseline-src: both workers run the task; against the same sources the ranked
    constraint sets and F@1 agree, and the table and JSON carry the stages and the comparison."""
    from deformap.config import Config
    from deformap.io.map import write_map
    from deformap.testing.roads import road_pair

    rp = road_pair(120.0, shape="l", query_range=(0.2, 0.7), descriptor_noise=0.1, seed=3)
    (tmp_path / "maps").mkdir()
    write_map(tmp_path / "maps" / "q.npz", rp.query)
    write_map(tmp_path / "maps" / "r.npz", rp.reference)
    task = {"id": "t0", "query": "maps/q.npz", "reference": "maps/r.npz", "scenario": "uncertain"}
    config = Config().replace(retrieval="exact", iterations=3).to_dict()
    (tmp_path / "manifest.json").write_text(json.dumps({"tasks": [task], "config": config}))
    out = tmp_path / "side.json"
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "rerank.py"), "--bench", str(tmp_path),
                           "--tasks", "0", "--methods", "naive,multiple", "--ratio-sample", "2",
                           "--baseline-src", str(ROOT / "src"), "--baseline-linear-solver", "SEQUENTIAL_CHOLESKY",
                           "--json", str(out)],
                          capture_output=True, text=True, env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(out.read_text())
    multiple = result["comparison"]["multiple"]["all"]
    assert multiple["tasks"] == 1 and multiple["same_ranked_constraints"] == 1.0
    assert multiple["f1"] == multiple["baseline_f1"]
    summary = result["summary"]["multiple"]
    assert summary["solves_per_task"] == 30 and summary["ratio_to_bare_gtsam"] > 0
    assert abs(sum(summary["share"].values()) - 1.0) < 1e-6 and summary["share"]["solve"] > 0
    assert result["summary"]["naive"]["solves_per_task"] == 0
    assert "side by side" in proc.stdout and "x gtsam" in proc.stdout
    # the third worker: the baseline again with another gtsam linear solver (its roundoff floor)
    assert result["baseline_linear_solver"] == "SEQUENTIAL_CHOLESKY"
    floor = result["roundoff_floor"]["multiple"]["all"]
    assert floor["tasks"] == 1 and floor["same_ranked_constraints"] == 1.0
    assert result["roundoff_vs_current"]["multiple"]["all"]["tasks"] == 1
    assert "baseline with SEQUENTIAL_CHOLESKY" in proc.stdout


def test_linear_solver_switch_sets_the_merged_graphs_default(benchmark_script) -> None:
    """The roundoff-floor worker's switch changes the gtsam linear solver every new graph uses."""
    from deformap.config import Config
    from deformap.posegraph import MergedPoseGraph
    from deformap.testing.roads import road_pair

    rerank = benchmark_script("rerank")
    rp = road_pair(60.0, shape="straight", seed=1)
    before = dict(MergedPoseGraph.__init__.__kwdefaults__)
    try:
        rerank._switch_linear_solver("SEQUENTIAL_CHOLESKY")
        assert MergedPoseGraph(rp.query, rp.reference, Config()).linear_solver == "SEQUENTIAL_CHOLESKY"
    finally:
        MergedPoseGraph.__init__.__kwdefaults__.update(before)
    assert MergedPoseGraph(rp.query, rp.reference, Config()).linear_solver == before["linear_solver"]
