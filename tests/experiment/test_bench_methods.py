"""`bench --run --methods`: a subset of the registered methods, and `--resume` adding methods to
finished task results without recomputing (or dropping) the others."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from deformap.cli.app import main
from deformap.experiment.report import write_report
from deformap.experiment.run import merge_results, run_benchmark, task_file


def _ids(bench: Path) -> list[str]:
    return [t["id"] for t in json.loads((bench / "manifest.json").read_text())["tasks"]]


def test_resume_adds_methods_and_keeps_the_others(circuit_bench: Path, tmp_path: Path) -> None:
    bench = tmp_path / "bench"
    shutil.copytree(circuit_bench, bench)
    run_benchmark(bench, jobs=1, methods=["naive"])
    ids = _ids(bench)
    before = {i: json.loads(task_file(bench, i).read_text()) for i in ids}
    assert all(set(r["methods"]) == {"naive"} for r in before.values())
    summary = run_benchmark(bench, jobs=1, resume=True, methods=["naive", "pcm"])
    assert sorted(summary.computed) == sorted(ids) and summary.skipped == []
    for i in ids:
        after = json.loads(task_file(bench, i).read_text())
        assert list(after["methods"]) == ["naive", "pcm"]
        assert after["methods"]["naive"] == before[i]["methods"]["naive"]  # kept, not recomputed
        assert set(after["diagnostics"]["oracle"]) == {"naive", "pcm"}
        assert set(after["diagnostics"]["loss"]) == {"naive", "pcm"}
        assert after["diagnostics"]["ceiling_ground_truth"] == before[i]["diagnostics"]["ceiling_ground_truth"]
    # Everything asked for is there now: nothing to compute.
    again = run_benchmark(bench, jobs=1, resume=True, methods=["pcm"])
    assert again.computed == [] and sorted(again.skipped) == sorted(ids)
    payload = write_report(bench, figures=False)
    for entry in payload["scenarios"].values():
        assert set(entry["methods"]) == {"naive", "pcm"}
        assert set(entry["diagnostics"]["loss"]) == {"naive", "pcm"}
        assert entry["diagnostics"]["ceiling_ground_truth"] is not None
    assert "Where accuracy is lost" in (bench / "report.md").read_text()


def test_merge_keeps_the_configured_front_end_summary() -> None:
    old = {"methods": {"naive": {"a": 1}}, "front_ends": {"paper": {"s": 1}}, "retrieval": {"s": 1},
           "diagnostics": {"oracle": {"naive": 0.5}, "ceiling_true_c": 0.9}}
    new = {"methods": {"pcm": {"a": 2}}, "front_ends": {"exact": {"s": 2}}, "retrieval": {"s": 2},
           "diagnostics": {"oracle": {"pcm": 0.7}, "ceiling_true_c": 0.9}}
    merged = merge_results(old, new)
    assert list(merged["methods"]) == ["naive", "pcm"]
    assert merged["front_ends"] == {"paper": {"s": 1}, "exact": {"s": 2}}
    assert merged["retrieval"] == {"s": 1}
    assert merged["diagnostics"]["oracle"] == {"naive": 0.5, "pcm": 0.7}


def test_cli_methods_option(circuit_bench: Path, tmp_path: Path) -> None:
    bench = tmp_path / "bench"
    shutil.copytree(circuit_bench, bench)
    with pytest.raises(SystemExit) as info:
        main(["bench", "--run", str(bench), "--methods", "naive,nope"])
    assert info.value.code == 2
    with pytest.raises(SystemExit) as info:
        main(["bench", "--run", str(bench), "--methods", "naive", "--jobs", "1"])
    assert info.value.code == 0
    assert set(json.loads(task_file(bench, _ids(bench)[0]).read_text())["methods"]) == {"naive"}
