"""The task runner: one function judges one task, and any ``concurrent.futures.Executor`` runs many.

A task is a query map and a reference map, both with ground truth, plus the config and the
methods to compare. :func:`judge_task` runs each method through the one pipeline
(:func:`deformap.matching.match`: retrieval once per distinct front-end the methods need, each
reference map's index fitted once per process and reused by later tasks with the same reference
descriptors, :data:`INDEX_CACHE`), the evaluation at every X of ``config.top_x``, the seed precision, the per-task
diagnostics (:mod:`deformap.experiment.diagnostics`) and the timings, and returns one JSON-ready
record. ``deformap demo`` and ``deformap bench --run`` both use it.

:func:`run_tasks` feeds :class:`TaskInput` records to an executor and yields each task's record as
it completes. The inputs are self-contained (the maps themselves, not file names) and picklable,
so a process pool (the default for more than one job), a thread pool, a distributed engine's
``Executor`` or :class:`~deformap.scheduling.InlineExecutor` (this process, in order) can run them unchanged. Methods
are named in the input and looked up in the worker's registry: a method registered at run time
(outside ``deformap.methods``) reaches worker processes only when they are forked.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import Executor, Future
from typing import Any

import numpy as np

from deformap.assessment import ranked_qualities
from deformap.config import Config
from deformap.errors import InputError
from deformap.evaluation import Quality, top_x_means
from deformap.maps import Map
from deformap.matching import match
from deformap.methods import RankedHypotheses
from deformap.methods.registry import configured_front_end
from deformap.experiment import accuracy, own_ceilings  # noqa: F401  (register the diagnostics of where accuracy is lost)
from deformap.experiment.diagnostics import compute_diagnostics
from deformap.experiment.judged import JudgedTask, TaskInput
from deformap.retrieval import RetrievalResult, ground_truth_precision
from deformap.retrieval.cache import IndexCache

GALLERY_DECIMALS = 2
"""Merged poses of a method's top hypothesis are kept to the centimetre (they are drawn, not reused)."""


INDEX_CACHE = IndexCache(capacity=4)
"""This process's fitted retrieval indexes: tasks whose reference maps have equal descriptors
(the two scenarios of a session pair) and equal configs share one build per front-end."""


def seed_precision(query: Map, reference: Map, retrieval: RetrievalResult, config: Config) -> float | None:
    """Fraction of the seeds whose two poses are within D in ground truth (the retrieval's quality);
    0.0 without seeds, None without ground truth (:func:`deformap.retrieval.ground_truth_precision`)."""
    return ground_truth_precision(query.ground_truth, reference.ground_truth, retrieval.seeds, config.match_radius_m)


def _rounded(a: Any) -> list[Any]:
    return np.round(np.asarray(a, dtype=np.float64), GALLERY_DECIMALS).tolist()


def _retrieval_summary(query: Map, reference: Map, retrieval: RetrievalResult, seconds: float,
                       config: Config) -> dict[str, Any]:
    return {"seconds": seconds, "correspondences": int(retrieval.pairs.shape[0]),
            "seeds": int(retrieval.seeds.shape[0]),
            "seed_precision": seed_precision(query, reference, retrieval, config)}


def _method_entry(ranked: RankedHypotheses, qualities: list[Quality], seconds: float, front_end: str,
                  config: Config) -> dict[str, Any]:
    entry: dict[str, Any] = {
        **top_x_means(qualities, config.top_x).to_dict(),
        "hypotheses": len(ranked),
        "seconds": seconds,
        "quality": [[q.tp, q.fp, q.fn] for q in qualities],
        "front_end": front_end,
        "solves": ranked.solves,
        "solve_seconds": ranked.solve_seconds,
        "failed": ranked.failed,
        "exhausted": ranked.exhausted,
        "origins": dict(sorted(Counter(h.origin for h in ranked).items())),
    }
    if len(ranked) and ranked[0].merged_query is not None:
        top = ranked[0]
        entry["top"] = {
            "score": None if top.score is None else float(top.score),
            "merged_query": _rounded(top.merged_query),
            "merged_reference": _rounded(top.merged_reference),
            "correspondences": np.asarray(top.correspondences, dtype=np.int64).tolist(),
            "constraints": np.asarray(top.constraints, dtype=np.int64).reshape(-1, 2).tolist(),
        }
    return entry


def judge(task: TaskInput) -> JudgedTask:
    """Retrieval once per front-end, each method, the evaluation of its top hypotheses."""
    query, reference, config = task.query, task.reference, task.config
    if query.ground_truth is None or reference.ground_truth is None:
        raise InputError(f"task {task.id}: both maps need ground truth for evaluation")
    retrievals: dict[str, RetrievalResult] = {}
    retrieval_seconds: dict[str, float] = {}
    depth = max(config.top_x)
    ranked: dict[str, RankedHypotheses] = {}
    method_seconds: dict[str, float] = {}
    method_cpu_seconds: dict[str, float] = {}
    qualities: dict[str, list[Quality]] = {}
    for name in task.methods:
        outcome = match(query, reference, name, config, cache=INDEX_CACHE, retrievals=retrievals)
        retrieval_seconds.setdefault(outcome.front_end, outcome.retrieval_seconds)
        ranked[name] = outcome.ranked
        method_seconds[name] = outcome.method_seconds
        method_cpu_seconds[name] = outcome.method_cpu_seconds
        qualities[name] = ranked_qualities(query, reference, outcome.ranked[:depth], config)
    return JudgedTask(task, retrievals, retrieval_seconds, ranked, method_seconds, qualities, method_cpu_seconds)


def task_record(judged: JudgedTask) -> dict[str, Any]:
    """A judged task as its JSON-ready result (see :func:`judge_task`)."""
    task, config = judged.input, judged.input.config
    front_ends = {name: _retrieval_summary(task.query, task.reference, r, judged.retrieval_seconds[name], config)
                  for name, r in judged.retrievals.items()}
    methods = {}
    for name, ranked in judged.ranked.items():
        front_end = ranked.front_end
        seconds = judged.method_seconds[name] + judged.retrieval_seconds[front_end]
        methods[name] = _method_entry(ranked, judged.qualities[name], seconds, front_end, config)
        if name in judged.method_cpu_seconds:
            methods[name]["method_cpu_seconds"] = judged.method_cpu_seconds[name]
    primary = configured_front_end(config)
    return {
        "id": task.id,
        "task": dict(task.record),
        "seed": task.seed,
        "config": config.to_dict(),
        "retrieval": front_ends.get(primary) or next(iter(front_ends.values()), {}),
        "front_ends": front_ends,
        "methods": methods,
        "diagnostics": compute_diagnostics(judged),
    }


def judge_task(task: TaskInput) -> dict[str, Any]:
    """Judge one task (see the module docstring); its JSON-ready result.

    Keys: ``id``, ``task`` (the input's record), ``seed``, ``config``, ``retrieval`` (seconds,
    correspondences, seeds and seed precision of the configured front-end, or of the first one run
    when no method uses it), ``front_ends`` (the same per front-end run), ``methods`` (per method:
    P, R and F at each X of ``config.top_x``, hypotheses, seconds with its front-end's retrieval
    included, ``method_cpu_seconds`` (the method alone, process CPU time), the (tp, fp, fn) of its top
    hypotheses, its front-end, solver counters, ``origins`` (how many of its ranked hypotheses have
    each origin, e.g. pcm's ``"greedy clique"`` when its work cap was hit), and its top
    hypothesis's merged poses) and ``diagnostics``.
    """
    return task_record(judge(task))


def run_tasks(tasks: Iterable[TaskInput], executor: Executor, in_flight: int = 4,
              judge_fn: Callable[[TaskInput], dict[str, Any]] = judge_task) -> Iterator[dict[str, Any]]:
    """Judge every task on ``executor``; yields each result as it completes (not in input order).

    At most ``in_flight`` tasks are submitted ahead (``tasks`` may be a generator that loads maps
    lazily, so memory stays bounded). A task's exception cancels the tasks not yet started and is
    raised here; the executor's lifetime is the caller's.
    """
    if in_flight < 1:
        raise ValueError(f"in_flight must be at least 1, got {in_flight}")
    from functools import partial

    from deformap.scheduling import call_reporting_errors, wait_first

    source = iter(tasks)
    pending: set[Future[dict[str, Any]]] = set()
    call = partial(call_reporting_errors, judge_fn)
    try:
        for task in source:
            pending.add(executor.submit(call, task))
            while len(pending) >= in_flight:
                done, pending = wait_first(pending)
                for future in done:
                    yield future.result()  # re-raises a worker's exception
        while pending:
            done, pending = wait_first(pending)
            for future in done:
                yield future.result()
    except KeyboardInterrupt:
        for future in pending:
            future.cancel()
        # results that completed while the interrupt arrived are not lost: the caller keeps them
        finished = [f.result() for f in pending if f.done() and not f.cancelled() and f.exception() is None]
        raise TasksInterrupted(finished) from None
    finally:
        for future in pending:
            future.cancel()


class TasksInterrupted(KeyboardInterrupt):
    """Ctrl-C during :func:`run_tasks`; ``finished`` holds the results that had completed but not
    been yielded yet (the caller writes them before stopping)."""

    def __init__(self, finished: list[dict[str, Any]]) -> None:
        super().__init__(f"{len(finished)} completed result(s) not yet handed over")
        self.finished = finished
