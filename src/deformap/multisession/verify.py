"""The acceptance test of a pair's best hypothesis, and the loops an accepted pair contributes.

A method always returns a best hypothesis, also for two sessions that never drove the same
street: it then aligns a few look-alike places. The test (docs/merge.md) asks three things of it:

1. **Score.** Its candidate loops, the pairs of C whose two poses lie within D
   (``match_radius_m``) in its merged map, number at least ``merge_min_loops``.
2. **Consistency under the odometry.** The pair's merged pose graph (both sessions' odometry with
   their covariances, the gauge prior, every candidate loop with a Cauchy robust kernel:
   :func:`deformap.posegraph.loop_graph`) is solved from the hypothesis's merged poses. The hypothesis is then grown: the pairs of C
   within D of the solved map become the candidates and the graph is solved again, up to
   ``GROW_ROUNDS`` times or until the candidates stop growing, so the loops reach along the whole
   shared street and not only near the seed (a rigid seed is right only near itself: hundreds of
   metres away the odometry has drifted by more than D). A loop is consistent when the loop
   model (:class:`deformap.loopmodel.LoopModel`) passes it: its residual ``Log(x_q⁻¹ x_r)``
   whitened by the loop sigmas within ``chi2.ppf(merge_probability, 3)``, and its two poses
   facing the same way within ``merge_max_heading_rad``; at least ``merge_min_loops`` must be.
3. **Extent.** The consistent loops cover a stretch of at least ``merge_min_overlap_m`` of
   travel in each session: bins of D along the travel distance holding at least
   ``merge_bin_loops`` loops each, with gaps of at most ``merge_max_gap_m`` between them
   (retrieval misses some places of a shared street). A look-alike place matches over a
   few tens of metres; a street driven by both sessions gives consistent loops along all of it;
   and the loops that random pairs of C leave within the chi-square bound are scattered (a
   bin holds about ``per_query * 2 * 3.4 m / N`` of them per pose), so they make no stretch.

The consistent loops are what an accepted pair gives the joint graph (at most
``merge_max_loops``, spread evenly over the query's travel), with the rigid transform that takes
the query's own frame into the reference's (fitted on the loops' query poses), used only to place
the sessions before the joint solve. Nothing here reads files or knows the ground truth.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np
from numpy.typing import NDArray

from deformap import scoring
from deformap.config import Config
from deformap.maps import Map
from deformap.methods.robust.verdict import supported_stretch_m
from deformap.posegraph import MergedPoseGraph
from deformap.trajectory_error import align_se2

CAUCHY_SCALE = 1.0
"""Scale of the Cauchy kernel on the candidate loops, in whitened units (one loop sigma)."""
ROBUST_ITERATIONS = 50
"""Iteration cap of the robust solve of a pair's merged graph (Levenberg-Marquardt)."""
GROW_ROUNDS = 5
"""Most robust solves of the growing hypothesis (see the module docstring)."""
GROW_MIN_GAIN = 1.05
"""Growing stops when a round adds fewer than 5% more candidate loops."""


@dataclass(frozen=True)
class Verdict:
    """The acceptance test's outcome for one pair.

    Attributes:
        accepted: whether the pair passed all three checks.
        reason: what decided it, one line.
        candidate_loops: pairs of C within D in the best hypothesis's merged map (its score's pairs).
        loops: (k, 2) the consistent loops (query index, reference index), after the cap.
        consistent_loops: how many loops passed the chi-square test (before the cap).
        overlap_m: the longest unbroken stretch of travel (m) the consistent loops support, (query, reference).
        transform: the query's frame in the reference's frame ``(x m, y m, θ rad)``.
    """

    accepted: bool
    reason: str
    candidate_loops: int
    loops: NDArray[np.int64]
    consistent_loops: int
    overlap_m: tuple[float, float]
    transform: NDArray[np.float64]


def loop_consistent(merged_query: NDArray[np.float64], merged_reference: NDArray[np.float64],
                    loops: NDArray[np.int64], config: Config) -> NDArray[np.bool_]:
    """(k,) which loops are consistent with the solved poses under the config's loop model
    (:meth:`deformap.loopmodel.LoopModel.consistent`): the squared whitened residual passes
    ``chi2.ppf(merge_probability, 3)`` and the two poses' headings differ by less than
    ``merge_max_heading_rad``."""
    return config.loops.consistent(merged_query, merged_reference, loops, config.merge.probability,
                                          config.merge.max_heading_rad)


def spread_evenly(loops: NDArray[np.int64], cap: int) -> NDArray[np.int64]:
    """At most ``cap`` loops, evenly spaced in the order of their query index."""
    if loops.shape[0] <= cap:
        return loops
    ordered = loops[np.lexsort((loops[:, 1], loops[:, 0]))]
    return ordered[np.unique(np.linspace(0, ordered.shape[0] - 1, cap).round().astype(np.int64))]


def robust_solve(graph_builder: MergedPoseGraph, merged_query: NDArray[np.float64],
                 merged_reference: NDArray[np.float64], loops: NDArray[np.int64]
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The pair's merged graph with ``loops`` under a Cauchy kernel, solved from the given poses.

    Returns the (Q, 3) and (R, 3) solved poses (reference frame); the start poses if the solve
    fails numerically (then the chi-square test judges the hypothesis as it stands).
    """
    graph = graph_builder.graph_with(loops, cauchy_scale=CAUCHY_SCALE)
    initial = graph_builder.gtsam_values(np.asarray(merged_query, dtype=np.float64), np.asarray(merged_reference, dtype=np.float64))
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(ROBUST_ITERATIONS)
    try:
        values = gtsam.LevenbergMarquardtOptimizer(graph, initial, params).optimize()
    except RuntimeError:  # an indeterminate system: judge the hypothesis's own poses
        return merged_query, merged_reference
    mq, mr = graph_builder.poses_from_values(values)
    if not (np.isfinite(mq).all() and np.isfinite(mr).all()):
        return merged_query, merged_reference
    return mq, mr


def verify(query: Map, reference: Map, merged_query: NDArray[np.float64] | None,
           merged_reference: NDArray[np.float64] | None, pairs: NDArray[np.int64], config: Config) -> Verdict:
    """Run the acceptance test (module docstring) on a best hypothesis's merged poses."""
    none = np.zeros((0, 2), dtype=np.int64)
    identity = np.zeros(3)
    if merged_query is None or merged_reference is None:
        return Verdict(False, "the best hypothesis has no merged map (its solve failed)", 0, none, 0, (0.0, 0.0), identity)
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    candidates = pairs[scoring.consistent(merged_query, merged_reference, pairs, config.match_radius_m)]
    n_candidates = int(candidates.shape[0])
    if n_candidates < config.merge.min_loops:
        return Verdict(False, f"score: {n_candidates} candidate loops < merge_min_loops {config.merge.min_loops}",
                       n_candidates, none, 0, (0.0, 0.0), identity)
    graph_builder = MergedPoseGraph(query, reference, config)
    mq, mr = merged_query, merged_reference
    for _ in range(GROW_ROUNDS):
        mq, mr = robust_solve(graph_builder, mq, mr, candidates)
        grown = pairs[scoring.consistent(mq, mr, pairs, config.match_radius_m)]
        if grown.shape[0] < GROW_MIN_GAIN * candidates.shape[0]:
            break
        candidates = grown
    n_candidates = int(candidates.shape[0])
    consistent = candidates[loop_consistent(mq, mr, candidates, config)]
    n_consistent = int(consistent.shape[0])
    stretch = dict(bin_m=config.match_radius_m, min_per_bin=config.merge.bin_loops, max_gap_m=config.merge.max_gap_m)
    cover = (supported_stretch_m(query.poses, consistent[:, 0], **stretch),
             supported_stretch_m(reference.poses, consistent[:, 1], **stretch))
    transform = align_se2(query.poses[consistent[:, 0]], mq[consistent[:, 0]]) if n_consistent >= 2 else identity
    loops = spread_evenly(consistent, config.merge.max_loops)
    if n_consistent < config.merge.min_loops:
        reason = (f"consistency: {n_consistent} of {n_candidates} candidate loops pass the chi-square test "
                  f"< merge_min_loops {config.merge.min_loops}")
        return Verdict(False, reason, n_candidates, loops, n_consistent, cover, transform)
    if min(cover) < config.merge.min_overlap_m:
        reason = (f"extent: consistent loops cover unbroken stretches of {cover[0]:.0f} m / {cover[1]:.0f} m "
                  f"of travel < merge_min_overlap_m {config.merge.min_overlap_m:g}")
        return Verdict(False, reason, n_candidates, loops, n_consistent, cover, transform)
    reason = (f"accepted: {n_consistent} of {n_candidates} candidate loops consistent, along unbroken "
              f"stretches of {cover[0]:.0f} m / {cover[1]:.0f} m of travel")
    return Verdict(True, reason, n_candidates, loops, n_consistent, cover, transform)
