"""benchmarks/summary_table.py on a hand-made results.json: leads, shares and the table."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "summary_table.py"


def _entry(f1: float, f10: float, cpu: float | None = None) -> dict:
    e = {"f_measure": {"1": f1, "10": f10}}
    if cpu is not None:
        e["median_method_cpu_seconds"] = cpu
    return e


def test_lead_share_of_ceiling_and_gap_from_a_hand_made_run(tmp_path: Path) -> None:
    # robust .9 against the best anchor pcm .7: lead +.2; ceiling .8 -> share 1.125; F@10 .85 -> gap .05.
    results = {"scenarios": {"uncertain": {"tasks": 3, "methods": {
        "multiple": _entry(0.6, 0.6), "pcm": _entry(0.7, 0.4), "robust": _entry(0.9, 0.85, 0.25)},
        "diagnostics": {"ceiling_true_c": 0.8, "ceiling_ground_truth": 0.95,
                        "ceiling_own_c": {"robust": {"front_end": "sequence", "ceiling": 0.96, "share": 0.9 / 0.96}}}}}}
    run = tmp_path / "run"
    run.mkdir()
    (run / "results.json").write_text(json.dumps(results))
    out = tmp_path / "summary.json"
    done = subprocess.run([sys.executable, str(SCRIPT), f"synthetic={run}", "--out", str(out)],
                          capture_output=True, text=True, check=True)
    row = json.loads(out.read_text())["rows"][0]
    assert row["best_anchor"] == "pcm"
    assert abs(row["lead"] - 0.2) < 1e-12 and abs(row["of_ceiling"] - 1.125) < 1e-12
    assert abs(row["f10_gap"] - 0.05) < 1e-12 and row["median_cpu_seconds"] == 0.25
    assert row["own_front_end"] == "sequence" and abs(row["of_own_ceiling"] - 0.9375) < 1e-12
    assert "| 1.12 | 0.960 (sequence) | 0.94 |" in done.stdout
    assert "| synthetic | uncertain | 0.600 (0.60) | 0.700 (0.40) | 0.900 (0.85) | 0.800 | 0.950 | +0.200 |" \
        in done.stdout


def test_a_missing_run_is_named(tmp_path: Path) -> None:
    done = subprocess.run([sys.executable, str(SCRIPT), f"x={tmp_path / 'nowhere'}"], capture_output=True, text=True)
    assert done.returncode == 2 and "nowhere" in done.stderr and "results.json" in done.stderr
