"""benchmarks/rerank.py on tiny road tasks: it runs, counts solves and writes its JSON."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_rerank_benchmark_smoke(tmp_path) -> None:
    out = tmp_path / "bench.json"
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "rerank.py"), "--data", "roads", "--tasks", "1",
                           "--length", "150", "--json", str(out)], capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(out.read_text())
    rows = {r["method"]: r for r in result["rows"]}
    assert (rows["naive"]["solves"], rows["single"]["solves"], rows["multiple"]["solves"]) == (0, 10, 100)
    assert rows["multiple"]["hypotheses"] == 110 and rows["multiple"]["ms_per_solve"] > 0
    assert "ms per solve" in proc.stdout
