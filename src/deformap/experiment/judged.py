"""The task records of the benchmark runner: what one task needs (:class:`TaskInput`) and its live
outcome before it is written as JSON (:class:`JudgedTask`), which the per-task diagnostics read.

A module of its own so that the runner (:mod:`deformap.experiment.runner`), the diagnostics
registry (:mod:`deformap.experiment.diagnostics`) and the accuracy diagnostics
(:mod:`deformap.experiment.accuracy`) all import it and none of them imports another upward.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from deformap.config import Config
from deformap.evaluation import Quality
from deformap.maps import Map
from deformap.methods import RankedHypotheses
from deformap.retrieval import RetrievalResult


@dataclass(frozen=True)
class TaskInput:
    """Everything one task needs, self-contained and picklable.

    Attributes:
        id: the task's id (its result file is named after it).
        query, reference: the two maps; both need ground truth.
        config: the parameters (``top_x``, ``match_radius_m``, retrieval and method settings).
        methods: names of registered methods, in the order their results are listed.
        record: the task's description, echoed as the result's ``task`` (JSON-ready).
        seed: the seed the task was built with (recorded, not used).
    """

    id: str
    query: Map
    reference: Map
    config: Config
    methods: tuple[str, ...]
    record: Mapping[str, Any] = field(default_factory=dict)
    seed: int | None = None


@dataclass(frozen=True)
class JudgedTask:
    """A task's live outcome, before it is written as JSON: what diagnostics read.

    Attributes:
        input: the task.
        retrievals: retrieval result per front-end name, in the order they were run.
        retrieval_seconds: seconds per front-end (its search, plus its index fit unless a task
            before reused the reference map's index).
        ranked: each method's ranked hypotheses.
        method_seconds: each method's seconds (its retrieval not included).
        qualities: each method's top ``max(config.top_x)`` hypotheses judged against ground truth.
        method_cpu_seconds: each method's process CPU seconds (one core; retrieval not included),
            which a loaded machine inflates far less than wall time.
    """

    input: TaskInput
    retrievals: dict[str, RetrievalResult]
    retrieval_seconds: dict[str, float]
    ranked: dict[str, RankedHypotheses]
    method_seconds: dict[str, float]
    qualities: dict[str, list[Quality]]
    method_cpu_seconds: dict[str, float] = field(default_factory=dict)
