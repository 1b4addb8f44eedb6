"""The outcome of retrieval: image correspondences C, seeds and diagnostic counters."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class RetrievalResult:
    """Image correspondences between a query and a reference map (indices are pose indices).

    Attributes:
        pairs: (n, 2) int64 (query index, reference index): the image correspondences C, sorted
            by L2 ascending (ties by query, then reference index).
        distances: (n,) float64 distance of each pair: the L2 distance between the full descriptors,
            except for the ``sequence`` front-end, whose distance is the mean L2 over the best
            matching window of neighbours (docs/retrieval.md).
        seeds: (k, 2) int64, the k = min(config.retrieval.seeds, n) pairs of C with the smallest L2, best first.
        seed_distances: (k,) float64 their L2 distances.
        queries: number of query images.
        queries_with_candidates: query images with at least one pair in C.
        buckets_probed: hash-table lookups, (query, bucket) pairs (0 on the brute-force path).
        candidates_compared: (query, reference) pairs whose full-descriptor L2 was computed to
            rank them (Q x R on the brute-force path).
        buckets_dropped: lookups that found a bucket over ``bucket_cap`` and ignored it.
        front_end: the registered name of the front-end that produced it (``Config.retrieval``).
        seconds_fit: wall seconds spent building the reference index (PCA, codes, tables), once per
            reference map: a search on a prebuilt index reports the build it used.
        seconds_search: wall seconds spent searching all query images (projection, probing,
            re-rank, selection).
        l2_distances: (n,) float64 L2 distance between the full descriptors of each pair of C, in
            descriptor units: the same array as ``distances`` except for the ``sequence``
            front-end, whose ``distances`` are window scores. Use it for thresholds in
            descriptor units; ``distances`` gives the order of C.
        l2_grid: (Q, R) float32 L2 distances between every query and every reference descriptor
            when the front-end computed the whole matrix at once (``sequence`` on maps of up to
            a few thousand images), else None; a method that needs the grid reads it here
            instead of computing it again (``robust``'s guided augmentation). Left out of
            comparisons, of :meth:`to_dict` and of pickles (a result sent to another process
            arrives without it).
    """

    pairs: NDArray[np.int64]
    distances: NDArray[np.float64]
    seeds: NDArray[np.int64]
    seed_distances: NDArray[np.float64]
    queries: int
    queries_with_candidates: int
    buckets_probed: int
    candidates_compared: int
    buckets_dropped: int
    front_end: str = "paper"
    seconds_fit: float = 0.0
    seconds_search: float = 0.0
    l2_distances: NDArray[np.float64] | None = None
    l2_grid: NDArray[np.float32] | None = field(default=None, repr=False, compare=False)

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["l2_grid"] = None  # megabytes a receiving process can compute if it needs them
        return state

    def __post_init__(self) -> None:
        for name in ("pairs", "distances", "seeds", "seed_distances", "l2_distances"):
            if name == "l2_distances" and self.l2_distances is None:  # the same array as distances
                object.__setattr__(self, name, self.distances)
                continue
            arr = getattr(self, name)
            if arr.flags.writeable:
                arr = arr.copy()
                arr.setflags(write=False)
                object.__setattr__(self, name, arr)

    @property
    def correspondences(self) -> int:
        """|C|, the number of image correspondences."""
        return int(self.pairs.shape[0])

    def to_dict(self, include_pairs: bool = False, include_timing: bool = False) -> dict[str, Any]:
        """The counters, seeds and front-end name, JSON-ready (``seeds`` as [[q, r, distance], ...]).

        With ``include_pairs`` also all of C: ``pairs`` ([[q, r], ...], sorted by distance) and
        ``distances``; with ``include_timing`` ``seconds_fit`` and ``seconds_search`` (the
        ``retrieve --json`` keys of docs/retrieval.md). Both are off by default so that the record
        beside a match stays small and free of wall-clock values.
        """
        out: dict[str, Any] = {
            "queries": int(self.queries),
            "queries_with_candidates": int(self.queries_with_candidates),
            "correspondences": self.correspondences,
            "seeds": [[int(q), int(r), float(d)] for (q, r), d in zip(self.seeds, self.seed_distances)],
            "buckets_probed": int(self.buckets_probed),
            "candidates_compared": int(self.candidates_compared),
            "buckets_dropped": int(self.buckets_dropped),
            "front_end": self.front_end,
        }
        if include_timing:
            out["seconds_fit"] = float(self.seconds_fit)
            out["seconds_search"] = float(self.seconds_search)
        if include_pairs:
            out["pairs"] = self.pairs.tolist()
            out["distances"] = self.distances.tolist()
            if self.l2_distances is not self.distances:
                out["l2_distances"] = self.l2_distances.tolist()
        return out
