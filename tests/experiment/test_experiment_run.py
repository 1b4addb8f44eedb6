"""The benchmark runner: per-task atomic results, resume, worker processes, report, CLI."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from deformap.experiment.report import write_report
from deformap.experiment.run import run_benchmark, task_file
from deformap.methods import method_names
from deformap.cli.app import main
from deformap.testing.bench import CIRCUIT_CONFIG as CONFIG


@pytest.fixture()
def built(circuit_bench: Path) -> Path:
    return circuit_bench


def fresh(built: Path, tmp_path: Path) -> Path:
    target = tmp_path / "bench"
    shutil.copytree(built, target)
    return target


def test_run_then_resume_recomputes_only_the_missing_task(built: Path, tmp_path: Path) -> None:
    bench = fresh(built, tmp_path)
    ids = [t["id"] for t in json.loads((bench / "manifest.json").read_text())["tasks"]]
    assert len(ids) == 4
    first = run_benchmark(bench, jobs=1)
    assert sorted(first.computed) == sorted(ids) and first.skipped == []
    result = json.loads(task_file(bench, ids[0]).read_text())
    assert set(result["methods"]) == set(method_names())
    assert result["methods"]["multiple"]["hypotheses"] == 3 + 2 * 2
    assert 0.0 <= result["methods"]["multiple"]["f_measure"]["1"] <= 1.0
    stamps = {i: task_file(bench, i).stat().st_mtime_ns for i in ids}
    task_file(bench, ids[2]).unlink()
    again = run_benchmark(bench, jobs=1, resume=True)
    assert again.computed == [ids[2]]
    assert sorted(again.skipped) == sorted(i for i in ids if i != ids[2])
    for i in ids:
        if i != ids[2]:
            assert task_file(bench, i).stat().st_mtime_ns == stamps[i]
    # a result computed under another config is not a finished task
    record = json.loads(task_file(bench, ids[1]).read_text())
    record["config"]["match_radius_m"] = 5.0
    task_file(bench, ids[1]).write_text(json.dumps(record))
    assert run_benchmark(bench, jobs=1, resume=True).computed == [ids[1]]


def test_an_exception_mid_task_leaves_no_partial_file(built: Path, tmp_path: Path) -> None:
    bench = fresh(built, tmp_path)
    from deformap.methods import register_method, unregister_method

    @register_method("exploding", "raises mid-task (test only)")
    def boom(*args: object, **kwargs: object) -> None:
        raise RuntimeError("solver exploded")

    try:
        with pytest.raises(RuntimeError, match="solver exploded"):
            run_benchmark(bench, jobs=1)
    finally:
        unregister_method("exploding")
    tasks_dir = bench / "tasks"
    assert not tasks_dir.exists() or list(tasks_dir.iterdir()) == []


def test_worker_processes_report_and_cli(built: Path, tmp_path: Path) -> None:
    bench = fresh(built, tmp_path)
    summary = run_benchmark(bench, jobs=2)
    assert len(summary.computed) == 4
    payload = write_report(bench)
    assert payload["tasks"] == 2 and payload["config"] == CONFIG.to_dict() and payload["seed"] == 1
    for sc in ("uncertain", "precise"):
        methods = payload["scenarios"][sc]["methods"]
        assert set(methods) == set(method_names())
        assert set(methods["naive"]) >= {"precision", "recall", "f_measure", "hypotheses_per_task", "seconds_per_task"}
        assert set(methods["naive"]["precision"]) == {"1", "2", "5", "10"}
    saved = json.loads((bench / "results.json").read_text())
    assert saved["scenarios"] == payload["scenarios"]
    report = (bench / "report.md").read_text()
    assert "Table C" in report and "Table D" in report and "(paper)" in report
    for name in ("per_task_f1_uncertain.png", "per_task_f1_precise.png", "gallery.png"):
        assert (bench / "figures" / name).stat().st_size > 1000
    # the CLI resumes a finished run without recomputing and rewrites the report
    with pytest.raises(SystemExit) as info:
        main(["bench", "--run", str(bench), "--resume", "--jobs", "1"])
    assert info.value.code == 0
    with pytest.raises(SystemExit) as info:
        main(["bench", "--run", str(tmp_path / "missing")])
    assert info.value.code == 2


def test_any_executor_runs_the_benchmark(built: Path, tmp_path: Path) -> None:
    from concurrent.futures import ThreadPoolExecutor

    bench = fresh(built, tmp_path)
    reference = fresh(built, tmp_path / "inline")
    # the paper's methods: deterministic whatever the load (a method with a wall-clock budget may not be)
    paper = ("naive", "single", "multiple")
    run_benchmark(reference, jobs=1, methods=paper)
    with ThreadPoolExecutor(max_workers=2) as pool:
        summary = run_benchmark(bench, executor=pool, methods=paper)
    assert len(summary.computed) == 4
    for task_id in summary.computed:
        a = json.loads(task_file(bench, task_id).read_text())["methods"]
        b = json.loads(task_file(reference, task_id).read_text())["methods"]
        assert {m: e["f_measure"] for m, e in a.items()} == {m: e["f_measure"] for m, e in b.items()}
