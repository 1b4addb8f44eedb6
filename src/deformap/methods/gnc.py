"""``gnc``: graduated non-convexity with a truncated least-squares loss (Yang, Antonante, Tzoumas,
Carlone, RA-L 2020; gtsam's ``GncGaussNewtonOptimizer``) on deformap's merged pose graph.

For each of the K seeds (``config.retrieval.seeds``):

1. Loop candidates: the pairs of C, each a loop factor with the merged graph's loop model
   (:mod:`deformap.posegraph`). When C holds more than ``config.gnc.max_candidates`` pairs, only
   the ``gnc_max_candidates`` pairs whose two poses lie closest together in the seed's rigid
   alignment take part (a documented restriction: GNC over all of a dense C, 2,600-3,100 pairs on
   Nordland with exact retrieval, took about 200 s per solve in a prototype).
2. The odometry factors of both maps and the gauge prior are known inliers.
3. Start: the seed's rigid alignment as initial values, and as GNC's initial weights 1 for the
   candidates within D (``config.match_radius_m``) in that alignment, 0 for the others, so each
   seed's run starts in its own basin (with all weights 1 the first, non-robust solve would pull
   every seed to the same compromise).
4. TLS with gtsam's schedule (mu step 1.4), each graduated step ``config.gnc.inner_iterations``
   Gauss-Newton iterations (default 1) warm-started from the last step's solution; a loop is an inlier when its cost (half its squared whitened
   residual) is below half the chi-square quantile at ``config.pcm.probability`` (3 dof), the
   bound of the PCM test.

Each run gives one hypothesis: its merged map is GNC's solution, its ``constraints`` the accepted
inliers (weight above 0.5), sorted by descriptor distance. Hypotheses are ranked by inlier count,
then score, then seed order. ``origin`` is ``"gnc"``; ``seed_pair`` is the seed it started from.

Once per basin (``config.gnc.skip_covered_seeds``, default on): seeds are taken in order, and a
seed lies in an earlier run's basin when that run accepted the seed's own pair and every
candidate the seed starts with weight 1 (those within D in its rigid alignment) as inliers: the
seed would start GNC from a subset of that run's answer. It then takes that run's answer (same
constraints and merged map, its own index and seed pair) instead of a run of its own. Only when
C is within ``gnc_max_candidates``: beyond it each seed's run sees its own candidates, so no run
stands for another. docs/baselines.md measures it against one run per seed.
"""

from __future__ import annotations

import dataclasses
import time

import gtsam
import numpy as np
from numpy.typing import NDArray

from deformap import scoring
from deformap.config import Config
from deformap.loopmodel import INLIER_WEIGHT
from deformap.hypotheses import CorrespondenceSet, Hypothesis, pair_codes
from deformap.maps import Map
from deformap.methods.registry import register_method
from deformap.methods.result import RankedHypotheses
from deformap.methods.run_state import MethodRun
from deformap.methods.solved import hypothesis_from_values

ORIGIN = "gnc"


def candidates_for_seed(seed: Hypothesis, pairs: NDArray[np.int64], cap: int) -> NDArray[np.int64]:
    """Indices into C of the loop candidates of one seed: all of C, or the ``cap`` pairs closest
    together (metres) in the seed's rigid alignment, in C's order (descriptor distance)."""
    if pairs.shape[0] <= cap:
        return np.arange(pairs.shape[0])
    apart = scoring.pair_distances(seed.merged_query, seed.merged_reference, pairs)
    return np.sort(np.argsort(apart, kind="stable")[:cap])


def trusted_at_start(seed: Hypothesis, pairs: NDArray[np.int64], config: Config) -> NDArray[np.bool_]:
    """Which ``pairs`` a run from ``seed`` starts with weight 1: those within D
    (``config.match_radius_m``, metres) in the seed's rigid alignment."""
    return scoring.pair_distances(seed.merged_query, seed.merged_reference, pairs) <= config.match_radius_m


def _gnc_params(config: Config, known_inliers: int) -> gtsam.GncGaussNewtonParams:
    base = gtsam.GaussNewtonParams()
    base.setMaxIterations(config.gnc.inner_iterations)
    params = gtsam.GncGaussNewtonParams(base)
    params.setLossType(gtsam.GncLossType.TLS)
    params.setKnownInliers(list(range(known_inliers)))
    return params


def covering_run(seed: Hypothesis, runs: list[Hypothesis], pairs: NDArray[np.int64], config: Config) -> Hypothesis | None:
    """The first of ``runs`` (gnc hypotheses, failed ones included) whose accepted inliers hold
    ``seed``'s own pair and every pair of C within D (``config.match_radius_m``, metres) in the
    seed's rigid alignment; None when there is none, or when C holds more than
    ``config.gnc.max_candidates`` pairs (each seed then runs on candidates of its own)."""
    if pairs.shape[0] > config.gnc.max_candidates:
        return None
    size = seed.merged_reference.shape[0]  # R: pair codes q * R + r
    near = trusted_at_start(seed, pairs, config)
    wanted = np.union1d(pair_codes(pairs[near], size), pair_codes(np.asarray([seed.seed_pair]), size))
    for h in runs:
        if h.ok and np.isin(wanted, pair_codes(h.constraints, size)).all():
            return h
    return None


def run_gnc(run: MethodRun, seed: Hypothesis, index: int) -> Hypothesis:
    """GNC from one seed (steps of the module docstring); a failed solve gives a failed hypothesis."""
    started = time.perf_counter()
    config, graph = run.config, run.graph
    pairs = run.correspondences.pairs
    chosen = candidates_for_seed(seed, pairs, config.gnc.max_candidates)
    loops = pairs[chosen]
    factors = graph.graph_with(loops)
    known = factors.size() - loops.shape[0]  # the shared factors come first in graph_with
    initial = graph.gtsam_values(seed.merged_query, seed.merged_reference)  # GNC is gtsam's, whatever the solver
    near = trusted_at_start(seed, loops, config)
    weights = np.concatenate([np.ones(known), near.astype(np.float64)])
    values, failed, accepted = None, None, np.zeros(0, dtype=np.int64)
    try:
        optimizer = gtsam.GncGaussNewtonOptimizer(factors, initial, _gnc_params(config, known))
        optimizer.setInlierCostThresholdsAtProbability(config.pcm.probability)
        optimizer.setWeights(weights)
        values = optimizer.optimize()
        final = np.asarray(optimizer.getWeights(), dtype=np.float64)[known:]
        accepted = chosen[final > INLIER_WEIGHT]
        poses = np.asarray(gtsam.utilities.extractPose2(values), dtype=np.float64)
        if not np.isfinite(poses).all():
            values, failed = None, "non-finite GNC solution"
    except RuntimeError as exc:  # gtsam's indeterminate-system exceptions and kin
        failed = "GNC solve failed: " + " ".join(str(exc).split())[:200]
    distances = run.correspondences.distances
    constraints = pairs[accepted[np.argsort(distances[accepted], kind="stable")]]
    return hypothesis_from_values(index, graph, constraints, seed, ORIGIN, values, failed, config, pairs,
                                  seconds=time.perf_counter() - started)


@register_method("gnc", "graduated non-convexity (TLS, Yang et al. 2020) over C as loop candidates, one run per seed's basin")
def gnc(query: Map, reference: Map, retrieval: CorrespondenceSet, config: Config | None = None) -> RankedHypotheses:
    """One GNC hypothesis per seed, ranked by inlier count, then score (module docstring)."""
    config = config or Config()
    run = MethodRun(query, reference, retrieval, config)
    seeds = run.make_seeds()
    hypotheses: list[Hypothesis] = []
    for i, seed in enumerate(seeds):
        basin = covering_run(seed, hypotheses, run.correspondences.pairs, config) if config.gnc.skip_covered_seeds \
            else None
        hypotheses.append(run_gnc(run, seed, i) if basin is None else
                          dataclasses.replace(basin, index=i, seed_pair=seed.seed_pair,
                                              seed_distance=seed.seed_distance, solve_seconds=0.0))

    def key(h: Hypothesis) -> tuple[int, ...]:
        return (1, 0, 0, h.index) if not h.ok else (0, -h.constraints.shape[0], -int(h.score or 0), h.index)

    return run.result("gnc", sorted(hypotheses, key=key))
