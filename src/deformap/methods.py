"""The three map-matching methods of the paper (SPEC section 4): ``naive``, ``single``, ``multiple``.

Each is a function of (query map, reference map, retrieval result, config) returning the ranked
hypotheses (a :class:`RankedHypotheses`, which behaves as a sequence of :class:`Hypothesis`, best
first, and carries the solver counters).

- naive: the K rigid seeds ranked by their seed pair's L2 distance (ascending).
- single: each seed makes one child (one new constraint, solve, score); the K children ranked by
  score. A seed left with no candidate constraint stands in for its child, as is.
- multiple: the K seeds, then M times: the best K' hypotheses generated so far (all generations,
  seeds included) each make one child; all K + K'M hypotheses ranked by score. A hypothesis with
  no candidate left is passed over and the next best takes its turn, so the count stays K + K'M
  while any hypothesis can still make a child.

Ranking ties go to creation order; hypotheses whose solve failed are kept, ranked last, with
their reason. Every method scores with :func:`deformap.hypotheses.score_merged`, i.e. with
:mod:`deformap.scoring`, the evaluation's own notion of consistency.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from enum import Enum

import numpy as np
from numpy.typing import NDArray

from deformap.config import Config
from deformap.errors import InputError
from deformap.hypotheses import CorrespondenceSet, Hypothesis, child, next_constraint, rigid_seed
from deformap.maps import Map
from deformap.posegraph import MergedPoseGraph


class Method(str, Enum):
    """The map-matching methods compared in the paper."""

    NAIVE = "naive"
    SINGLE = "single"
    MULTIPLE = "multiple"


@dataclass(frozen=True)
class RankedHypotheses(Sequence[Hypothesis]):
    """A method's output: hypotheses best first, and what it cost.

    Attributes:
        method: the method's name.
        hypotheses: the ranked hypotheses.
        solves: graph solves run.
        solve_seconds: time spent in graph solves (building the loop factors included).
        seconds: the method's total wall time (building the shared graph, seeds, scoring).
        exhausted: hypotheses found, when due to make a child, to have no candidate constraint left
            (each counted once; a multiple run then passes them over).
    """

    method: str
    hypotheses: tuple[Hypothesis, ...]
    solves: int = 0
    solve_seconds: float = 0.0
    seconds: float = 0.0
    exhausted: int = 0

    def __len__(self) -> int:
        return len(self.hypotheses)

    def __getitem__(self, i):  # type: ignore[override]
        return self.hypotheses[i]

    def __iter__(self) -> Iterator[Hypothesis]:
        return iter(self.hypotheses)

    @property
    def failed(self) -> int:
        """How many hypotheses' solves failed."""
        return sum(1 for h in self.hypotheses if not h.ok)


class _Correspondences:
    """C and the seeds, checked against the maps' sizes."""

    def __init__(self, retrieval: CorrespondenceSet, query: Map, reference: Map, config: Config) -> None:
        pairs = np.asarray(retrieval.pairs, dtype=np.int64).reshape(-1, 2)
        distances = np.asarray(retrieval.distances, dtype=np.float64).reshape(-1)
        seeds = np.asarray(retrieval.seeds, dtype=np.int64).reshape(-1, 2)[: config.seeds]
        seed_distances = np.asarray(retrieval.seed_distances, dtype=np.float64).reshape(-1)[: config.seeds]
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


class _Run:
    """State of one run: the hypotheses made so far, what each has tried, the shared graph."""

    def __init__(self, query: Map, reference: Map, retrieval: CorrespondenceSet, config: Config) -> None:
        self.query, self.reference, self.config = query, reference, config
        self.c = _Correspondences(retrieval, query, reference, config)
        self.hypotheses: list[Hypothesis] = []
        self.tried: dict[int, NDArray[np.bool_]] = {}
        self.exhausted: set[int] = set()
        self.exhausted_events = 0
        self._graph: MergedPoseGraph | None = None

    @property
    def graph(self) -> MergedPoseGraph:
        # Built on first use: naive never solves, so it never pays for the graph.
        if self._graph is None:
            self._graph = MergedPoseGraph(self.query, self.reference, self.config)
        return self._graph

    def make_seeds(self) -> list[Hypothesis]:
        seeds = [
            rigid_seed(len(self.hypotheses) + i, self.query, self.reference, tuple(s), d, self.c.pairs, self.config)
            for i, (s, d) in enumerate(zip(self.c.seeds.tolist(), self.c.seed_distances.tolist()))
        ]
        self.hypotheses.extend(seeds)
        return seeds

    def candidate(self, h: Hypothesis) -> int | None:
        """The next constraint of ``h`` (index into C), or None when it has none left."""
        if not h.ok or h.index in self.exhausted:
            return None
        tried = self.tried.setdefault(h.index, np.zeros(self.c.pairs.shape[0], dtype=bool))
        c = next_constraint(h, self.c.pairs, self.c.distances, tried, len(self.reference), self.config)
        if c is None:
            self.exhausted.add(h.index)
            self.exhausted_events += 1
        return c

    def expand(self, h: Hypothesis, c: int) -> Hypothesis:
        """Make ``h``'s child with constraint ``c`` of C (marked tried from ``h``)."""
        self.tried[h.index][c] = True
        initial = h.values
        if initial is None:  # a seed: its rigid alignment as gtsam Values, built once
            initial = self.graph.values_from_poses(h.merged_query, h.merged_reference)
            object.__setattr__(h, "values", initial)
        kid = child(len(self.hypotheses), h, tuple(self.c.pairs[c].tolist()), self.graph, initial,
                    self.c.pairs, self.config)
        self.hypotheses.append(kid)
        return kid

    def result(self, method: Method, ranked: list[Hypothesis], start: float) -> RankedHypotheses:
        graph = self._graph
        return RankedHypotheses(
            method=method.value, hypotheses=tuple(ranked),
            solves=graph.solves if graph else 0, solve_seconds=graph.solve_seconds if graph else 0.0,
            seconds=time.perf_counter() - start, exhausted=self.exhausted_events,
        )


def rank_by_score(hypotheses: Sequence[Hypothesis]) -> list[Hypothesis]:
    """Score descending, failed last, ties by creation order."""
    return sorted(hypotheses, key=Hypothesis.rank_key)


def naive(query: Map, reference: Map, retrieval: CorrespondenceSet, config: Config | None = None) -> RankedHypotheses:
    """The K rigid seeds ranked by their seed pair's descriptor L2 distance, smallest first."""
    config = config or Config()
    start = time.perf_counter()
    run = _Run(query, reference, retrieval, config)
    seeds = run.make_seeds()
    ranked = sorted(seeds, key=lambda h: (h.seed_distance, h.index))
    return run.result(Method.NAIVE, ranked, start)


def single(query: Map, reference: Map, retrieval: CorrespondenceSet, config: Config | None = None) -> RankedHypotheses:
    """Each seed makes one child with one new constraint; the K children ranked by score."""
    config = config or Config()
    start = time.perf_counter()
    run = _Run(query, reference, retrieval, config)
    out = []
    for seed in run.make_seeds():
        c = run.candidate(seed)
        if c is None:
            out.append(seed)  # nothing inconsistent left to add: the seed is its own best deformation
        else:
            out.append(run.expand(seed, c))
    return run.result(Method.SINGLE, rank_by_score(out), start)


def multiple(query: Map, reference: Map, retrieval: CorrespondenceSet, config: Config | None = None) -> RankedHypotheses:
    """The preemption scheme: K seeds, then M rounds in which the best K' hypotheses so far each
    make one child; all K + K'M hypotheses ranked by score."""
    config = config or Config()
    start = time.perf_counter()
    run = _Run(query, reference, retrieval, config)
    run.make_seeds()
    for _ in range(config.iterations):
        parents: list[tuple[Hypothesis, int]] = []
        # The pool is ranked once per round, before any child of the round exists.
        for h in rank_by_score(run.hypotheses):
            if len(parents) == config.keep or not h.ok:
                break  # failed hypotheses rank last: none after this can be a parent
            c = run.candidate(h)
            if c is None:
                continue
            parents.append((h, c))
        if not parents:
            break
        for h, c in parents:
            run.expand(h, c)
    return run.result(Method.MULTIPLE, rank_by_score(run.hypotheses), start)


METHODS: dict[str, Callable[..., RankedHypotheses]] = {
    Method.NAIVE.value: naive,
    Method.SINGLE.value: single,
    Method.MULTIPLE.value: multiple,
}


def run_method(name: str, query: Map, reference: Map, retrieval: CorrespondenceSet,
               config: Config | None = None) -> RankedHypotheses:
    """Run the method called ``name`` (``naive``, ``single`` or ``multiple``)."""
    try:
        method = METHODS[Method(name).value]
    except ValueError:
        raise InputError(f"method: expected one of {', '.join(METHODS)}, got {name!r}") from None
    return method(query, reference, retrieval, config)
