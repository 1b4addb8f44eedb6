"""A session's revisits: C of a session against itself (its loop-closure candidates).

Matching a session against itself (:func:`deformap.maps.same_session`) looks for the places it
drove again. Every image's nearest images are its own neighbours along the travel, so the search
skips every image ``loop_travel_m`` or less away in travel: :func:`revisit_retrieval`. Used by
:func:`deformap.matching.match` for such a pair (``deformap match S S``, the merge's self pairs).
"""

from __future__ import annotations

import numpy as np

from deformap.config import Config
from deformap.geometry import se2
from deformap.maps import Map
from deformap.retrieval.distances import pair_l2
from deformap.retrieval.result import RetrievalResult

REVISITS = "revisits"
"""The front-end name a session's revisits are recorded under."""

REVISIT_BLOCK_ROWS = 256
"""Query rows per block of the revisit search's distance matrix (bounds its memory)."""

GRID_VALUES = 1 << 23
"""A session of up to this many image pairs (about 2,900 images) keeps its whole float32 distance
matrix in the result (:attr:`RetrievalResult.l2_grid`) for the method's guided augmentation."""


def revisit_retrieval(session: Map, config: Config) -> RetrievalResult:
    """C of a session against itself: each image's ``per_query`` nearest images by L2 (float32
    matrix products on centred descriptors, then each pair's exact distance) among those more
    than ``loop_travel_m`` away in travel (its revisits, never its neighbours), sorted by
    distance, the ``seeds`` best as seeds. The result's ``l2_grid`` holds every pair's distance
    (neighbours infinite) when the session has at most ``GRID_VALUES`` pairs."""
    travel = se2.travel_distance(session.poses)
    desc = session.descriptors
    n, k = len(session), config.retrieval.per_query
    centred = np.asarray(desc - desc.mean(axis=0, dtype=np.float64), dtype=np.float32)
    sq = np.einsum("ij,ij->i", centred, centred)
    grid = np.empty((n, n), dtype=np.float32) if n * n <= GRID_VALUES else None
    qi_parts, ri_parts = [], []
    for start in range(0, n, REVISIT_BLOCK_ROWS):  # blocks of rows, not a loop over images
        stop = min(n, start + REVISIT_BLOCK_ROWS)
        d = sq[start:stop, None] + sq[None, :] - 2.0 * (centred[start:stop] @ centred.T)
        d = np.sqrt(np.maximum(d, 0.0, out=d), out=d)
        near = np.abs(travel[start:stop, None] - travel[None, :]) <= config.loop_travel_m
        d[near] = np.inf
        if grid is not None:
            grid[start:stop] = d
        keep = min(k, n)
        idx = np.argpartition(d, keep - 1, axis=1)[:, :keep] if keep < n else np.tile(np.arange(n), (stop - start, 1))
        valid = np.isfinite(np.take_along_axis(d, idx, axis=1))
        rows = np.repeat(np.arange(start, stop), keep).reshape(-1, keep)
        qi_parts.append(rows[valid])
        ri_parts.append(idx[valid])
    qi = np.concatenate(qi_parts).astype(np.int64) if qi_parts else np.zeros(0, dtype=np.int64)
    ri = np.concatenate(ri_parts).astype(np.int64) if ri_parts else np.zeros(0, dtype=np.int64)
    dist = pair_l2(desc, desc, qi, ri)
    order = np.lexsort((ri, qi, dist))
    pairs = np.column_stack([qi[order], ri[order]]).astype(np.int64).reshape(-1, 2)
    distances = dist[order]
    s = min(config.retrieval.seeds, pairs.shape[0])
    return RetrievalResult(pairs=pairs, distances=distances, seeds=pairs[:s].copy(), seed_distances=distances[:s].copy(),
                           queries=n, queries_with_candidates=int(np.unique(qi).size), buckets_probed=0,
                           candidates_compared=n * n, buckets_dropped=0, front_end=REVISITS, l2_grid=grid)
