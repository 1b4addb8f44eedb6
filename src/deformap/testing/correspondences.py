"""Hand-built image correspondence sets with the shape of a retrieval result, for tests.

The re-ranking reads four arrays of a retrieval result (``pairs``, ``distances``, ``seeds``,
``seed_distances``); :class:`Correspondences` holds just those, so the methods can be tested on a
correspondence set chosen by hand or found by exhaustive search, independently of the retrieval.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from deformap.maps import Map


@dataclass(frozen=True)
class Correspondences:
    """Image correspondences C sorted by descriptor L2 distance ascending, and the K seeds.

    Attributes:
        pairs: (n, 2) int64 pairs (query index, reference index).
        distances: (n,) descriptor L2 distance of each pair.
        seeds: (k, 2) the k pairs of C with the smallest distance (its first k rows).
        seed_distances: (k,) their distances.
    """

    pairs: NDArray[np.int64]
    distances: NDArray[np.float64]
    seeds: NDArray[np.int64]
    seed_distances: NDArray[np.float64]


def from_pairs(pairs: ArrayLike, distances: ArrayLike, seeds: int = 10) -> Correspondences:
    """A correspondence set from pairs and their distances (sorted here; ties keep input order)."""
    p = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    d = np.asarray(distances, dtype=np.float64).reshape(-1)
    if p.shape[0] != d.shape[0]:
        raise ValueError(f"{p.shape[0]} pairs but {d.shape[0]} distances")
    order = np.argsort(d, kind="stable")
    p, d = p[order], d[order]
    return Correspondences(pairs=p, distances=d, seeds=p[:seeds].copy(), seed_distances=d[:seeds].copy())


def brute_force(query: Map, reference: Map, per_query: int = 10, seeds: int = 10) -> Correspondences:
    """Each query image's ``per_query`` nearest reference images by full-descriptor L2 (exhaustive)."""
    q = query.descriptors.astype(np.float64)
    r = reference.descriptors.astype(np.float64)
    d2 = (q * q).sum(1)[:, None] + (r * r).sum(1)[None, :] - 2.0 * q @ r.T
    dist = np.sqrt(np.maximum(d2, 0.0))
    k = min(per_query, r.shape[0])
    nearest = np.argsort(dist, axis=1, kind="stable")[:, :k]
    qi = np.repeat(np.arange(q.shape[0]), k)
    ri = nearest.reshape(-1)
    return from_pairs(np.column_stack([qi, ri]), dist[qi, ri], seeds=seeds)
