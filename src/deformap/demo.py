"""The demo: every registered method on a few query/reference tasks drawn from the synthetic campus.

Task selection (a simple one; the paper's full protocol lives in :mod:`deformap.experiment`):
draw an ordered pair of different sessions and a query window of ``query_poses`` consecutive
poses; the poses of the other session that are *co-visible* with the window in ground truth
(closer than D and heading within ``COVISIBLE_HEADING_RAD``) locate its counterpart; the
reference window of ``reference_poses`` poses is placed around their median at a random offset.
A draw is kept when at least ``min_covisible`` query poses of the window have a co-visible pose
in the reference window. Both windows are cut with :meth:`Map.slice`, so each is in its own frame.
Every task is then judged by the task runner (:mod:`deformap.experiment.runner`), as in the
benchmark: retrieval once, each registered method on the same correspondences, the evaluation.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass
from typing import Any

import numpy as np

from deformap.geometry import se2
from deformap.config import Config
from deformap.experiment.runner import TaskInput, run_tasks
from deformap.scheduling import InlineExecutor
from deformap.experiment.summary import method_means
from deformap.maps import Map
from deformap.methods import method_names

COVISIBLE_HEADING_RAD = np.pi / 4
"""Two poses see the same place when closer than D and facing within 45° of each other."""


@dataclass(frozen=True)
class Task:
    """One query/reference pair cut from two sessions."""

    id: int
    query: Map
    reference: Map
    covisible_query_poses: int

    def describe(self) -> dict[str, Any]:
        def side(m: Map) -> dict[str, Any]:
            return {"session": m.metadata.get("parent"), "start": m.metadata.get("start"),
                    "stop": m.metadata.get("stop"), "poses": len(m), "length_m": round(m.length_m(), 1)}

        return {"id": self.id, "query": side(self.query), "reference": side(self.reference),
                "covisible_query_poses": self.covisible_query_poses}


def covisible(query_gt: np.ndarray, reference_gt: np.ndarray, radius_m: float) -> np.ndarray:
    """(Q, R) boolean: query pose i and reference pose j see the same place in ground truth."""
    d = np.linalg.norm(query_gt[:, None, :2] - reference_gt[None, :, :2], axis=2)
    dh = np.abs(se2.wrap_angle(query_gt[:, None, 2] - reference_gt[None, :, 2]))
    return (d < radius_m) & (dh < COVISIBLE_HEADING_RAD)


def select_tasks(sessions: dict[str, Map], count: int, seed: int, config: Config, *, query_poses: int = 400,
                 reference_poses: int = 500, min_covisible: int = 100, max_draws: int = 2000) -> list[Task]:
    """Draw ``count`` tasks (see the module docstring); deterministic for a given ``seed``."""
    rng = np.random.default_rng(seed)
    names = sorted(sessions)
    pairs = [(a, b) for a in names for b in names if a != b]
    tasks: list[Task] = []
    for _ in range(max_draws):
        if len(tasks) == count:
            break
        qn, rn = pairs[rng.integers(len(pairs))]
        qm, rm = sessions[qn], sessions[rn]
        if len(qm) < query_poses or len(rm) < 2 or qm.ground_truth is None or rm.ground_truth is None:
            continue
        q0 = int(rng.integers(0, len(qm) - query_poses + 1))
        seen = covisible(qm.ground_truth[q0 : q0 + query_poses], rm.ground_truth, config.match_radius_m)
        hits = np.flatnonzero(seen.any(axis=0))
        if hits.size == 0:
            continue
        size = min(reference_poses, len(rm))
        centre = int(np.median(hits))
        r0 = int(np.clip(centre - rng.integers(size // 4, 3 * size // 4 + 1), 0, len(rm) - size))
        inside = seen[:, r0 : r0 + size].any(axis=1)
        if int(inside.sum()) < min_covisible:
            continue
        tasks.append(Task(
            id=len(tasks),
            query=qm.slice(q0, q0 + query_poses, name=f"{qn}[{q0}:{q0 + query_poses}]"),
            reference=rm.slice(r0, r0 + size, name=f"{rn}[{r0}:{r0 + size}]"),
            covisible_query_poses=int(inside.sum()),
        ))
    return tasks


def task_input(task: Task, config: Config, methods: Sequence[str] | None = None) -> TaskInput:
    """A demo task as the task runner's input (default: every registered method)."""
    return TaskInput(id=str(task.id), query=task.query, reference=task.reference, config=config,
                     methods=method_names() if methods is None else tuple(methods), record=task.describe())


def run_demo(tasks: Sequence[Task], config: Config,
             on_task: Callable[[Task, dict[str, Any]], None] | None = None,
             executor: Executor | None = None) -> dict[str, Any]:
    """Judge every task with every registered method (the task runner, in this process unless an
    ``executor`` is given); the ``results.json`` payload (less config and seed).

    ``on_task(task, result)`` is called as each task completes, with the runner's task record.
    """
    names = method_names()
    by_id = {str(t.id): t for t in tasks}
    results: dict[str, dict[str, Any]] = {}
    for result in run_tasks((task_input(t, config, names) for t in tasks), executor or InlineExecutor(), in_flight=1):
        results[result["id"]] = result
        if on_task is not None:
            on_task(by_id[result["id"]], result)
    ordered = [results[str(t.id)] for t in tasks]
    described = [{**r["task"], "correspondences": r["retrieval"]["correspondences"],
                  "seed_precision": r["retrieval"]["seed_precision"],
                  "f_measure_at_1": {n: r["methods"][n]["f_measure"][str(config.top_x[0])] for n in names}}
                 for r in ordered]
    return {"tasks": described, "methods": method_means(ordered, names)}
