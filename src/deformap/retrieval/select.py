"""From scored candidate pairs to the image correspondences C and the seeds (docs/design.md,
"Retrieval", step 4, and "Seeds"). Ties in L2 are broken by query index, then reference index, so results are
deterministic.

Two entry points with the same answer: :func:`nearest_per_query` takes any list of pairs;
:func:`nearest_per_row` takes a fixed number of candidates per query image as a (Q, k) matrix,
the shape of the ``exact`` and ``ann`` candidates, and sorts each row on its own (5x faster on
2,600 x 20 candidates: 3.3 ms against 17 ms, no global three-key sort of all Q x k pairs).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def nearest_per_query(query: NDArray[np.int64], reference: NDArray[np.int64], distance: NDArray[np.float64],
                      per_query: int) -> NDArray[np.int64]:
    """Indices of the pairs kept: each query's ``per_query`` smallest distances, in the order of C
    (L2 ascending, then query, then reference)."""
    if query.size == 0:
        return np.zeros(0, dtype=np.int64)
    by_query = np.lexsort((reference, distance, query))
    q_sorted = query[by_query]
    rank = np.arange(q_sorted.size) - np.searchsorted(q_sorted, q_sorted, side="left")
    kept = by_query[rank < per_query]
    order = np.lexsort((reference[kept], query[kept], distance[kept]))
    return kept[order].astype(np.int64)


def nearest_per_row(reference: NDArray[np.int64], distance: NDArray[np.float64],
                    per_query: int) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
    """C from (Q, k) candidates, row i being query image i's: (query, reference, distance) of each
    row's ``per_query`` smallest distances, in the order of C. The same pairs in the same order as
    :func:`nearest_per_query` on the flattened rows (a test checks it, ties included).

    Each row is sorted by (distance, reference); the kept (Q, per_query) block, flattened query by
    query, is then sorted stably by distance alone, which leaves equal distances in query order and,
    within a query, in reference order."""
    n_q, k = distance.shape
    if n_q == 0 or k == 0 or per_query <= 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty.copy(), np.zeros(0, dtype=np.float64)
    keep = min(per_query, k)
    by_row = np.lexsort((reference, distance), axis=-1)[:, :keep]
    ref = np.take_along_axis(reference, by_row, axis=1).reshape(-1)
    dist = np.take_along_axis(distance, by_row, axis=1).reshape(-1)
    order = np.argsort(dist, kind="stable")
    query = np.repeat(np.arange(n_q, dtype=np.int64), keep)
    return query[order], ref[order].astype(np.int64), dist[order]
