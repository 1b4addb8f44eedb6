"""Running the benchmark: every task of a manifest with every method, one result file per task.

Each task (one query/reference pair in one scenario) is matched by each registered method
(:mod:`deformap.methods.registry`) from one shared retrieval; its result is written atomically to ``DIR/tasks/<id>.json``
as soon as the task completes, so a run stopped at any point (killed, interrupted, an exception)
leaves only complete task files. ``resume=True`` keeps every task file whose task record and
config equal the manifest's and computes only the others. Tasks run in worker processes
(``concurrent.futures.ProcessPoolExecutor``) when ``jobs > 1``; each worker writes its own file.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_EXCEPTION, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from deformap.atomic import write_json
from deformap.experiment.build import load_manifest
from deformap.config import Config
from deformap.errors import InputError
from deformap.threads import threads_per_worker, worker_initializer

TASKS_DIR = "tasks"
GALLERY_DECIMALS = 2


def task_file(bench_dir: Path, task_id: str) -> Path:
    return Path(bench_dir) / TASKS_DIR / f"{task_id}.json"


def _rounded(a: Any) -> list[Any]:
    return np.round(np.asarray(a, dtype=np.float64), GALLERY_DECIMALS).tolist()


def run_task(bench_dir: Path, task: dict[str, Any], config: Config, seed: int,
             methods: Sequence[str] | None = None) -> dict[str, Any]:
    """Match one task with every method and evaluate the top hypotheses against the ground truth.

    ``methods``: names of registered methods (default: all, in registration order).
    Returns the task's result (JSON-ready): per method the top-X means of precision, recall and F,
    the number of hypotheses, the seconds taken (retrieval included), the (tp, fp, fn) of the top
    hypotheses and the top hypothesis's merged poses (for the gallery).
    """
    from deformap.evaluation import top_x_means
    from deformap.io.map import read_map
    from deformap.methods import get_method, method_names
    from deformap.retrieval import retrieve

    specs = [get_method(name) for name in (method_names() if methods is None else methods)]

    query = read_map(Path(bench_dir) / task["query"])
    reference = read_map(Path(bench_dir) / task["reference"])
    if query.ground_truth is None or reference.ground_truth is None:
        raise InputError(f"task {task['id']}: both maps need ground truth for evaluation")
    started = time.perf_counter()
    retrieval = retrieve(query, reference, config)
    retrieval_s = time.perf_counter() - started
    depth = max(config.top_x)
    out_methods: dict[str, Any] = {}
    for spec in specs:
        name = spec.name
        t0 = time.perf_counter()
        hypotheses = list(spec.function(query, reference, retrieval, config))
        seconds = time.perf_counter() - t0 + retrieval_s
        qualities = [_quality(query, reference, h, config) for h in hypotheses[:depth]]
        entry: dict[str, Any] = {
            **top_x_means(qualities, config.top_x).to_dict(),
            "hypotheses": len(hypotheses),
            "seconds": seconds,
            "quality": [[q.tp, q.fp, q.fn] for q in qualities],
        }
        if hypotheses and hypotheses[0].merged_query is not None:
            top = hypotheses[0]
            entry["top"] = {
                "score": None if top.score is None else float(top.score),
                "merged_query": _rounded(top.merged_query),
                "merged_reference": _rounded(top.merged_reference),
                "correspondences": np.asarray(top.correspondences, dtype=np.int64).tolist(),
            }
        out_methods[name] = entry
    return {
        "id": task["id"],
        "task": task,
        "seed": seed,
        "config": config.to_dict(),
        "retrieval": {"seconds": retrieval_s, "correspondences": int(np.asarray(retrieval.pairs).reshape(-1, 2).shape[0]),
                      "seeds": int(np.asarray(retrieval.seeds).reshape(-1, 2).shape[0]),
                      "seed_precision": _seed_precision(query, reference, retrieval.seeds, config)},
        "methods": out_methods,
    }


def _quality(query: Any, reference: Any, h: Any, config: Config) -> Any:
    """A hypothesis's quality; one whose graph solve failed proposes nothing (every pair of G missed)."""
    from deformap.evaluation import Quality, evaluate_hypothesis, ground_truth_correspondences

    if h.merged_query is None or h.merged_reference is None:
        gt = ground_truth_correspondences(query.ground_truth, reference.ground_truth, config.match_radius_m)
        return Quality(tp=0, fp=0, fn=int((gt >= 0).sum()))
    return evaluate_hypothesis(query.ground_truth, reference.ground_truth, h.merged_query, h.merged_reference,
                               h.correspondences, config.match_radius_m)


def _seed_precision(query: Any, reference: Any, seeds: Any, config: Config) -> float | None:
    """Fraction of the seeds whose two poses are within D in ground truth (retrieval quality)."""
    from deformap.scoring import consistent

    pairs = np.asarray(seeds, dtype=np.int64).reshape(-1, 2)
    if pairs.shape[0] == 0:
        return None
    return float(consistent(query.ground_truth, reference.ground_truth, pairs, config.match_radius_m).mean())


def _run_and_write(bench_dir: str, task: dict[str, Any], config_dict: dict[str, Any], seed: int,
                   methods: tuple[str, ...]) -> str:
    """Worker entry: run one task and write its file atomically; returns the task id."""
    result = run_task(Path(bench_dir), task, Config.from_dict(config_dict), seed, methods)
    write_json(task_file(Path(bench_dir), task["id"]), result)
    return str(task["id"])


def finished(bench_dir: Path, task: dict[str, Any], config: Config, methods: Sequence[str]) -> bool:
    """Whether a complete result for exactly this task record and config is on disk."""
    path = task_file(bench_dir, task["id"])
    try:
        result = json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError, UnicodeDecodeError):
        return False
    return (
        isinstance(result, dict)
        and result.get("task") == task
        and result.get("config") == config.to_dict()
        and set(methods) <= set(result.get("methods", {}))
    )


@dataclass
class RunSummary:
    """What a run did: tasks computed now, tasks kept from an earlier run."""

    computed: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)


def run_benchmark(
    bench_dir: str | Path,
    jobs: int | None = None,
    resume: bool = False,
    on_start: Callable[[int, int], None] | None = None,
    on_done: Callable[[str], None] | None = None,
    methods: Sequence[str] | None = None,
) -> RunSummary:
    """Run every task of ``bench_dir/manifest.json`` not yet finished (with ``resume``) or all.

    Args:
        jobs: worker processes (default: the machine's cores); 1 runs in this process.
        on_start: called once with (tasks to compute, tasks kept).
        on_done: called with each task id as it completes.
        methods: names of registered methods (default: all, in registration order).
    """
    from deformap.methods import get_method, method_names

    methods = method_names() if methods is None else tuple(get_method(name).name for name in methods)
    bench = Path(bench_dir)
    manifest = load_manifest(bench)
    config = Config.from_dict(manifest.get("config", {}))
    seed = int(manifest.get("seed", 0))
    jobs = jobs or os.cpu_count() or 1
    if jobs < 1:
        raise InputError(f"--jobs must be at least 1, got {jobs}")
    summary = RunSummary()
    todo = []
    for task in manifest["tasks"]:
        if resume and finished(bench, task, config, methods):
            summary.skipped.append(task["id"])
        else:
            todo.append(task)
    if on_start is not None:
        on_start(len(todo), len(summary.skipped))
    if jobs == 1 or len(todo) <= 1:
        for task in todo:
            summary.computed.append(_run_and_write(str(bench), task, config.to_dict(), seed, methods))
            if on_done is not None:
                on_done(task["id"])
        return summary
    workers = min(jobs, len(todo))
    # Each worker's BLAS pool gets its share of the cores (1 thread each on a 2-core machine under
    # --jobs 2): otherwise every worker starts one thread per core and they oversubscribe.
    with ProcessPoolExecutor(max_workers=workers, initializer=worker_initializer,
                             initargs=(threads_per_worker(workers),)) as pool:
        pending = {pool.submit(_run_and_write, str(bench), t, config.to_dict(), seed, methods) for t in todo}
        try:
            while pending:
                done, pending = wait(pending, return_when=FIRST_EXCEPTION)
                for fut in done:
                    task_id = fut.result()  # re-raises a worker's exception
                    summary.computed.append(task_id)
                    if on_done is not None:
                        on_done(task_id)
        except BaseException:
            for fut in pending:
                fut.cancel()
            raise
    return summary


def load_results(bench_dir: str | Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The manifest and the task results of its tasks (in manifest order); missing ones raise."""
    bench = Path(bench_dir)
    manifest = load_manifest(bench)
    results = []
    missing = []
    for task in manifest["tasks"]:
        path = task_file(bench, task["id"])
        try:
            results.append(json.loads(path.read_text()))
        except FileNotFoundError:
            missing.append(task["id"])
    if missing:
        raise InputError(f"{bench}: {len(missing)} task result(s) missing, e.g. {missing[0]} (run with --run --resume)")
    return manifest, results
