"""The demo: every registered method on a few query/reference tasks drawn from the synthetic campus.

Task selection (a simple one; the paper's full protocol lives in :mod:`deformap.experiment`):
draw an ordered pair of different sessions and a query window of ``query_poses`` consecutive
poses; the poses of the other session that are *co-visible* with the window in ground truth
(closer than D and heading within ``COVISIBLE_HEADING_RAD``) locate its counterpart; the
reference window of ``reference_poses`` poses is placed around their median at a random offset.
A draw is kept when at least ``min_covisible`` query poses of the window have a co-visible pose
in the reference window. Both windows are cut with :meth:`Map.slice`, so each is in its own frame.
Every task then runs retrieval once and each registered method on the same correspondences.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from deformap import se2
from deformap.assessment import ranked_qualities
from deformap.config import Config
from deformap.evaluation import TopXSummary, mean_summaries, top_x_means
from deformap.maps import Map
from deformap.methods import RankedHypotheses, method_names, run_method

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


@dataclass
class MethodTally:
    """Per-method results accumulated over tasks."""

    summaries: list[TopXSummary] = field(default_factory=list)
    hypotheses: list[int] = field(default_factory=list)
    seconds: list[float] = field(default_factory=list)
    solves: list[int] = field(default_factory=list)
    solve_seconds: list[float] = field(default_factory=list)
    failed: list[int] = field(default_factory=list)

    def add(self, summary: TopXSummary, ranked: RankedHypotheses, seconds: float) -> None:
        self.summaries.append(summary)
        self.hypotheses.append(len(ranked))
        self.seconds.append(seconds)
        self.solves.append(ranked.solves)
        self.solve_seconds.append(ranked.solve_seconds)
        self.failed.append(ranked.failed)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = mean_summaries(self.summaries).to_dict() if self.summaries else {}
        solves = int(np.sum(self.solves))
        out.update({
            "hypotheses_per_task": float(np.mean(self.hypotheses)) if self.hypotheses else 0.0,
            "seconds_per_task": float(np.mean(self.seconds)) if self.seconds else 0.0,
            "solves_per_task": float(np.mean(self.solves)) if self.solves else 0.0,
            "seconds_per_solve": float(np.sum(self.solve_seconds) / solves) if solves else 0.0,
            "failed_per_task": float(np.mean(self.failed)) if self.failed else 0.0,
        })
        return out


@dataclass(frozen=True)
class TaskOutcome:
    """One task's retrieval and each method's ranked hypotheses."""

    task: Task
    retrieval: Any
    ranked: dict[str, RankedHypotheses]
    summaries: dict[str, TopXSummary]
    seed_precision: float


def run_task(task: Task, config: Config, methods: Sequence[str] | None = None) -> tuple[TaskOutcome, dict[str, float]]:
    """Retrieval once, then each method (default: every registered one) on the same
    correspondences; returns seconds per method (retrieval time included in each, as each method
    needs it)."""
    from deformap.retrieval import retrieve

    start = time.perf_counter()
    retrieval = retrieve(task.query, task.reference, config)
    retrieval_seconds = time.perf_counter() - start
    ranked, summaries, seconds = {}, {}, {}
    for name in method_names() if methods is None else methods:
        t0 = time.perf_counter()
        ranked[name] = run_method(name, task.query, task.reference, retrieval, config)
        seconds[name] = retrieval_seconds + time.perf_counter() - t0
        summaries[name] = top_x_means(ranked_qualities(task.query, task.reference, ranked[name], config), config.top_x)
    seeds = np.asarray(retrieval.seeds, dtype=np.int64).reshape(-1, 2)
    if seeds.shape[0]:
        qg, rg = task.query.ground_truth, task.reference.ground_truth
        d = np.linalg.norm(qg[seeds[:, 0], :2] - rg[seeds[:, 1], :2], axis=1)
        seed_precision = float(np.mean(d < config.match_radius_m))
    else:
        seed_precision = 0.0
    return TaskOutcome(task, retrieval, ranked, summaries, seed_precision), seconds


def results_table(methods: dict[str, dict[str, Any]], top_x: Sequence[int]) -> str:
    """The paper-style Markdown table: P, R and F at each X, one row per method."""
    xs = [str(x) for x in top_x]
    head = ["method"] + [f"{m}@{x}" for m in ("P", "R", "F") for x in xs] + ["hyp/task", "s/task"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, r in methods.items():
        cells = [name] + [f"{r[key][x]:.2f}" for key in ("precision", "recall", "f_measure") for x in xs]
        cells += [f"{r['hypotheses_per_task']:.0f}", f"{r['seconds_per_task']:.2f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def run_demo(tasks: Sequence[Task], config: Config,
             on_task: Callable[[TaskOutcome], None] | None = None) -> dict[str, Any]:
    """Run every registered method on every task; the ``results.json`` payload (less config and seed)."""
    names = method_names()
    tallies = {name: MethodTally() for name in names}
    described = []
    for task in tasks:
        outcome, seconds = run_task(task, config, names)
        for name in names:
            tallies[name].add(outcome.summaries[name], outcome.ranked[name], seconds[name])
        described.append({**task.describe(), "correspondences": int(len(outcome.retrieval.pairs)),
                          "seed_precision": outcome.seed_precision,
                          "f_measure_at_1": {n: outcome.summaries[n].f_measure[config.top_x[0]] for n in names}})
        if on_task is not None:
            on_task(outcome)
    return {"tasks": described, "methods": {name: t.to_dict() for name, t in tallies.items()}}
