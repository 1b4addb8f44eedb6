"""Map-matching hypotheses (docs/design.md, "Hypotheses and their score"): rigid seeds, scoring, the next-constraint rule and
children made by adding one loop constraint and solving the merged pose graph.

A hypothesis is a merged map: the query and the reference poses, both in the reference frame,
together with the constraints (query index, reference index) that made it. Its pose
correspondences and score come from :mod:`deformap.scoring`, the one scoring shared with the
evaluation. This module knows nothing of how hypotheses are chosen (that is
:mod:`deformap.methods`) and does no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from deformap import scoring
from deformap.geometry import se2
from deformap.config import Config
from deformap.kinds import Origin
from deformap.maps import Map
from deformap.posegraph import MergedPoseGraph, SolveOutcome

SEED = Origin.SEED
CHILD = Origin.CHILD
"""The two origins of a hypothesis (:class:`deformap.kinds.Origin`) under short names."""


class CorrespondenceSet(Protocol):
    """What the re-ranking reads of a retrieval result (``deformap.retrieval.RetrievalResult``).

    ``pairs`` (n, 2) int64 (query index, reference index), the image correspondences C, sorted by
    ``distances`` (n,) descriptor L2 ascending; ``seeds`` (k, 2) and ``seed_distances`` (k,) the
    k best of them.
    """

    @property
    def pairs(self) -> NDArray[np.int64]: ...

    @property
    def distances(self) -> NDArray[np.float64]: ...

    @property
    def seeds(self) -> NDArray[np.int64]: ...

    @property
    def seed_distances(self) -> NDArray[np.float64]: ...


def frozen_array(a: ArrayLike, dtype: type) -> NDArray:
    """A read-only copy of ``a`` as ``dtype`` (a hypothesis's arrays never change after it is made)."""
    arr = np.array(a, dtype=dtype, copy=True)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Hypothesis:
    """One map-matching hypothesis.

    Attributes:
        index: creation order within one run (seeds first); the deterministic tie-break.
        constraints: (k, 2) int64 constraints (query index, reference index), in the order added.
        merged_query: (Q, 3) query poses in the reference frame; None if the solve failed.
        merged_reference: (R, 3) reference poses in the reference frame; None if failed.
        correspondences: (Q,) reference index of each query pose's counterpart, -1 for none
            (all -1 if failed).
        score: number of pairs of C consistent with the merged map (within D); None if failed.
        seed_pair: the seed (q, r) this hypothesis descends from.
        seed_distance: the seed pair's descriptor L2 distance.
        parent: index of the parent hypothesis; None for a seed.
        added: the constraint (q, r) added to the parent; None for a seed.
        origin: ``"seed"`` or ``"child"``.
        generation: 0 for a seed, parent's generation + 1 for a child.
        failed: why the graph solve failed, or None.
        solve_iterations, solve_seconds: the solver's effort (0 for a seed: a rigid alignment is
            the exact optimum of its one-constraint graph, so it needs no solve).
    """

    index: int
    constraints: NDArray[np.int64]
    merged_query: NDArray[np.float64] | None
    merged_reference: NDArray[np.float64] | None
    correspondences: NDArray[np.int64]
    score: int | None
    seed_pair: tuple[int, int]
    seed_distance: float
    parent: int | None = None
    added: tuple[int, int] | None = None
    origin: str = Origin.SEED
    generation: int = 0
    failed: str | None = None
    solve_iterations: int = 0
    solve_seconds: float = 0.0
    values: object | None = field(default=None, repr=False)
    """The solution as gtsam Values (children only): reused as its children's initial values."""
    evidence: NDArray[np.int64] | None = field(default=None, repr=False, compare=False)
    """(m, 2) the constraints that are evidence for the alignment (robust: its loops before they
    were grown along the aligned streets); None: all of ``constraints``."""

    @property
    def ok(self) -> bool:
        """True unless the graph solve failed."""
        return self.failed is None

    def rank_key(self) -> tuple[int, int, int]:
        """Score-descending order, failed hypotheses last, ties by creation order."""
        return (0, -self.score, self.index) if self.score is not None else (1, 0, self.index)


def score_merged(
    merged_query: NDArray[np.float64], merged_reference: NDArray[np.float64], pairs: NDArray[np.int64], config: Config
) -> tuple[int, NDArray[np.int64]]:
    """(score, pose correspondences) of a merged map, by the shared scoring (radius D)."""
    score = scoring.consistency_score(merged_query, merged_reference, pairs, config.match_radius_m)
    corr = scoring.pose_correspondences(merged_query, merged_reference, config.match_radius_m)
    return score, corr


def rigid_poses(query: Map, reference: Map, seed: tuple[int, int]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Both maps' poses (metres, radians) in the reference frame under the rigid alignment of the
    seed pair (q, r): ``compose(T, query.poses)`` with ``T = rigid_alignment(query.poses[q],
    reference.poses[r])``, and a copy of the reference's own estimate."""
    transform = se2.rigid_alignment(query.poses[int(seed[0])], reference.poses[int(seed[1])])
    return se2.compose(transform, query.poses), np.array(reference.poses, dtype=np.float64)


def rigid_seed(
    index: int, query: Map, reference: Map, seed: tuple[int, int], seed_distance: float,
    pairs: NDArray[np.int64], config: Config,
) -> Hypothesis:
    """The rigid alignment of a seed pair (q, r): the query moved so pose q lands on pose r.

    ``T = rigid_alignment(query.poses[q], reference.poses[r])``; the merged query is
    ``compose(T, query.poses)`` and the merged reference is the reference's own estimate.
    """
    q, r = int(seed[0]), int(seed[1])
    merged_query, merged_reference = rigid_poses(query, reference, (q, r))
    score, corr = score_merged(merged_query, merged_reference, pairs, config)
    return Hypothesis(
        index=index, constraints=frozen_array([[q, r]], np.int64), merged_query=frozen_array(merged_query, np.float64),
        merged_reference=frozen_array(merged_reference, np.float64), correspondences=frozen_array(corr, np.int64),
        score=score, seed_pair=(q, r), seed_distance=float(seed_distance),
    )


def pair_codes(pairs: ArrayLike, reference_size: int) -> NDArray[np.int64]:
    """One integer per pair (q, r): ``q * R + r``, for set operations on pairs."""
    p = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    return p[:, 0] * np.int64(reference_size) + p[:, 1]


def next_constraint(
    hypothesis: Hypothesis,
    pairs: NDArray[np.int64],
    distances: NDArray[np.float64],
    tried: NDArray[np.bool_],
    reference_size: int,
    config: Config,
) -> int | None:
    """Index into C of the next constraint for ``hypothesis`` (docs/design.md, "Next constraint"), or None.

    Candidates: the pairs of C not among the hypothesis's constraints whose two poses are farther
    apart than ``T_p`` (``config.paper.inconsistency_m``) in its merged map, and not yet tried from it
    (``tried``, a (n,) mask over C). The winner has the smallest descriptor L2 distance; equal
    distances go to the earlier pair of C.
    """
    if hypothesis.merged_query is None or pairs.shape[0] == 0:
        return None
    apart = scoring.pair_distances(hypothesis.merged_query, hypothesis.merged_reference, pairs) > config.paper.inconsistency_m
    candidates = apart & ~tried
    candidates &= ~np.isin(pair_codes(pairs, reference_size), pair_codes(hypothesis.constraints, reference_size))
    idx = np.flatnonzero(candidates)
    if idx.size == 0:
        return None
    return int(idx[np.argmin(distances[idx])])  # argmin returns the first of equal minima


def child(
    index: int, parent: Hypothesis, constraint: tuple[int, int], graph: MergedPoseGraph, initial: object,
    pairs: NDArray[np.int64], config: Config,
) -> Hypothesis:
    """The child of ``parent`` with one more constraint: solve the merged graph of all of the
    parent's constraints plus ``constraint``, from ``initial`` (the parent's solution as solver
    values), and score it. A failed solve gives a hypothesis with ``failed`` set and no poses."""
    constraints = child_constraints(parent, constraint)
    outcome: SolveOutcome = graph.solve(constraints, initial)  # type: ignore[arg-type]
    return child_from_outcome(index, parent, constraint, constraints, outcome, graph, pairs, config)


def child_constraints(parent: Hypothesis, constraint: tuple[int, int]) -> NDArray[np.int64]:
    """The parent's constraints followed by ``constraint`` (q, r)."""
    return np.vstack([parent.constraints, [[int(constraint[0]), int(constraint[1])]]]).astype(np.int64)


def child_from_outcome(
    index: int, parent: Hypothesis, constraint: tuple[int, int], constraints: NDArray[np.int64],
    outcome: SolveOutcome, graph: MergedPoseGraph, pairs: NDArray[np.int64], config: Config,
) -> Hypothesis:
    """The child hypothesis of a finished solve of ``constraints`` (see :func:`child`)."""
    q, r = int(constraint[0]), int(constraint[1])
    common = dict(
        index=index, constraints=frozen_array(constraints, np.int64), seed_pair=parent.seed_pair,
        seed_distance=parent.seed_distance, parent=parent.index, added=(q, r), origin=Origin.CHILD,
        generation=parent.generation + 1, solve_iterations=outcome.iterations, solve_seconds=outcome.seconds,
    )
    if outcome.values is None:
        none = np.full(graph.query_size, scoring.NO_MATCH, dtype=np.int64)
        return Hypothesis(merged_query=None, merged_reference=None, correspondences=frozen_array(none, np.int64),
                          score=None, failed=outcome.failed, **common)  # type: ignore[arg-type]
    merged_query, merged_reference = graph.poses_from_values(outcome.values)
    score, corr = score_merged(merged_query, merged_reference, pairs, config)
    return Hypothesis(
        merged_query=frozen_array(merged_query, np.float64), merged_reference=frozen_array(merged_reference, np.float64),
        correspondences=frozen_array(corr, np.int64), score=score, values=outcome.values, **common,  # type: ignore[arg-type]
    )
