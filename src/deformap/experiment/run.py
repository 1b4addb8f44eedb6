"""Running the benchmark: every task of a manifest with every method, one result file per task.

Each task (one query/reference pair in one scenario) is judged by the task runner
(:func:`deformap.experiment.runner.judge_task`: each registered method, or those asked for, on
one retrieval per front-end); its result is written atomically to ``DIR/tasks/<id>.json`` as soon
as the task completes, so a run stopped at any point (killed, interrupted, an exception) leaves
only complete task files. ``resume=True`` keeps every task file whose task record and config
equal the manifest's and computes only what it lacks: a task file holding some of the methods
asked for gets the missing ones added (its other methods' entries kept), so ``--methods X
--resume`` adds X to a finished run without recomputing the rest. Tasks run on any
``concurrent.futures.Executor`` (default: a process pool of ``jobs`` workers, or this process for
one job); each receives its maps in memory and the result files are written here.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from deformap.atomic import write_json
from deformap.config import Config
from deformap.errors import InputError
from deformap.experiment.build import load_manifest
from deformap.experiment.runner import TaskInput, run_tasks
from deformap.scheduling import InlineExecutor, process_executor, stop_workers

TASKS_DIR = "tasks"


def task_file(bench_dir: Path, task_id: str) -> Path:
    return Path(bench_dir) / TASKS_DIR / f"{task_id}.json"


def task_input(bench_dir: Path, task: dict[str, Any], config: Config, seed: int,
               methods: Sequence[str]) -> TaskInput:
    """A manifest task as a self-contained runner input (its two maps loaded from ``bench_dir``)."""
    from deformap.experiment.provenance import check_task_maps
    from deformap.io.map import read_map

    query, reference = read_map(Path(bench_dir) / task["query"]), read_map(Path(bench_dir) / task["reference"])
    check_task_maps(bench_dir, task, query, reference)
    return TaskInput(id=str(task["id"]), query=query, reference=reference, config=config,
                     methods=tuple(methods), record=task, seed=seed)


def stored_result(bench_dir: Path, task: dict[str, Any], config: Config,
                  seed: int | None = None) -> dict[str, Any] | None:
    """The task's result on disk if it was computed for exactly this task record (with its maps'
    content hashes, see :mod:`deformap.experiment.provenance`), config and seed."""
    path = task_file(bench_dir, task["id"])
    try:
        result = json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError, UnicodeDecodeError):
        return None
    if (isinstance(result, dict) and result.get("task") == task and result.get("config") == config.to_dict()
            and (seed is None or result.get("seed") == seed) and isinstance(result.get("methods"), dict)):
        return result
    return None


def finished(bench_dir: Path, task: dict[str, Any], config: Config, methods: Sequence[str],
             seed: int | None = None) -> bool:
    """Whether a complete result for exactly this task record, config and seed is on disk."""
    result = stored_result(bench_dir, task, config, seed)
    return result is not None and set(methods) <= set(result["methods"])


def merge_results(old: dict[str, Any], new: dict[str, Any]) -> dict[str, Any]:
    """A task result holding ``old``'s methods and ``new``'s (new ones win; registration order).

    Per-method and per-front-end dicts (``methods``, ``front_ends`` and each dict-valued
    diagnostic such as ``oracle`` or ``loss``) are merged key by key; other diagnostics (the
    ceilings, which do not depend on the methods) take the new value; ``retrieval`` (the configured
    front-end's summary) keeps the old one when the new run did not use that front-end."""
    from deformap.methods import method_names

    order = {m: i for i, m in enumerate(method_names())}
    merged = {**old, **new}
    methods = {**old.get("methods", {}), **new.get("methods", {})}
    merged["methods"] = dict(sorted(methods.items(), key=lambda kv: order.get(kv[0], len(order))))
    merged["front_ends"] = {**old.get("front_ends", {}), **new.get("front_ends", {})}
    primary = old.get("retrieval")
    if primary and primary not in new.get("front_ends", {}).values():
        merged["retrieval"] = primary
    diagnostics = dict(old.get("diagnostics", {}))
    for key, value in new.get("diagnostics", {}).items():
        before = diagnostics.get(key)
        diagnostics[key] = {**before, **value} if isinstance(before, dict) and isinstance(value, dict) else value
    merged["diagnostics"] = diagnostics
    return merged


class RunInterrupted(KeyboardInterrupt):
    """A benchmark run stopped by Ctrl-C; ``summary`` says what was computed and kept. Its message
    is the one line the CLI prints: how many task files are kept and how to resume."""

    def __init__(self, bench_dir: Path, summary: RunSummary) -> None:
        self.summary = summary
        kept = len(summary.computed) + len(summary.skipped)
        super().__init__(f"{kept} finished task file(s) kept in {Path(bench_dir) / TASKS_DIR} "
                         f"({len(summary.computed)} computed in this run); resume with "
                         f"`deformap bench --run {bench_dir} --resume`")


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
    executor: Executor | None = None,
) -> RunSummary:
    """Run every task of ``bench_dir/manifest.json`` not yet finished (with ``resume``) or all.

    Args:
        jobs: worker processes of the default executor (default: the machine's cores); 1 runs in
            this process. Ignored when ``executor`` is given.
        on_start: called once with (tasks to compute, tasks kept).
        on_done: called with each task id as it completes.
        methods: names of registered methods (default: all, in registration order).
        executor: any ``concurrent.futures.Executor`` to run the tasks on (its lifetime is the
            caller's); default: :func:`deformap.scheduling.process_executor`.
    """
    from deformap.methods import get_method, method_names

    methods = method_names() if methods is None else tuple(get_method(name).name for name in methods)
    bench = Path(bench_dir)
    manifest = load_manifest(bench)
    config = Config.from_dict(manifest.get("config", {}))
    seed = int(manifest.get("seed", 0))
    if jobs is not None and jobs < 1:
        raise InputError(f"--jobs must be at least 1, got {jobs}")
    summary = RunSummary()
    todo: list[tuple[dict[str, Any], tuple[str, ...], dict[str, Any] | None]] = []
    for task in manifest["tasks"]:
        stored = stored_result(bench, task, config, seed) if resume else None
        missing = tuple(m for m in methods if stored is None or m not in stored["methods"])
        if not missing:
            summary.skipped.append(task["id"])
        else:
            todo.append((task, missing, stored))
    if on_start is not None:
        on_start(len(todo), len(summary.skipped))
    if not todo:
        return summary
    kept = {str(task["id"]): stored for task, _, stored in todo if stored is not None}

    def inputs() -> Iterator[TaskInput]:
        for task, missing, _ in todo:  # loaded as they are submitted, a few ahead of the workers
            yield task_input(bench, task, config, seed, missing)

    own = executor is None
    pool = process_executor(jobs, len(todo)) if executor is None else executor
    # One task ahead per worker keeps the workers busy; in this process, each result is written
    # before the next task starts.
    in_flight = 1 if isinstance(pool, InlineExecutor) else 2 * (jobs or os.cpu_count() or 1)

    def keep(result: dict[str, Any]) -> None:
        if result["id"] in kept:  # --resume with methods added: keep the others' entries
            result = merge_results(kept.pop(result["id"]), result)
        write_json(task_file(bench, result["id"]), result)
        summary.computed.append(result["id"])
        if on_done is not None:
            on_done(result["id"])

    try:
        for result in run_tasks(inputs(), pool, in_flight=in_flight):
            keep(result)
    except KeyboardInterrupt as exc:
        # Ctrl-C: queued tasks are cancelled and running ones stopped (not waited for); every
        # task that had finished is written, so --resume starts from there.
        if own:
            stop_workers(pool)
        for result in getattr(exc, "finished", []):
            keep(result)
        raise RunInterrupted(bench, summary) from None
    finally:
        if own:
            pool.shutdown(wait=True, cancel_futures=True)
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
            result = json.loads(path.read_text())
        except FileNotFoundError:
            missing.append(task["id"])
            continue
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise InputError(f"{path}: not a task result (not JSON: {exc}); recompute it with "
                             f"`deformap bench --run {bench} --resume`") from None
        if not isinstance(result, dict) or not isinstance(result.get("methods"), dict):
            raise InputError(f"{path}: not a task result (field 'methods' missing); recompute it with "
                             f"`deformap bench --run {bench} --resume`")
        results.append(result)
    if missing:
        raise InputError(f"{bench}: {len(missing)} task result(s) missing, e.g. {missing[0]} (run with --run --resume)")
    return manifest, results
