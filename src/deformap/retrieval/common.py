"""Input checks and result assembly shared by every retrieval front-end.

Every front-end scores candidate pairs (query, reference) with a distance and hands them to
:func:`assemble`, which keeps each query's ``per_query`` best and takes the ``seeds`` best overall,
with the same deterministic tie-breaking everywhere (distance, then query, then reference index).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from deformap.config import Config
from deformap.errors import RetrievalError
from deformap.retrieval.result import RetrievalResult
from deformap.retrieval.select import nearest_per_query, nearest_per_row


def as_descriptors(descriptors: ArrayLike, name: str, role: str) -> NDArray[np.float32]:
    """(N, D) float32 C-contiguous descriptors, or :class:`RetrievalError` naming the map."""
    arr = np.ascontiguousarray(descriptors, dtype=np.float32)
    if arr.ndim != 2:
        raise RetrievalError(f"{role} map '{name}': descriptors must be a (N, D) array, got shape {arr.shape}")
    if arr.shape[0] == 0:
        raise RetrievalError(f"{role} map '{name}' is empty (0 images): nothing to retrieve")
    if arr.shape[1] == 0:
        raise RetrievalError(f"{role} map '{name}': descriptor dimension is 0")
    # One sum decides for almost every input (a non-finite value makes the sum inf or nan); only
    # when it is not finite (a non-finite value, or finite values overflowing the float32 sum) does
    # the element-wise check run, to say where. 2 ms instead of 4 on 2,600 x 4,096.
    with np.errstate(over="ignore", invalid="ignore"):
        total = arr.sum()
    if not np.isfinite(total) and not np.isfinite(arr).all():
        row = int(np.flatnonzero(~np.isfinite(arr).all(axis=1))[0])
        raise RetrievalError(f"{role} map '{name}': non-finite descriptor at image {row}")
    return arr


def check_pair(query: NDArray[np.float32], reference: NDArray[np.float32], query_name: str,
               reference_name: str) -> None:
    """Raise :class:`RetrievalError` unless the two descriptor sets can be compared."""
    if query.shape[1] != reference.shape[1]:
        raise RetrievalError(
            f"descriptor dimensions differ: query map '{query_name}' has {query.shape[1]}-d descriptors, "
            f"reference map '{reference_name}' has {reference.shape[1]}-d"
        )


def check_pca_inputs(reference: NDArray[np.float32], reference_name: str, config: Config) -> None:
    """A PCA of ``pca_dim`` directions needs that many reference images and dimensions."""
    n, d = reference.shape
    if n < config.retrieval.pca_dim:
        raise RetrievalError(
            f"reference map '{reference_name}' has {n} images, fewer than pca_dim={config.retrieval.pca_dim} "
            f"(the PCA is fitted on the reference images; lower pca_dim or use retrieval 'exact')"
        )
    if d < config.retrieval.pca_dim:
        raise RetrievalError(
            f"reference map '{reference_name}' has {d}-d descriptors, fewer than pca_dim={config.retrieval.pca_dim} "
            f"(lower pca_dim to at most {d})"
        )
    if config.retrieval.code_bits > config.retrieval.pca_dim:
        raise RetrievalError(
            f"code_bits={config.retrieval.code_bits} exceeds pca_dim={config.retrieval.pca_dim}: each bit is one PCA coordinate"
        )


def assemble(query: NDArray[np.int64], reference: NDArray[np.int64], distance: NDArray[np.float64],
             queries: int, config: Config, buckets_probed: int = 0, buckets_dropped: int = 0,
             candidates_compared: int | None = None) -> RetrievalResult:
    """C (each query's ``per_query`` smallest distances) and the seeds from scored candidate pairs.

    ``candidates_compared`` defaults to the number of scored pairs.
    """
    keep = nearest_per_query(query, reference, distance, config.retrieval.per_query)
    return _result(query[keep], reference[keep], distance[keep], queries, config, buckets_probed, buckets_dropped,
                   int(query.size if candidates_compared is None else candidates_compared))


def assemble_rows(reference: NDArray[np.int64], distance: NDArray[np.float64], config: Config,
                  candidates_compared: int | None = None) -> RetrievalResult:
    """:func:`assemble` for a fixed number of candidates per query image: (Q, k) reference indices
    and distances, row i for query image i (:func:`deformap.retrieval.select.nearest_per_row`;
    the same result as :func:`assemble` on the flattened rows). ``candidates_compared`` defaults
    to Q x k."""
    query, ref, dist = nearest_per_row(reference, distance, config.retrieval.per_query)
    return _result(query, ref, dist, distance.shape[0], config, 0, 0,
                   int(distance.size if candidates_compared is None else candidates_compared))


def _result(query: NDArray[np.int64], reference: NDArray[np.int64], distance: NDArray[np.float64], queries: int,
            config: Config, buckets_probed: int, buckets_dropped: int, candidates_compared: int) -> RetrievalResult:
    """The result from C's pairs, already in the order of C."""
    pairs = np.column_stack([query, reference]).astype(np.int64).reshape(-1, 2)
    distances = distance.astype(np.float64)
    k = min(config.retrieval.seeds, pairs.shape[0])
    return RetrievalResult(
        pairs=pairs,
        distances=distances,
        seeds=pairs[:k].copy(),
        seed_distances=distances[:k].copy(),
        queries=int(queries),
        queries_with_candidates=int(np.unique(pairs[:, 0]).size),
        buckets_probed=int(buckets_probed),
        candidates_compared=candidates_compared,
        buckets_dropped=int(buckets_dropped),
    )
