"""Judging a match between two whole sessions (SPEC section 11): whether they share a street, whether
the verdict was right, and the shape of each map before and after merging.

Everything here reads ground truth, which no method sees; it is the evaluation layer beside
:mod:`deformap.evaluation` (the correspondence quality) and reuses
:func:`deformap.trajectory_error.single_map_error` for the ATE of one map aligned alone.

- **Street sharing** (:func:`street_sharing`): a query pose *sees* the reference when a reference
  pose lies within D (metres) of it and faces the same way (headings less than 45 degrees apart),
  in ground truth. The shared street is the query's travel over the poses that see the reference;
  a pair *shares a street* when it is at least 100 m, *shares no street* when no query pose sees
  the reference, and is *partial* in between.
- **Verdict truth** (:func:`judge_verdict`): a "match" is wrong when its rank-1 hypothesis has
  P@1 below 0.5 or the sessions share no street; a "no match" is missed when they share a street.
  A "no match" on a partial pair is neither right nor wrong for that pair: there is too little
  street to demand a match and too much to call a match wrong (a match there is judged by P@1).
- **Map shape** (:func:`map_shape_errors`): the ATE (metres) of each map aligned alone onto its own
  ground truth (one SE(2) fit per map, no scale), for its dead reckoning, a merged map, and the
  shape ceiling: the same merged pose graph (:class:`deformap.posegraph.MergedPoseGraph`, the
  config's loop model) solved with a loop from every query pose that sees the reference to its
  nearest reference pose facing the same way (:func:`same_way_loops`), started from the rigid fit
  of all those pairs and from every such query pose put on its partner (:func:`partner_start`),
  keeping the solution of lower final error (:func:`solve_with_loops`, ``start="best"``): from the
  rigid fit alone Gauss-Newton diverged on a Nordland traverse whose dead reckoning is kilometres
  off, and settles in a folded minimum on a drive that curls far.
- **F@1 ceiling** (:attr:`ShapeErrors.ceiling_f_at_1`): the F (SPEC section 5) of the shape
  ceiling's merged map, judged like any hypothesis (its pose correspondences within D). The
  ground-truth correspondences count every reference pose within D whatever way it faces, but a
  forward camera sees a street only in the direction it is driven: a query pose on a street the
  reference drove the other way is found only if the merged map happens to put it within D. So
  this is what correct loops at every co-visible place give, the F@1 a matcher can be asked for.
- **The verdict of a match** (:func:`match_verdict`): the ``verdict`` key of a match result, with
  the one fallback for results written before the verdict existed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from deformap import scoring
from deformap.geometry import se2
from deformap.config import Config
from deformap.evaluation import Quality, evaluate_hypothesis, ground_truth_correspondences
from deformap.maps import Map, same_session
from deformap.trajectory_error import single_map_error

SHARED_STREET_M = 100.0
"""A pair shares a street when at least this much of the query's travel (m) sees the reference."""
SAME_WAY_RAD = math.radians(45.0)
"""Two poses face the same way when their headings are less than this apart."""
WRONG_P_AT_1 = 0.5
"""A "match" whose rank-1 hypothesis has a precision below this is a wrong match."""
WORSE_BY_M = 1.0
"""A merged map worse than its dead reckoning by more than this (metres, ATE aligned alone) is
made worse (:func:`made_worse`)."""

MATCH = "match"
NO_MATCH = "no match"
VERDICTS = (MATCH, NO_MATCH)

SHARES_A_STREET = "shares a street"
SHARES_NO_STREET = "shares no street"
PARTIAL = "partial"


@dataclass(frozen=True)
class StreetSharing:
    """How much of the query's street the reference also drove, in ground truth.

    Attributes:
        seeing: (Q,) bool, query poses with a reference pose within D facing the same way.
        shared_m: the query's travel (m) over the seeing poses: pose i counts the step from i to
            i + 1 (the last pose counts nothing).
        query_length_m: the query's whole travel (m).
    """

    seeing: NDArray[np.bool_]
    shared_m: float
    query_length_m: float

    @property
    def kind(self) -> str:
        """:data:`SHARES_A_STREET`, :data:`SHARES_NO_STREET` or :data:`PARTIAL`."""
        if self.shared_m >= SHARED_STREET_M:
            return SHARES_A_STREET
        return PARTIAL if self.seeing.any() else SHARES_NO_STREET

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "shared_m": self.shared_m, "seeing_query_poses": int(self.seeing.sum()),
                "query_poses": int(self.seeing.shape[0]), "query_length_m": self.query_length_m}


def _same_way_candidates(q: NDArray[np.float64], r: NDArray[np.float64], radius_m: float, max_angle_rad: float,
                         apart_in_travel_m: float | None = None
                         ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
    """Every (query index, reference index, distance m) closer than ``radius_m`` with headings less
    than ``max_angle_rad`` apart; with ``apart_in_travel_m`` (one session against itself) only
    pairs more than that far apart along its travel."""
    qi, ri, dist = scoring.pairs_within_radius(q, r, radius_m, apart_in_travel_m)
    keep = np.abs(se2.wrap_angle(q[qi, 2] - r[ri, 2])) < max_angle_rad
    return qi[keep], ri[keep], dist[keep]


def seeing_poses(query_gt: ArrayLike, reference_gt: ArrayLike, radius_m: float,
                 max_angle_rad: float = SAME_WAY_RAD, apart_in_travel_m: float | None = None) -> NDArray[np.bool_]:
    """(Q,) bool: query poses with at least one reference pose closer than ``radius_m`` whose
    heading differs by less than ``max_angle_rad`` (both (N, 3) world-frame ground truth); for one
    session against itself (``apart_in_travel_m``) a pose more than that far away in travel."""
    q = np.asarray(query_gt, dtype=np.float64).reshape(-1, 3)
    qi, _, _ = _same_way_candidates(q, np.asarray(reference_gt, dtype=np.float64).reshape(-1, 3), radius_m,
                                    max_angle_rad, apart_in_travel_m)
    out = np.zeros(q.shape[0], dtype=bool)
    out[qi] = True
    return out


def same_way_loops(query_gt: ArrayLike, reference_gt: ArrayLike, radius_m: float,
                   max_angle_rad: float = SAME_WAY_RAD) -> NDArray[np.int64]:
    """(k, 2) pairs (q, r): for each query pose that sees the reference, its nearest reference pose
    among those closer than ``radius_m`` facing the same way (ground truth); the closest pair first.

    The shape ceiling's loops: the merged graph's loops say "same pose", heading included, so a
    pose of the same street driven the other way is no loop."""
    q = np.asarray(query_gt, dtype=np.float64).reshape(-1, 3)
    qi, ri, dist = _same_way_candidates(q, np.asarray(reference_gt, dtype=np.float64).reshape(-1, 3), radius_m,
                                        max_angle_rad)
    if qi.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    order = np.lexsort((dist, qi))
    first = order[np.unique(qi[order], return_index=True)[1]]
    first = first[np.argsort(dist[first], kind="stable")]
    return np.column_stack([qi[first], ri[first]]).astype(np.int64)


def street_sharing(query_gt: ArrayLike, reference_gt: ArrayLike, radius_m: float,
                   apart_in_travel_m: float | None = None) -> StreetSharing:
    """How much street the query shares with the reference (module docstring), radius D in metres;
    for one session against itself (``apart_in_travel_m``, metres of travel) how much of it lies
    on a street it drives again."""
    q = np.asarray(query_gt, dtype=np.float64).reshape(-1, 3)
    seeing = seeing_poses(q, reference_gt, radius_m, apart_in_travel_m=apart_in_travel_m)
    steps = np.linalg.norm(np.diff(q[:, :2], axis=0), axis=1)
    shared = float(steps[seeing[:-1]].sum()) if steps.size else 0.0
    return StreetSharing(seeing=seeing, shared_m=shared, query_length_m=float(steps.sum()))


@dataclass(frozen=True)
class VerdictJudgement:
    """A verdict against the ground truth (module docstring).

    Attributes:
        verdict: "match" or "no match".
        street: the pair's :attr:`StreetSharing.kind`.
        p_at_1: precision of the rank-1 hypothesis (None without one).
        wrong_match: a "match" with P@1 below 0.5, or between sessions sharing no street.
        missed_match: a "no match" between sessions sharing a street.
    """

    verdict: str
    street: str
    p_at_1: float | None
    wrong_match: bool
    missed_match: bool

    @property
    def right(self) -> bool | None:
        """True for a right verdict, False for a wrong or missed match, None for a "no match" on a
        partial pair (nothing to judge)."""
        if self.wrong_match or self.missed_match:
            return False
        if self.verdict == NO_MATCH and self.street == PARTIAL:
            return None
        return True

    def to_dict(self) -> dict[str, Any]:
        return {"verdict": self.verdict, "street": self.street, "p_at_1": self.p_at_1, "right": self.right,
                "wrong_match": self.wrong_match, "missed_match": self.missed_match}


def judge_verdict(verdict: str, street: str, p_at_1: float | None) -> VerdictJudgement:
    """Whether ``verdict`` ("match" / "no match") was right for a pair whose street sharing is
    ``street``, its rank-1 hypothesis having precision ``p_at_1`` (None: no hypothesis)."""
    if verdict not in VERDICTS:
        raise ValueError(f"verdict {verdict!r}: expected one of {VERDICTS}")
    if street not in (SHARES_A_STREET, SHARES_NO_STREET, PARTIAL):
        raise ValueError(f"street {street!r}: expected a StreetSharing kind")
    matched = verdict == MATCH
    wrong = matched and (street == SHARES_NO_STREET or p_at_1 is None or p_at_1 < WRONG_P_AT_1)
    missed = not matched and street == SHARES_A_STREET
    return VerdictJudgement(verdict, street, p_at_1, wrong, missed)


def match_verdict(result: Any) -> str:
    """The verdict of a match: ``result`` is the pipeline's result (:class:`deformap.matching.MatchOutcome`)
    or a match file's JSON payload (a mapping).

    Reads the ``verdict`` key (or attribute; an object with its own ``verdict`` attribute is read
    through). A match file written before the verdict existed has none: it is read as the
    matcher then behaved, a "match" when it has any hypothesis, else "no match".
    """
    found = result.get("verdict") if isinstance(result, Mapping) else getattr(result, "verdict", None)
    if found is not None and not isinstance(found, str):
        found = found.get("verdict") if isinstance(found, Mapping) else getattr(found, "verdict", None)
    if found is not None:
        if found not in VERDICTS:
            raise ValueError(f"verdict {found!r}: expected one of {VERDICTS}")
        return str(found)
    if isinstance(result, Mapping):
        hypotheses = result.get("hypotheses") or []
    else:
        hypotheses = getattr(result, "ranked", None) or getattr(result, "hypotheses", None) or []
    return MATCH if len(hypotheses) else NO_MATCH


def solve_with_loops(query: Map, reference: Map, loops: ArrayLike, config: Config, start: str = "first"
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """The merged map (query poses, reference poses; both in the reference map's frame) of the
    merged pose graph solved with ``loops`` (k, 2) pairs (q, r) as loop constraints; None without
    loops or when the solve fails.

    The query starts rigidly moved onto the reference: ``start="first"`` by the alignment of
    ``loops[0]`` (the task ceilings), ``"fit"`` by the SE(2) least-squares fit of the positions of
    all the loops' query poses onto their reference poses (the shape ceiling: on whole sessions one
    pair's alignment leaves the far end of a drifting query tens of metres off); ``"partners"``
    puts every query pose that holds a loop on its reference pose and carries the others along
    the query's own odometry (:func:`partner_start`); ``"best"`` solves from ``"fit"`` and from
    ``"partners"`` and keeps the solution of lower final error (the shape ceiling: where dead
    reckoning has drifted far, Gauss-Newton from the rigid fit diverges, as on a Nordland
    traverse kilometres off, or settles in a worse minimum with the map folded over itself)."""
    from deformap.posegraph import MergedPoseGraph

    loops = np.asarray(loops, dtype=np.int64).reshape(-1, 2)
    if loops.shape[0] == 0:
        return None
    if start not in ("first", "fit", "partners", "best"):
        raise ValueError(f"start {start!r}: expected 'first', 'fit', 'partners' or 'best'")
    graph = MergedPoseGraph(query, reference, config)
    if start == "best":
        solved = [s for s in (_solved(graph, query, reference, loops, kind) for kind in ("fit", "partners"))
                  if s is not None]
        return None if not solved else graph.poses_from_values(min(solved, key=lambda s: s[0])[1])
    solved = _solved(graph, query, reference, loops, start)
    return None if solved is None else graph.poses_from_values(solved[1])


def _solved(graph: Any, query: Map, reference: Map, loops: NDArray[np.int64], start: str) -> tuple[float, Any] | None:
    """(final error, solved values) of ``graph`` with ``loops`` from the ``start`` of
    :func:`solve_with_loops` ("first", "fit" or "partners"); None when the solve fails."""
    from deformap.trajectory_error import align_se2

    if start in ("fit", "partners") and loops.shape[0] >= 2:
        move = align_se2(query.poses[loops[:, 0]], reference.poses[loops[:, 1]])
    else:
        q, r = (int(v) for v in loops[0])
        move = se2.rigid_alignment(query.poses[q], reference.poses[r])
    merged_query = se2.compose(move, query.poses)
    if start == "partners":
        merged_query = partner_start(query.poses, reference.poses, loops, merged_query)
    outcome = graph.solve(loops, graph.values_from_poses(merged_query, reference.poses))
    if outcome.values is None:
        return None
    return float(outcome.final_error), outcome.values


def partner_start(query_poses: ArrayLike, reference_poses: ArrayLike, loops: ArrayLike,
                  rigid_query: ArrayLike) -> NDArray[np.float64]:
    """(Q, 3) a start for the merged graph's query poses (reference frame, metres, radians): each
    query pose holding a loop of ``loops`` (k, 2) (q, r) sits on its loop's reference pose (the
    first loop listed for it), and every other pose follows the nearest placed pose before it by
    the query's own relative motion (before the first placed pose: the one after it, backwards);
    with no loop at all, ``rigid_query``, the rigidly moved query.

    >>> import numpy as np
    >>> line = np.column_stack([np.arange(4.0), np.zeros(4), np.zeros(4)])
    >>> reference = line + [0.0, 5.0, 0.0]
    >>> partner_start(line, reference, [[2, 1]], line)[:, :2].tolist()
    [[-1.0, 5.0], [0.0, 5.0], [1.0, 5.0], [2.0, 5.0]]
    """
    poses = np.asarray(query_poses, dtype=np.float64)
    start = np.array(rigid_query, dtype=np.float64, copy=True)
    loops = np.asarray(loops, dtype=np.int64).reshape(-1, 2)
    if loops.shape[0] == 0:
        return start
    first_query, first_at = np.unique(loops[:, 0], return_index=True)
    placed = np.zeros(poses.shape[0], dtype=bool)
    placed[first_query] = True
    start[first_query] = np.asarray(reference_poses, dtype=np.float64)[loops[first_at, 1]]
    steps = se2.relative_motions(poses)
    for k in range(int(first_query[0]) + 1, poses.shape[0]):  # forwards from each placed pose
        if not placed[k]:
            start[k] = se2.compose(start[k - 1], steps[k - 1])
    for k in range(int(first_query[0]) - 1, -1, -1):  # backwards before the first placed pose
        start[k] = se2.compose(start[k + 1], se2.inverse(steps[k]))
    return start


def ground_truth_loops(query_gt: ArrayLike, reference_gt: ArrayLike, radius_m: float) -> NDArray[np.int64]:
    """(k, 2) the ground-truth correspondences (q, r) (each query pose's nearest reference pose
    within ``radius_m`` in ground truth), the closest pair first."""
    loops = scoring.correspondence_pairs(ground_truth_correspondences(query_gt, reference_gt, radius_m))
    gap = scoring.pair_distances(query_gt, reference_gt, loops)
    return loops[np.argsort(gap, kind="stable")]


@dataclass(frozen=True)
class ShapeErrors:
    """ATE (metres) of one pair's maps, each aligned alone onto its own ground truth.

    ``dead_reckoning``: the map's own poses; ``after``: the rank-1 merged map (None without one);
    ``ceiling``: the shape ceiling (None when the pair has no ground-truth correspondence or its
    solve failed). Each is ``{"query": m, "reference": m}``. ``ceiling_f_at_1`` and
    ``ceiling_p_at_1``: the F and the precision of the ceiling's merged map.
    """

    dead_reckoning: dict[str, float]
    after: dict[str, float] | None
    ceiling: dict[str, float] | None
    ceiling_f_at_1: float | None = None
    """F of the shape ceiling's merged map (module docstring, "F@1 ceiling"); None with no ceiling."""
    ceiling_p_at_1: float | None = None
    """Precision of the shape ceiling's merged map: below 0.5 where, with correct loops at every
    co-visible place, the rest of the maps still lies over other streets; None with no ceiling."""

    def to_dict(self) -> dict[str, Any]:
        return {"dead_reckoning": self.dead_reckoning, "after": self.after, "ceiling": self.ceiling,
                "ceiling_f_at_1": self.ceiling_f_at_1, "ceiling_p_at_1": self.ceiling_p_at_1,
                "alignment": "each map aligned alone onto its own ground truth (one SE(2) least-squares fit of "
                             "its positions, no scale); ATE = RMS position error in metres"}


def made_worse(after_m: float, dead_reckoning_m: float, ceiling_m: float | None = None,
               by_m: float = WORSE_BY_M) -> tuple[bool, bool]:
    """Whether a map's ATE after a merge (aligned alone, metres) is worse than its dead reckoning
    by more than ``by_m``, and whether it is worse than both its dead reckoning and its shape
    ceiling by more than ``by_m`` (correct loops alone can leave a map worse than its dead
    reckoning; with no ceiling the second is the first)."""
    worse = after_m > dead_reckoning_m + by_m
    if ceiling_m is None:
        return worse, worse
    return worse, after_m > max(dead_reckoning_m, ceiling_m) + by_m


def aligned_alone(merged_query: ArrayLike, merged_reference: ArrayLike, query_gt: ArrayLike,
                  reference_gt: ArrayLike) -> dict[str, float]:
    """``{"query": m, "reference": m}``: the ATE of each part of a merged map aligned alone."""
    return {"query": single_map_error(merged_query, query_gt),
            "reference": single_map_error(merged_reference, reference_gt)}


def map_shape_errors(query: Map, reference: Map, config: Config,
                     merged: tuple[ArrayLike, ArrayLike] | None = None, with_ceiling: bool = True) -> ShapeErrors:
    """Dead reckoning, after (``merged`` = the rank-1 hypothesis's merged query and reference poses)
    and shape ceiling of a pair of maps with ground truth (module docstring)."""
    if query.ground_truth is None or reference.ground_truth is None:
        raise ValueError("map_shape_errors: both maps need ground truth")
    qg, rg = query.ground_truth, reference.ground_truth
    before = aligned_alone(query.poses, reference.poses, qg, rg)
    after = None if merged is None else aligned_alone(merged[0], merged[1], qg, rg)
    ceiling = ceiling_quality = None
    if with_ceiling:
        solved = solve_with_loops(query, reference, same_way_loops(qg, rg, config.match_radius_m), config,
                                  start="best")
        if solved is not None:
            ceiling = aligned_alone(solved[0], solved[1], qg, rg)
            ceiling_quality = merged_map_quality(query, reference, solved[0], solved[1], config)
    return ShapeErrors(before, after, ceiling,
                       None if ceiling_quality is None else ceiling_quality.f_measure,
                       None if ceiling_quality is None else ceiling_quality.precision)


def merged_map_quality(query: Map, reference: Map, merged_query: ArrayLike, merged_reference: ArrayLike,
                       config: Config) -> Quality:
    """Precision, recall and F (SPEC section 5) of a merged map (both parts in one frame, metres)
    judged like a hypothesis: its pose correspondences within D against the ground truth's (one
    session against itself: among its revisits, ``loop_travel_m`` apart)."""
    qg, rg = query.ground_truth, reference.ground_truth
    if qg is None or rg is None:
        raise ValueError("merged_map_quality: both maps need ground truth")
    apart = config.loop_travel_m if same_session(query, reference) else None
    radius = config.match_radius_m
    corr = scoring.pose_correspondences(merged_query, merged_reference, radius, apart)
    return evaluate_hypothesis(qg, rg, merged_query, merged_reference, corr, radius, apart)


def verdict_and_shape(match_payload: Mapping[str, Any], query: Map, reference: Map, config: Config,
                      merged: tuple[ArrayLike, ArrayLike] | None, p_at_1: float | None) -> dict[str, Any]:
    """What ``deformap evaluate`` adds for SPEC section 11: whether the verdict of a match file was
    right, and each map's ATE aligned alone before (dead reckoning) and after (the rank-1 merged
    map ``merged``; None for a "no match", whose maps are not merged).

    Keys: ``verdict`` (the match's), ``verdict_right`` (True, False, or None for a "no match" on a
    partial pair), ``verdict_truth`` (:meth:`VerdictJudgement.to_dict` plus ``shared_street_m``)
    and ``ate_aligned_alone``: ``{"query": {"dead_reckoning", "after"}, "reference": {...},
    "alignment"}`` in metres.
    """
    if query.ground_truth is None or reference.ground_truth is None:
        raise ValueError("verdict_and_shape: both maps need ground truth")
    verdict = match_verdict(match_payload)
    # One session against itself shares with itself the streets it drives again (its revisits).
    apart = config.loop_travel_m if same_session(query, reference) else None
    street = street_sharing(query.ground_truth, reference.ground_truth, config.match_radius_m, apart)
    judged = judge_verdict(verdict, street.kind, p_at_1)
    shape = map_shape_errors(query, reference, config, merged=merged if verdict == MATCH else None,
                             with_ceiling=False)
    after = shape.after or {}
    return {
        "verdict": verdict,
        "verdict_right": judged.right,
        "verdict_truth": {**judged.to_dict(), "shared_street_m": street.shared_m},
        "ate_aligned_alone": {
            role: {"dead_reckoning": shape.dead_reckoning[role], "after": after.get(role)}
            for role in ("query", "reference")
        } | {"alignment": "each map aligned alone onto its own ground truth (one SE(2) least-squares fit, no scale)"},
    }
