"""Compact binary codes of descriptors (docs/design.md, "Retrieval", binary codes).

Method: the code of an image is made of its first ``bits`` PCA coordinates (the leading
principal directions of the reference descriptors), each thresholded at the median of that
coordinate over the reference images: bit ``j`` is 1 iff coordinate ``j`` is above the reference
median. Each bit therefore splits the reference set in two halves (exactly, when the coordinate
has no ties at the median), so the reference codes spread over the hash table's buckets instead of
piling into a few. The threshold is placed in the gap between the two middle reference values
(:func:`median_split`), never on or next to a value, and the projection is accumulated in
float64 (:meth:`Pca.transform`), so copies of one image share a code whatever the batch or BLAS
kernel. Bit ``j`` is stored as bit ``j`` (value ``2**j``) of an int64 key, so a code of up to 62
bits is one integer and Hamming distances are popcounts of XORs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from deformap.retrieval.pca import Pca

TIE_STEPS = 8
"""Neighbouring reference values closer than this many float32 steps (of the larger of the two)
are one value to :func:`median_split`: a threshold never falls between them, and stays more than
half as many steps from every value."""
_TIE_FLOOR = 2.0**-20
"""The smallest magnitude whose float32 step :func:`median_split` counts in, as a fraction of
the column's largest: values near zero carry the rounding error of the large ones they were
summed from."""


@dataclass(frozen=True, eq=False)
class BinaryProjection:
    """Descriptor -> ``bits``-bit code: leading PCA coordinates thresholded at reference medians.

    Attributes:
        pca: the PCA fitted on the reference descriptors (its first ``bits`` directions are used).
        thresholds: (bits,) float32 reference median of each of those coordinates (see
            :func:`median_split`).
    """

    pca: Pca
    thresholds: NDArray[np.float32]

    @property
    def bits(self) -> int:
        return int(self.thresholds.shape[0])

    def encode_projected(self, projected: ArrayLike) -> NDArray[np.int64]:
        """(N,) int64 codes of (N, k) PCA coordinates (only the first ``bits`` columns are read)."""
        z = np.asarray(projected)[:, : self.bits]
        weights = np.left_shift(np.int64(1), np.arange(self.bits, dtype=np.int64))
        return (z > self.thresholds).astype(np.int64) @ weights

    def encode(self, descriptors: ArrayLike) -> NDArray[np.int64]:
        """(N,) int64 codes of (N, D) descriptors."""
        return self.encode_projected(self.pca.transform(descriptors))


def fit_binary_projection(pca: Pca, reference_projected: ArrayLike, bits: int) -> BinaryProjection:
    """Thresholds for a ``bits``-bit code from the reference images' PCA coordinates (N, k), k >= bits."""
    z = np.asarray(reference_projected)
    if not 1 <= bits <= min(z.shape[1], 62):
        raise ValueError(f"code of {bits} bits from {z.shape[1]} PCA coordinates")
    thresholds = median_split(z[:, :bits])
    thresholds.setflags(write=False)
    return BinaryProjection(pca=pca, thresholds=thresholds)


def median_split(values: ArrayLike) -> NDArray[np.float32]:
    """Per column of (N, b) values, a threshold with (as near as possible) half the values above it.

    The threshold lies midway between the two middle sorted values (the median, for even N).
    Neighbouring values closer together than :data:`TIE_STEPS` float32 steps (of the larger of
    the two) count as ties: copies of one image whose projections rounded differently. Where the
    middle values tie, the threshold moves to the nearest wider gap, and a column without one gets
    a threshold above all its values (every bit 0). So every value is more than ``TIE_STEPS / 2``
    of its own float32 steps from its threshold, and a value that differs from it by a rounding
    step (the same image projected in another batch or by another BLAS kernel,
    :meth:`Pca.transform`) gets the same bit: identical descriptors always get identical codes.
    """
    z = np.sort(np.asarray(values, dtype=np.float32), axis=0)
    n, b = z.shape
    if n == 0:
        return np.zeros(b, dtype=np.float32)
    z64 = z.astype(np.float64)
    # Steps of values near 0 are tiny while their rounding error is not: steps of at least
    # _TIE_FLOOR of the column's largest magnitude (float64 accumulation errors stay below that).
    floor = np.abs(z).max(axis=0) * np.float32(_TIE_FLOOR)

    def tie(*near: NDArray[np.float32]) -> NDArray[np.float64]:
        magnitude = np.maximum.reduce([np.abs(v) for v in near] + [np.broadcast_to(floor, near[0].shape)])
        return TIE_STEPS * np.spacing(magnitude.astype(np.float32)).astype(np.float64)

    above_all = z64[-1] + tie(z[-1])
    if n < 2:
        return above_all.astype(np.float32)
    gaps = (z64[1:] - z64[:-1]) > tie(z[1:], z[:-1])  # gaps[j - 1]: a split is possible between rows j-1 and j
    split = np.arange(1, n)[:, None]
    badness = np.where(gaps, np.abs(split - n // 2), n + 1)
    j = badness.argmin(axis=0) + 1
    cols = np.arange(b)
    midpoint = 0.5 * (z64[j - 1, cols] + z64[j, cols])
    return np.where(gaps.any(axis=0), midpoint, above_all).astype(np.float32)


def popcount(values: ArrayLike) -> NDArray[np.int64]:
    """Number of set bits of each non-negative int64."""
    v = np.asarray(values, dtype=np.int64)
    if hasattr(np, "bitwise_count"):  # numpy >= 2.0
        return np.bitwise_count(v).astype(np.int64)
    as_bytes = v.astype("<i8").view(np.uint8).reshape(*v.shape, 8)
    table = np.array([bin(i).count("1") for i in range(256)], dtype=np.int64)
    return table[as_bytes].sum(axis=-1)


def hamming(a: ArrayLike, b: ArrayLike) -> NDArray[np.int64]:
    """Hamming distance between codes (broadcasting)."""
    return popcount(np.bitwise_xor(np.asarray(a, dtype=np.int64), np.asarray(b, dtype=np.int64)))
