"""From scored candidate pairs to the image correspondences C and the seeds (docs/design.md,
"Retrieval", step 4, and "Seeds"). Ties in L2 are broken by query index, then reference index, so results are
deterministic.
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
