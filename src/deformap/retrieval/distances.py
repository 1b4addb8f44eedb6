"""L2 distances between full descriptors: for listed pairs (the re-rank) and exhaustively (the
brute-force oracle). Both paths compute every reported distance with :func:`pair_l2`, so a pair
found by both gets the same value to the last bit.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

# Rows of gathered descriptors processed at once: bounds the temporary to about 32 MB.
_CHUNK_BYTES = 1 << 25
# Reference images per column block of the exhaustive ranking (64 MB of 4,096-d float32 rows).
_REFERENCE_BLOCK = 4096
# The re-rank's gathered rows: two reused buffers of this size stay in cache; fresh 32 MB
# temporaries per chunk cost more in page faults than the arithmetic (measured 2x slower).
_PAIR_CHUNK_BYTES = 1 << 19


def pair_l2(query_descriptors: NDArray[np.float32], reference_descriptors: NDArray[np.float32],
            query: ArrayLike, reference: ArrayLike) -> NDArray[np.float64]:
    """(n,) float64 L2 distance between ``query_descriptors[query[i]]`` and
    ``reference_descriptors[reference[i]]``.

    Differences are taken in float32 (exact up to one rounding) and squared sums accumulated in
    float64, so near-duplicates get accurate small distances (no |a|^2 + |b|^2 - 2ab cancellation).
    """
    qi = np.asarray(query, dtype=np.int64)
    ri = np.asarray(reference, dtype=np.int64)
    for idx, rows, role in ((qi, query_descriptors.shape[0], "query"), (ri, reference_descriptors.shape[0], "reference")):
        if idx.size and (idx.min() < 0 or idx.max() >= rows):  # checked once: the gathers below clip
            raise IndexError(f"pair_l2: {role} index out of range [0, {rows})")
    out = np.empty(qi.size, dtype=np.float64)
    dim = query_descriptors.shape[1]
    step = max(1, _PAIR_CHUNK_BYTES // (4 * max(dim, 1)))
    rows = min(step, qi.size)
    a = np.empty((rows, dim), dtype=np.float32)
    b = np.empty((rows, dim), dtype=np.float32)
    for start in range(0, qi.size, step):  # chunks of pairs, not a loop over query images
        stop = min(start + step, qi.size)
        n = stop - start
        # mode="clip" lets numpy write straight into the buffer ("raise" buffers a copy); the
        # indices were range-checked above.
        np.take(query_descriptors, qi[start:stop], axis=0, out=a[:n], mode="clip")
        np.take(reference_descriptors, ri[start:stop], axis=0, out=b[:n], mode="clip")
        diff = np.subtract(a[:n], b[:n], out=a[:n])
        np.square(diff, out=diff)
        out[start:stop] = diff.sum(axis=1, dtype=np.float64)
    return np.sqrt(out, out=out)


class ExhaustiveL2:
    """Reference descriptors prepared for exhaustive L2 ranking: centred on their mean (which
    leaves distances unchanged and shrinks the norms, so the expansion |q|^2 + |r|^2 - 2 q.r loses
    less to cancellation), with half their squared norms. Built once per reference map."""

    def __init__(self, reference_descriptors: NDArray[np.float32]) -> None:
        self.mean = reference_descriptors.mean(axis=0, dtype=np.float64).astype(np.float32)
        self.centred = reference_descriptors - self.mean
        self.half_sq = (0.5 * np.einsum("ij,ij->i", self.centred, self.centred, dtype=np.float64)).astype(np.float32)

    @property
    def nbytes(self) -> int:
        return int(self.mean.nbytes + self.centred.nbytes + self.half_sq.nbytes)

    def nearest(self, query_descriptors: NDArray[np.float32], k: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
        """Candidate pairs (query, reference): a superset of each query's ``k`` nearest references
        (``2k`` per query, at most R), ranked by a float32 matrix product (single-precision BLAS,
        as fast as exhaustive search gets; faiss's ``IndexFlatL2`` does the same product). The
        caller re-scores them with :func:`pair_l2` and cuts to ``k``, so ties and rounding are
        decided exactly as on every other path. The float32 ranking errs by about 1e-7 of the
        squared norms; a true k-th neighbour is lost only if ``k`` other references lie within
        that of it, which the ``2k`` margin covers."""
        n_q, n_r = query_descriptors.shape[0], self.centred.shape[0]
        keep = min(n_r, 2 * k)
        if n_q == 0 or n_r == 0 or keep == 0:
            empty = np.zeros(0, dtype=np.int64)
            return empty, empty.copy()
        # Tiles of (query rows x reference columns): each product's inputs stay in cache, and the
        # score tile is bounded (about 32 MB); a large reference is swept in column blocks whose
        # best ``keep`` per row are merged (as faiss's flat index does), instead of streaming the
        # whole reference from memory for every few query rows.
        cols = min(n_r, _REFERENCE_BLOCK)
        rows = max(1, min(n_q, _CHUNK_BYTES // (4 * cols)))
        picked = np.empty((n_q, keep), dtype=np.int64)
        for start in range(0, n_q, rows):  # blocks of query rows bound the distance matrix's memory
            q = query_descriptors[start : start + rows] - self.mean
            found_ids, found_scores = [], []
            for first in range(0, n_r, cols):
                ref = self.centred[first : first + cols]
                # |q - r|^2 / 2 - |q|^2 / 2 = |r|^2 / 2 - q.r: |q|^2 is constant per row, not needed to rank
                score = q @ ref.T
                np.subtract(self.half_sq[None, first : first + ref.shape[0]], score, out=score)
                if keep < ref.shape[0]:
                    best = np.argpartition(score, keep - 1, axis=1)[:, :keep]
                else:
                    best = np.broadcast_to(np.arange(ref.shape[0]), score.shape)
                found_ids.append(best + first)
                found_scores.append(np.take_along_axis(score, best, axis=1))
            ids, scores = np.hstack(found_ids), np.hstack(found_scores)
            if ids.shape[1] > keep:
                best = np.argpartition(scores, keep - 1, axis=1)[:, :keep]
                ids = np.take_along_axis(ids, best, axis=1)
            picked[start : start + rows] = ids
        query = np.repeat(np.arange(n_q, dtype=np.int64), keep)
        return query, picked.reshape(-1)


def nearest_references(query_descriptors: NDArray[np.float32], reference_descriptors: NDArray[np.float32],
                       k: int) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Exact k-NN (L2) of every query among all references, as candidate pairs (query, reference):
    :meth:`ExhaustiveL2.nearest` without keeping the prepared references."""
    return ExhaustiveL2(reference_descriptors).nearest(query_descriptors, k)
