"""The support of a seed for the ``robust`` method: the pairs of C that are pairwise consistent
(the PCM cycle test of :mod:`deformap.consistency`) with the seed and with each other.

For a seed ``s`` (one pair of C):

1. its neighbourhood: the pairs of C whose cycle with ``s`` passes the pairwise test (O(n) tests);
   at most ``cap`` of them, so that a dense C (thousands of pairs, e.g. Nordland with exact
   retrieval) costs at most ``cap²`` tests per seed: those with the best retrieval ``rank``
   (lowest first; the seed always), or without a rank those with the smallest cycle error. Far
   from the seed noisy odometry makes the test weak, so many aliased pairs pass there, and the
   smallest cycle errors are then the pairs whose offset happens to cancel the odometry's drift,
   not the true ones: the rank keeps the pairs retrieval trusts most, spread over the overlap;
2. the consistency graph of the neighbourhood (``deformap.consistency.consistency_matrix``);
3. a large clique of it that contains ``s``: the graph's leading eigenvector (power iteration, the
   spectral relaxation of the maximum clique used by CLIPPER, Lusk, Fathian, How, ICRA 2021) orders
   the pairs, and they are added greedily in that order while consistent with every pair chosen.

The result is a set of pairs of which every two are mutually consistent under both maps'
odometry: a false pair that happens to lie near the seed but bends the maps is left out.
Frames and units: pair indices only (query index, reference index); nothing here solves a graph.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from deformap.config import Config
from deformap.consistency import BLOCK_PAIRS, ChainCovariance, PairTests, consistency_matrix, pairwise_mahalanobis_sq, threshold
from deformap.maps import Map

POWER_ITERATIONS = 100
"""Cap on the power iterations of the spectral ordering (it converges in tens on our graphs)."""
CACHE_MAX_PAIRS = 6_000
"""Largest C whose pairwise test results are kept between the seeds of one task (an (n, n)
boolean matrix twice over: 72 MB at this size); a larger C is tested afresh per seed."""
POWER_TOL = 1e-10
"""Stop the power iteration when no entry of the unit eigenvector estimate moves more than this."""


def spectral_order(adjacency: NDArray[np.bool_]) -> NDArray[np.int64]:
    """Vertices ordered by their entry in the leading eigenvector of ``A + I`` (largest first).

    ``A + I`` is non-negative with a positive diagonal, so the power iteration from the all-ones
    vector converges to its Perron vector, whose mass sits on the densest consistent group.
    Ties (e.g. a disconnected vertex) keep index order: the result is deterministic.
    """
    n = adjacency.shape[0]
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    a = adjacency.astype(np.float64)
    x = np.full(n, 1.0 / np.sqrt(n))
    for _ in range(POWER_ITERATIONS):
        y = a @ x + x
        y /= np.linalg.norm(y)
        done = np.abs(y - x).max() <= POWER_TOL
        x = y
        if done:
            break
    return np.argsort(-np.round(x, 12), kind="stable").astype(np.int64)


def greedy_clique(adjacency: NDArray[np.bool_], order: NDArray[np.int64], first: int) -> NDArray[np.int64]:
    """A clique of ``adjacency`` holding ``first``, grown by adding vertices in ``order`` while
    each is adjacent to all chosen; returned sorted."""
    chosen = [int(first)]
    allowed = adjacency[first].copy()
    for v in order.tolist():
        if v != first and allowed[v]:
            chosen.append(v)
            allowed &= adjacency[v]
    return np.array(sorted(chosen), dtype=np.int64)


class SupportTests:
    """The pairwise tests of one task's C, shared by its seeds: each unordered pair is tested at
    most once per task (the seeds' neighbourhoods overlap where they agree), with the same result
    :func:`deformap.consistency.consistency_matrix` gives."""

    def __init__(self, chains: tuple[ChainCovariance, ChainCovariance], pairs: NDArray[np.int64], config: Config) -> None:
        self.tests = PairTests(chains[0], chains[1], pairs, config)
        self.bound = threshold(config)
        n = pairs.shape[0]
        # Per unordered pair (i < j, upper triangle): 0 not tested yet, 1 consistent, 2 not.
        self._state = np.zeros((n, n), dtype=np.int8) if n <= CACHE_MAX_PAIRS else None

    def with_seed(self, seed_index: int) -> NDArray[np.float64]:
        """(n,) squared cycle norm of the seed with every pair of C (the seed as (q1, r1))."""
        n = self.tests.pairs.shape[0]
        return self.tests.mahalanobis_sq(np.full(n, seed_index), np.arange(n))

    def matrix(self, near: NDArray[np.int64]) -> NDArray[np.bool_]:
        """(m, m) consistency matrix of the pairs ``near`` (sorted indices into C)."""
        m = near.size
        if self._state is None:
            rows, cols = np.triu_indices(m, k=1)
            gi, gj = near[rows], near[cols]
            ok = np.empty(rows.size, dtype=bool)
            for start in range(0, rows.size, BLOCK_PAIRS):
                sl = slice(start, start + BLOCK_PAIRS)
                ok[sl] = self.tests.mahalanobis_sq(gi[sl], gj[sl]) <= self.bound
            upper = np.zeros((m, m), dtype=bool)
            upper[rows[ok], cols[ok]] = True
        else:
            # ``near`` is sorted, so the upper triangle of its block holds the pairs i < j.
            block = self._state[np.ix_(near, near)]
            rows, cols = np.nonzero(np.triu(block == 0, k=1))
            ti, tj = near[rows], near[cols]
            for start in range(0, ti.size, BLOCK_PAIRS):
                sl = slice(start, start + BLOCK_PAIRS)
                ok = self.tests.mahalanobis_sq(ti[sl], tj[sl]) <= self.bound
                code = np.where(ok, 1, 2).astype(np.int8)
                self._state[ti[sl], tj[sl]] = code
                block[rows[sl], cols[sl]] = code
            upper = np.triu(block == 1, k=1)
        out = upper | upper.T
        np.fill_diagonal(out, True)
        return out


def spread_first(ordered: NDArray[np.int64], query_indices: NDArray[np.int64]) -> NDArray[np.int64]:
    """``ordered`` rearranged so that each query pose's first entry comes before any query pose's
    second (and so on), the order kept within each rank; ``query_indices[i]`` is the query pose
    of ``ordered[i]``.

    >>> spread_first(np.array([7, 8, 9, 5]), np.array([1, 1, 2, 1])).tolist()
    [7, 9, 8, 5]
    """
    ordered = np.asarray(ordered, dtype=np.int64)
    query_indices = np.asarray(query_indices, dtype=np.int64)
    if ordered.size == 0:
        return ordered
    # The k-th occurrence of its query pose along the order: a stable sort by query pose groups
    # each pose's entries in order, and their positions within the group are the occurrence.
    by_pose = np.argsort(query_indices, kind="stable")
    poses = query_indices[by_pose]
    starts = np.flatnonzero(np.concatenate([[True], poses[1:] != poses[:-1]]))
    occurrence = np.empty(ordered.size, dtype=np.int64)
    occurrence[by_pose] = np.arange(ordered.size) - np.repeat(starts, np.diff(np.concatenate([starts, [ordered.size]])))
    return ordered[np.lexsort((np.arange(ordered.size), occurrence))]


def seed_support(
    query: Map,
    reference: Map,
    chains: tuple[ChainCovariance, ChainCovariance],
    pairs: NDArray[np.int64],
    seed_index: int,
    config: Config,
    cap: int,
    tests: SupportTests | None = None,
    rank: NDArray[np.float64] | None = None,
    spread: bool = False,
) -> NDArray[np.int64]:
    """Indices into ``pairs`` (C) of a pairwise-consistent set holding ``pairs[seed_index]``, sorted.

    Args:
        query, reference: the two maps.
        chains: their :func:`deformap.consistency.chain_covariance`, computed once per task.
        pairs: (n, 2) C.
        seed_index: the seed's index into ``pairs``.
        config: the loop model and ``pcm_probability`` of the test.
        cap: most pairs in the seed's neighbourhood (the ``cap`` smallest cycle errors).
        tests: the task's :class:`SupportTests` of ``pairs`` (same results, each pair tested once
            per task); None: tested here.
        rank: (n,) retrieval distances of ``pairs`` (lower: better); a neighbourhood over ``cap``
            keeps the seed and the best-ranked (ties: index order). None: the smallest cycle errors.
        spread: a neighbourhood over ``cap`` takes, in that order, each query pose's first pair
            before any query pose's second (:func:`spread_first`).
    """
    n = pairs.shape[0]
    seed = pairs[seed_index]
    if tests is not None:
        d2 = tests.with_seed(seed_index)
    else:
        d2 = pairwise_mahalanobis_sq(chains[0], chains[1], np.repeat(seed[None, :], n, axis=0), pairs, config)
    d2[seed_index] = 0.0  # the seed's cycle with itself is the identity
    near = np.flatnonzero(d2 <= threshold(config))
    if near.size > cap:
        key = d2[near] if rank is None else np.where(near == seed_index, -np.inf, rank[near])
        ordered = near[np.argsort(key, kind="stable")]
        near = (spread_first(ordered, pairs[ordered, 0]) if spread else ordered)[:cap]
    near = np.sort(near)
    adjacency = tests.matrix(near) if tests is not None else consistency_matrix(query, reference, pairs[near], config)
    first = int(np.flatnonzero(near == seed_index)[0])
    return near[greedy_clique(adjacency, spectral_order(adjacency), first)]
