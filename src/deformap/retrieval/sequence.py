"""Front-end ``sequence``: pairs scored by the descriptor distances of their neighbours along both
maps, in the spirit of SeqSLAM (M. Milford and G. Wyeth, "SeqSLAM: Visual route-based navigation
for sunny summer days and stormy winter nights", ICRA 2012).

A single image pair can look alike by accident (an alias); a true pair is usually surrounded by
true pairs, because both robots travelled through the place. Both maps are down-sampled to about
one pose per ``pose_spacing_m`` of travel, so the neighbours of a true pair (q, r) are
(q + k, r + k) when both travelled the same way and (q + k, r - k) when they travelled it in
opposite directions. The front-end:

1. computes the L2 distance matrix between all query and reference descriptors (float32 matrix
   products on centred data, in blocks of query rows);
2. with ``sequence_normalise``, contrast-normalises the matrix: each query image's row (minus its
   mean over the reference images, divided by their standard deviation: SeqSLAM's contrast
   enhancement taken over the whole row), then each reference image's column of the result the
   same way, so that an image, of either map, that is close to every place does not win
   everywhere (normalising the columns too doubled the true pairs on the ``--seed 1`` synthetic
   benchmark against rows alone; docs/retrieval.md);
3. scores each pair by the mean of those values over the window k = -w..w
   (w = ``sequence_window``) along the forward diagonal and along the backward one, and keeps the
   better of the two directions (a neighbour beyond either map's end counts as an average value,
   so a pair at an end, with less sequence to support it, is not favoured);
4. keeps each query image's ``per_query`` best-scored pairs as C, and the ``seeds`` best overall.

The ``distances`` of the result are these scores (lower is better): contrast-normalised units when
normalised (negative for pairs better than average), else mean L2; ``l2_distances`` holds each
pair's plain descriptor L2 (for thresholds in descriptor units).
The cost is that of exact search (every pair's distance) plus two passes of 2w + 1 shifted sums
over the distance matrix.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from deformap.config import Config
from deformap.retrieval.common import as_descriptors, assemble, check_pair
from deformap.retrieval.distances import pair_l2
from deformap.retrieval.registry import register_front_end
from deformap.retrieval.result import RetrievalResult

# Query rows per block bound the distance matrix held at once to about this many float32 values.
_BLOCK_VALUES = 1 << 23
# Bytes of the forward and backward window sums of one band of rows in sequence_scores: a band and
# the rows it reads stay in a core's L2 cache through all 2 w + 1 offsets, instead of every offset
# streaming the whole matrix (a 2,618 x 2,632 matrix: 0.55 s -> 0.15 s; docs/retrieval.md).
_SCORE_BAND_BYTES = 1 << 20


def normalise_rows(distance: NDArray[np.float32]) -> NDArray[np.float32]:
    """Each row minus its mean, divided by its standard deviation (a constant row becomes 0)."""
    mean = distance.mean(axis=1, keepdims=True, dtype=np.float64)
    spread = distance.std(axis=1, keepdims=True, dtype=np.float64)
    out = (distance - mean) / np.where(spread > 0, spread, 1.0)
    return out.astype(np.float32)


def sequence_scores(values: NDArray[np.float32], first_row: int, rows: int, window: int,
                    neutral: float) -> NDArray[np.float32]:
    """Sequence scores of query rows ``first_row .. first_row + rows`` from the (per-pair) values of
    query rows ``first_row - window .. first_row + rows + window`` (clipped to the map), against all R
    references: the better (lower) of the forward and backward means over the 2 window + 1 offsets.
    A neighbour beyond either map's end counts as ``neutral`` (the average value: 0 after
    normalisation), so a pair near an end, with less sequence to support it, is not favoured."""
    n_ref = values.shape[1]
    top = first_row - max(first_row - window, 0)  # context rows available above the block
    padded = np.full((rows + 2 * window, n_ref + 2 * window), neutral, dtype=np.float32)
    start = window - top
    padded[start : start + values.shape[0], window : window + n_ref] = values
    out = np.empty((rows, n_ref), dtype=np.float32)
    band = max(1, _SCORE_BAND_BYTES // (8 * max(n_ref, 1)))
    for first in range(0, rows, band):  # bands of rows: the same sums, in the same order, per element
        last = min(first + band, rows)
        forward = np.zeros((last - first, n_ref), dtype=np.float32)
        backward = np.zeros((last - first, n_ref), dtype=np.float32)
        for k in range(-window, window + 1):  # 2w + 1 shifted slices: a loop over offsets, not poses
            row = slice(window + k + first, window + k + last)
            forward += padded[row, window + k : window + k + n_ref]
            backward += padded[row, window - k : window - k + n_ref]
        np.minimum(forward, backward, out=out[first:last])
        out[first:last] /= 2 * window + 1
    return out


def rank_matrix(distance: ArrayLike, config: Config) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
    """Candidate pairs and their sequence scores from a whole (Q, R) distance matrix (rows: query
    images in travel order, columns: reference images in travel order): contrast normalisation
    (``sequence_normalise``), window means along both diagonals, each row's best ``2 per_query``.
    What :meth:`SequenceIndex.search` computes after the distance matrix; returns (query,
    reference, score) arrays for :func:`deformap.retrieval.common.assemble`."""
    values = np.ascontiguousarray(distance, dtype=np.float32)
    n_q, n_r = values.shape
    if config.retrieval.sequence.normalise:
        values = normalise_rows(values)
        mean, spread = column_statistics(values, values, normalise_rows, n_q)
        values = (values - mean) / spread
    neutral = 0.0 if config.retrieval.sequence.normalise else float(values.mean(dtype=np.float64))
    scores = sequence_scores(values, 0, n_q, config.retrieval.sequence.window, neutral)
    keep = min(n_r, 2 * config.retrieval.per_query)
    top = _top_per_row(scores, keep)
    qi = np.repeat(np.arange(n_q, dtype=np.int64), keep)
    return qi, top.reshape(-1), np.take_along_axis(scores, top, axis=1).reshape(-1).astype(np.float64)


def _top_per_row(scores: NDArray[np.float32], k: int) -> NDArray[np.int64]:
    """Column indices of each row's ``k`` smallest scores (a superset is fine: ties are settled by
    the caller's deterministic selection)."""
    if k >= scores.shape[1]:
        return np.broadcast_to(np.arange(scores.shape[1]), scores.shape).copy()
    return np.argpartition(scores, k - 1, axis=1)[:, :k].astype(np.int64)


@dataclass(frozen=True, eq=False)
class SequenceIndex:
    """The ``sequence`` index of one reference map: its descriptors centred on their mean.

    Attributes:
        name: the reference map's name.
        config: ``sequence_window``, ``sequence_normalise``, ``per_query``, ``seeds``.
        descriptors: (R, D) float32 reference descriptors, rows in travel order.
        mean: (D,) float32 their mean (subtracted from both sides before the matrix product).
        centred: (R, D) float32 descriptors minus ``mean``.
        squared_norms: (R,) float32 squared norms of ``centred``.
        seconds_fit: wall seconds of the build.
    """

    name: str
    config: Config
    descriptors: NDArray[np.float32]
    mean: NDArray[np.float32]
    centred: NDArray[np.float32]
    squared_norms: NDArray[np.float32]
    seconds_fit: float = 0.0
    front_end: str = "sequence"

    @property
    def size(self) -> int:
        return int(self.descriptors.shape[0])

    def index_nbytes(self) -> int:
        """The centred copy of the descriptors and their norms."""
        return int(self.centred.nbytes + self.squared_norms.nbytes)

    def _l2(self, centred_query: NDArray[np.float32]) -> NDArray[np.float32]:
        """(n, R) float32 L2 distances of centred query rows to every reference image."""
        sq = np.einsum("ij,ij->i", centred_query, centred_query)[:, None] + self.squared_norms[None, :]
        sq -= 2.0 * (centred_query @ self.centred.T)
        return np.sqrt(np.maximum(sq, 0.0, out=sq), out=sq)

    def _normalised(self, distance: NDArray[np.float32]) -> NDArray[np.float32]:
        return normalise_rows(distance) if self.config.retrieval.sequence.normalise else distance

    def _distances(self, centred_query: NDArray[np.float32]) -> NDArray[np.float32]:
        """(n, R) float32 L2 distances of centred query rows to every reference image, each row
        contrast-normalised with ``sequence_normalise``."""
        return self._normalised(self._l2(centred_query))

    def search(self, query_descriptors: ArrayLike, query_name: str = "query") -> RetrievalResult:
        """Sequence-scored pairs of (Q, D) query descriptors (rows in travel order)."""
        start = time.perf_counter()
        query = as_descriptors(query_descriptors, query_name, "query")
        check_pair(query, self.descriptors, query_name, self.name)
        n_q, n_r, w = query.shape[0], self.size, self.config.retrieval.sequence.window
        keep = min(n_r, 2 * self.config.retrieval.per_query)
        block = max(1, _BLOCK_VALUES // n_r - 2 * w)
        centred = query - self.mean
        grid = self._l2(centred) if n_q <= block else None  # one block: compute once
        whole = None if grid is None else self._normalised(grid)
        columns = column_statistics(whole, centred, self._distances, block)
        neutral = 0.0 if self.config.retrieval.sequence.normalise else float(columns[0].mean(dtype=np.float64))
        picked = np.empty((n_q, keep), dtype=np.int64)
        picked_scores = np.empty((n_q, keep), dtype=np.float32)
        for first in range(0, n_q, block):  # blocks of query rows bound the matrix's memory
            rows = min(block, n_q - first)
            lo, hi = max(first - w, 0), min(first + rows + w, n_q)
            values = whole[lo:hi] if whole is not None else self._distances(centred[lo:hi])
            if self.config.retrieval.sequence.normalise:
                values = (values - columns[0]) / columns[1]
            scores = sequence_scores(values, first, rows, w, neutral)
            top = _top_per_row(scores, keep)
            picked[first : first + rows] = top
            picked_scores[first : first + rows] = np.take_along_axis(scores, top, axis=1)
        qi = np.repeat(np.arange(n_q, dtype=np.int64), keep)
        result = assemble(qi, picked.reshape(-1), picked_scores.reshape(-1).astype(np.float64), n_q, self.config,
                          candidates_compared=n_q * n_r)
        l2 = pair_l2(query, self.descriptors, result.pairs[:, 0], result.pairs[:, 1])
        return dataclasses.replace(result, front_end=self.front_end, seconds_fit=self.seconds_fit,
                                   seconds_search=time.perf_counter() - start, l2_distances=l2, l2_grid=grid)


def column_statistics(whole: NDArray[np.float32] | None, centred_query: NDArray[np.float32],
                      distances: Callable[[NDArray[np.float32]], NDArray[np.float32]],
                      block: int) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Mean and standard deviation (1, R) of every reference column of the row-normalised matrix,
    over all query rows: from ``whole`` when it is at hand, else accumulated block by block."""
    if whole is not None:
        mean = whole.mean(axis=0, keepdims=True, dtype=np.float64)
        spread = whole.std(axis=0, keepdims=True, dtype=np.float64)
    else:
        n_q = centred_query.shape[0]
        total = square = None
        for first in range(0, n_q, block):  # the first of two passes over the blocks
            values = distances(centred_query[first : first + block]).astype(np.float64)
            part, part_sq = values.sum(axis=0, keepdims=True), np.square(values).sum(axis=0, keepdims=True)
            total = part if total is None else total + part
            square = part_sq if square is None else square + part_sq
        mean = total / n_q
        spread = np.sqrt(np.maximum(square / n_q - mean**2, 0.0))
    return mean.astype(np.float32), np.where(spread > 0, spread, 1.0).astype(np.float32)


@register_front_end("sequence", "SeqSLAM-style: every pair scored by the mean (contrast-normalised) distance "
                    "of its neighbours along both maps, both travel directions")
def build_sequence_index(reference_descriptors: ArrayLike, config: Config, name: str = "reference") -> SequenceIndex:
    """Centre (R, D) reference descriptors (rows in travel order) for the distance matrix."""
    start = time.perf_counter()
    ref = as_descriptors(reference_descriptors, name, "reference")
    mean = ref.mean(axis=0, dtype=np.float64).astype(np.float32)
    centred = ref - mean
    norms = np.einsum("ij,ij->i", centred, centred)
    for arr in (mean, centred, norms):
        arr.setflags(write=False)
    return SequenceIndex(name=name, config=config, descriptors=ref, mean=mean, centred=centred,
                         squared_norms=norms, seconds_fit=time.perf_counter() - start)
