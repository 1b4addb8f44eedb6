"""Hypotheses made by solving the merged pose graph with a given set of loops, shared by the
baselines that choose their loops all at once (``pcm``, ``gnc``) rather than one at a time."""

from __future__ import annotations

import time

import gtsam
import numpy as np
from numpy.typing import NDArray

from deformap import scoring
from deformap.config import Config
from deformap.hypotheses import Hypothesis, frozen_array, score_merged
from deformap.posegraph import MergedPoseGraph


def hypothesis_from_values(index: int, graph: MergedPoseGraph, constraints: NDArray[np.int64], start: Hypothesis,
                           origin: str, values: gtsam.Values | None, failed: str | None, config: Config,
                           pairs: NDArray[np.int64], iterations: int = 0, seconds: float = 0.0) -> Hypothesis:
    """A hypothesis with ``constraints`` as its loops and ``values`` as its merged map (None with
    ``failed`` set for a failed solve), descending from the rigid alignment ``start``."""
    common = dict(index=index, constraints=frozen_array(np.asarray(constraints).reshape(-1, 2), np.int64),
                  seed_pair=start.seed_pair, seed_distance=start.seed_distance, origin=origin,
                  generation=1, solve_iterations=iterations, solve_seconds=seconds)
    if values is None:
        none = np.full(graph.query_size, scoring.NO_MATCH, dtype=np.int64)
        return Hypothesis(merged_query=None, merged_reference=None, correspondences=frozen_array(none, np.int64),
                          score=None, failed=failed or "no solution", **common)  # type: ignore[arg-type]
    merged_query, merged_reference = graph.poses_from_values(values)
    score, corr = score_merged(merged_query, merged_reference, pairs, config)
    return Hypothesis(merged_query=frozen_array(merged_query, np.float64),
                      merged_reference=frozen_array(merged_reference, np.float64),
                      correspondences=frozen_array(corr, np.int64), score=score, values=values,
                      **common)  # type: ignore[arg-type]


def solved_hypothesis(index: int, graph: MergedPoseGraph, constraints: NDArray[np.int64], start: Hypothesis,
                      origin: str, config: Config, pairs: NDArray[np.int64]) -> Hypothesis:
    """Solve the merged graph with ``constraints`` as loops from the rigid alignment ``start``."""
    started = time.perf_counter()
    initial = graph.values_from_poses(start.merged_query, start.merged_reference)
    outcome = graph.solve(constraints, initial)
    return hypothesis_from_values(index, graph, constraints, start, origin, outcome.values, outcome.failed,
                                  config, pairs, outcome.iterations, time.perf_counter() - started)
