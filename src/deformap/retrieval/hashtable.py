"""The hash table over reference codes and its multi-probe lookup (docs/design.md, "Retrieval", hash table).

A bucket is the set of reference images sharing one code. A query probes every bucket whose code
lies within Hamming distance ``radius`` of its own (``sum_{k<=radius} C(bits, k)`` buckets: 21 for
20 bits at radius 1); buckets holding more than ``cap`` images are ignored: their images are not
candidates and are never compared. The table is three sorted arrays (bucket codes, offsets, sizes)
plus the reference indices grouped by bucket; a batch of queries is answered with one
``searchsorted`` over all (query, probe) codes, with no loop over queries.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from math import comb

import numpy as np
from numpy.typing import ArrayLike, NDArray


def probe_count(bits: int, radius: int) -> int:
    """Number of buckets within Hamming distance ``radius`` of a ``bits``-bit code."""
    return sum(comb(bits, k) for k in range(min(radius, bits) + 1))


def probe_masks(bits: int, radius: int) -> NDArray[np.int64]:
    """XOR masks of every code within Hamming distance ``radius``: 0 first, then 1-bit flips, ..."""
    masks = [0]
    for k in range(1, min(radius, bits) + 1):
        masks.extend(sum(1 << j for j in flips) for flips in itertools.combinations(range(bits), k))
    return np.asarray(masks, dtype=np.int64)


@dataclass(frozen=True)
class Candidates:
    """Candidate (query, reference) pairs from probing, and the probe counters.

    ``query`` and ``reference`` are (n,) int64, grouped by query in ascending order; no pair repeats
    (each reference image lives in exactly one bucket and distinct probes hit distinct buckets).
    ``buckets_probed`` counts (query, probe) lookups, ``buckets_dropped`` those that found a
    bucket over the cap (a bucket probed by five queries counts five times).
    """

    query: NDArray[np.int64]
    reference: NDArray[np.int64]
    buckets_probed: int
    buckets_dropped: int


@dataclass(frozen=True, eq=False)
class HashTable:
    """Reference codes bucketed by exact code.

    Attributes:
        bits: code length.
        keys: (B,) int64 sorted distinct reference codes (one per non-empty bucket).
        starts: (B,) int64 offset of each bucket's first entry in ``members``.
        sizes: (B,) int64 number of reference images in each bucket.
        members: (R,) int64 reference indices grouped by bucket (ascending within a bucket).
    """

    bits: int
    keys: NDArray[np.int64]
    starts: NDArray[np.int64]
    sizes: NDArray[np.int64]
    members: NDArray[np.int64]

    @classmethod
    def build(cls, codes: ArrayLike, bits: int) -> HashTable:
        """Bucket (R,) int64 reference codes of ``bits`` bits."""
        c = np.asarray(codes, dtype=np.int64).reshape(-1)
        members = np.argsort(c, kind="stable").astype(np.int64)
        keys, starts, sizes = np.unique(c[members], return_index=True, return_counts=True)
        arrays = (keys.astype(np.int64), starts.astype(np.int64), sizes.astype(np.int64), members)
        for arr in arrays:
            arr.setflags(write=False)
        return cls(bits, *arrays)

    @property
    def nbytes(self) -> int:
        """Memory held by the table, in bytes."""
        return int(self.keys.nbytes + self.starts.nbytes + self.sizes.nbytes + self.members.nbytes)

    def oversized(self, cap: int) -> int:
        """How many buckets hold more than ``cap`` images."""
        return int((self.sizes > cap).sum())

    def probe(self, query_codes: ArrayLike, radius: int, cap: int) -> Candidates:
        """All reference images in the buckets within ``radius`` of each query code, skipping
        buckets of more than ``cap`` images."""
        q = np.asarray(query_codes, dtype=np.int64).reshape(-1)
        masks = probe_masks(self.bits, radius)
        probes = np.bitwise_xor(q[:, None], masks[None, :]).reshape(-1)
        probed = int(probes.size)
        empty = np.zeros(0, dtype=np.int64)
        if probed == 0 or self.keys.size == 0:
            return Candidates(empty, empty.copy(), probed, 0)
        slot = np.minimum(np.searchsorted(self.keys, probes), self.keys.size - 1)
        hit = self.keys[slot] == probes
        sizes = np.where(hit, self.sizes[slot], 0)
        dropped = sizes > cap
        kept = hit & ~dropped
        probe_query = np.repeat(np.arange(q.size, dtype=np.int64), masks.size)[kept]
        bucket = slot[kept]
        lengths = self.sizes[bucket]
        total = int(lengths.sum())
        # Expand each kept bucket into its members: entry t of bucket b sits at starts[b] + t.
        first_out = np.cumsum(lengths) - lengths
        offsets = np.repeat(self.starts[bucket] - first_out, lengths) + np.arange(total, dtype=np.int64)
        query = np.repeat(probe_query, lengths)
        reference = self.members[offsets]
        return Candidates(query, reference, probed, int(dropped.sum()))
