"""The state one method run shares between its steps, for any method that grows hypotheses
from rigid seeds: the checked correspondences, the hypotheses made so far, what each has tried,
and the merged pose graph (built on first use).

The paper's methods (:mod:`deformap.methods.paper`) are written on it; a new method may reuse it
or keep its own state. The rules it applies (seed, next constraint, child) are those of
:mod:`deformap.hypotheses`; docs/design.md describes them.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from deformap.config import Config
from deformap.errors import InputError
from deformap.hypotheses import (
    CorrespondenceSet,
    Hypothesis,
    child,
    child_constraints,
    child_from_outcome,
    next_constraint,
    rigid_seed,
)
from deformap.maps import Map
from deformap.methods.result import RankedHypotheses
from deformap.posegraph import MergedPoseGraph


class CheckedCorrespondences:
    """The image correspondences C and the first ``config.retrieval.seeds`` seeds, checked against the maps.

    Attributes:
        pairs: (n, 2) int64 (query index, reference index), sorted by ``distances``.
        distances: (n,) descriptor L2 distances, ascending.
        seeds: (k, 2) int64, k <= ``config.retrieval.seeds``.
        seed_distances: (k,) their descriptor distances.
    """

    def __init__(self, retrieval: CorrespondenceSet, query: Map, reference: Map, config: Config) -> None:
        pairs = np.asarray(retrieval.pairs, dtype=np.int64).reshape(-1, 2)
        distances = np.asarray(retrieval.distances, dtype=np.float64).reshape(-1)
        seeds = np.asarray(retrieval.seeds, dtype=np.int64).reshape(-1, 2)[: config.retrieval.seeds]
        seed_distances = np.asarray(retrieval.seed_distances, dtype=np.float64).reshape(-1)[: config.retrieval.seeds]
        if distances.shape[0] != pairs.shape[0]:
            raise InputError(f"retrieval: {pairs.shape[0]} pairs but {distances.shape[0]} distances")
        if seed_distances.shape[0] != seeds.shape[0]:
            raise InputError(f"retrieval: {seeds.shape[0]} seeds but {seed_distances.shape[0]} seed distances")
        for name, p in (("pairs", pairs), ("seeds", seeds)):
            if p.size and (p.min() < 0 or p[:, 0].max() >= len(query) or p[:, 1].max() >= len(reference)):
                raise InputError(f"retrieval: {name} index out of range for maps of {len(query)} query "
                                 f"and {len(reference)} reference poses")
        self.pairs, self.distances = pairs, distances
        self.seeds, self.seed_distances = seeds, seed_distances


class MethodRun:
    """State of one run: the hypotheses made so far, what each has tried, the shared graph."""

    def __init__(self, query: Map, reference: Map, retrieval: CorrespondenceSet, config: Config) -> None:
        self.started = time.perf_counter()
        self.query, self.reference, self.config = query, reference, config
        self.correspondences = CheckedCorrespondences(retrieval, query, reference, config)
        self.hypotheses: list[Hypothesis] = []
        self.tried: dict[int, NDArray[np.bool_]] = {}
        self.exhausted: set[int] = set()
        self.exhausted_events = 0
        self._graph: MergedPoseGraph | None = None
        # A seed's rigid alignment as gtsam Values, built once per seed and kept here rather than
        # on the (frozen) seed hypothesis.
        self._seed_values: dict[int, object] = {}

    @property
    def graph(self) -> MergedPoseGraph:
        # Built on first use: naive never solves, so it never pays for the graph.
        if self._graph is None:
            self._graph = MergedPoseGraph(self.query, self.reference, self.config)
        return self._graph

    def make_seeds(self) -> list[Hypothesis]:
        """The rigid seed hypotheses, one per seed pair, appended to :attr:`hypotheses`."""
        c = self.correspondences
        seeds = [
            rigid_seed(len(self.hypotheses) + i, self.query, self.reference, tuple(s), d, c.pairs, self.config)
            for i, (s, d) in enumerate(zip(c.seeds.tolist(), c.seed_distances.tolist()))
        ]
        self.hypotheses.extend(seeds)
        return seeds

    def candidate(self, h: Hypothesis) -> int | None:
        """The next constraint of ``h`` (index into C), or None when it has none left."""
        if not h.ok or h.index in self.exhausted:
            return None
        pairs = self.correspondences.pairs
        tried = self.tried.setdefault(h.index, np.zeros(pairs.shape[0], dtype=bool))
        constraint = next_constraint(h, pairs, self.correspondences.distances, tried, len(self.reference),
                                     self.config)
        if constraint is None:
            self.exhausted.add(h.index)
            self.exhausted_events += 1
        return constraint

    def _start_values(self, h: Hypothesis):  # noqa: ANN202 - the graph's solver values
        """The values ``h``'s children are solved from: its own solution, or for a seed its rigid
        alignment, built once per seed."""
        if h.values is not None:
            return h.values
        initial = self._seed_values.get(h.index)
        if initial is None:
            initial = self.graph.values_from_poses(h.merged_query, h.merged_reference)
            self._seed_values[h.index] = initial
        return initial

    def expand(self, h: Hypothesis, constraint: int) -> Hypothesis:
        """Make ``h``'s child with constraint ``constraint`` (an index into C), marked tried from ``h``."""
        self.tried[h.index][constraint] = True
        initial = self._start_values(h)
        pairs = self.correspondences.pairs
        offspring = child(len(self.hypotheses), h, tuple(pairs[constraint].tolist()), self.graph, initial,
                          pairs, self.config)
        self.hypotheses.append(offspring)
        return offspring

    def expand_many(self, expansions: Sequence[tuple[Hypothesis, int]]) -> list[Hypothesis]:
        """The children of several (hypothesis, constraint) expansions, made as :meth:`expand`
        would make them one after the other (same indices, same hypotheses), with their graph
        solves run as one batch (:meth:`MergedPoseGraph.solve_many`)."""
        pairs = self.correspondences.pairs
        jobs, added = [], []
        for h, constraint in expansions:
            self.tried[h.index][constraint] = True
            initial = self._start_values(h)
            pair = tuple(pairs[constraint].tolist())
            added.append(pair)
            jobs.append((child_constraints(h, pair), initial))
        outcomes = self.graph.solve_many(jobs) if jobs else []
        children = []
        for (h, _), pair, (constraints, _), outcome in zip(expansions, added, jobs, outcomes):
            offspring = child_from_outcome(len(self.hypotheses), h, pair, constraints, outcome, self.graph, pairs,
                                           self.config)
            self.hypotheses.append(offspring)
            children.append(offspring)
        return children

    def result(self, method: str, ranked: Sequence[Hypothesis]) -> RankedHypotheses:
        """The run's output under ``method``'s name, with its solver counters and wall time."""
        graph = self._graph
        return RankedHypotheses(
            method=method, hypotheses=tuple(ranked),
            solves=graph.solves if graph else 0, solve_seconds=graph.solve_seconds if graph else 0.0,
            seconds=time.perf_counter() - self.started, exhausted=self.exhausted_events,
        )


def rank_by_score(hypotheses: Sequence[Hypothesis]) -> list[Hypothesis]:
    """Score descending, failed last, ties by creation order."""
    return sorted(hypotheses, key=Hypothesis.rank_key)
