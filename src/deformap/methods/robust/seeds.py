"""Seeds that cover the whole query: the ``robust`` method's seeds on whole sessions (issue 23).

The paper takes the K pairs of C with the best retrieval score overall as seeds. On two whole
sessions that share 10-30% of their streets those K can all be look-alikes: a single aliased
place can beat every true pair, and all K can come from a few hundred metres of one session. Here
the seeds come from along the whole query and are ranked by a cheap support before any solve:

1. **Candidates.** Every query pose's best-scored pair of C (C is sorted by score).
2. **Local support** of a candidate (q0, r0): the query is moved rigidly so that pose q0 lands on
   r0 (the seed's alignment); the support is the number of query poses within ``seed_window_m``
   of travel of q0 that have a pair of C within D (``match_radius_m``) of each other under that
   alignment. Over such a window the dead-reckoned drift is far below D, so a true seed on a
   shared street is supported by the true pairs along it (one per metre where retrieval finds
   them), while an aliased look-alike is supported only by chance pairs.
3. **Per stretch.** The query's travel is cut into stretches of ``seed_stretch_m``; each keeps its
   best-supported candidate (ties: the better retrieval score).
4. **Seeds.** The retrieval's K best-scored seeds (the paper's) stay. Only a query of more
   stretches than K gets more (K seeds can cover at most K stretches): the stretches' candidates
   that are better supported than every one of those join them, in order of support (ties:
   score), skipping one that its window shares with an already chosen seed's alignment (it would
   grow the same hypothesis), at most K of them, and none below ``robust_min_score_ratio`` of the
   best candidate's support (the ratio below which the method drops a grown hypothesis). Where retrieval's best pairs are true (a task
   built around an overlap) they are the best supported and nothing joins; where they are all
   look-alikes, the true pairs of a shared street elsewhere do.

Cost: one pass over the sampled pairs of C within each candidate's window, vectorised: (Q / 5)
``per_query`` candidates times (2 ``seed_window_m`` / 5) ``per_query`` rows, about 1e6 for two
2,600-pose sessions. Frames: the maps' own (dead-reckoned) poses; indices are
0-based pose indices. Deterministic: stable sorts, ties by score then index.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from deformap.geometry import se2

BLOCK_ROWS = 1 << 20
"""Candidate-window rows evaluated at once (bounds the temporary arrays to some tens of MB)."""


def local_support(query_poses: NDArray[np.float64], reference_poses: NDArray[np.float64], pairs: NDArray[np.int64],
                  candidates: NDArray[np.int64], window_m: float, radius_m: float,
                  counted: NDArray[np.bool_] | None = None) -> NDArray[np.int64]:
    """(k,) local support of each candidate seed (indices into ``pairs``): the query poses within
    ``window_m`` of travel of the candidate's query pose that have a pair of ``pairs`` within
    ``radius_m`` under the candidate's rigid alignment (module docstring, step 2).

    Args:
        query_poses, reference_poses: (Q, 3), (R, 3) dead-reckoned poses (own frames; m, rad).
        pairs: (n, 2) C as (query index, reference index).
        candidates: (k,) indices into ``pairs``.
        window_m: half-width of the travel window (m).
        radius_m: D (m).
        counted: (Q,) which query poses count (None: all).
    """
    travel = se2.travel_distance(query_poses)
    rows_all = np.arange(pairs.shape[0]) if counted is None else np.flatnonzero(counted[pairs[:, 0]])
    order = rows_all[np.argsort(pairs[rows_all, 0], kind="stable")]
    sorted_q = pairs[order, 0]
    q0 = pairs[candidates, 0]
    lo_q = np.searchsorted(travel, travel[q0] - window_m, side="left")
    hi_q = np.searchsorted(travel, travel[q0] + window_m, side="right")
    lo = np.searchsorted(sorted_q, lo_q, side="left")
    hi = np.searchsorted(sorted_q, hi_q, side="left")
    sizes = hi - lo
    # T = rigid alignment of each candidate (query pose q0 onto reference pose r0).
    transform = se2.rigid_alignment(query_poses[q0], reference_poses[pairs[candidates, 1]])
    out = np.zeros(candidates.size, dtype=np.int64)
    q_len = query_poses.shape[0]
    start = 0
    while start < candidates.size:
        # Candidates whose windows together hold at most BLOCK_ROWS rows (at least one).
        stop = start + max(1, int(np.searchsorted(np.cumsum(sizes[start:]), BLOCK_ROWS, side="right")))
        blk = np.arange(start, min(stop, candidates.size))
        n = sizes[blk]
        owner = np.repeat(np.arange(blk.size), n)
        rows = order[np.repeat(lo[blk] - np.cumsum(n) + n, n) + np.arange(int(n.sum()))]
        moved = se2.compose(transform[blk][owner], query_poses[pairs[rows, 0]])
        gap = moved[:, :2] - reference_poses[pairs[rows, 1], :2]
        ok = np.einsum("ij,ij->i", gap, gap) <= radius_m * radius_m
        # Each query pose counts once per candidate, however many of its pairs are within D.
        key = np.unique(owner[ok] * q_len + pairs[rows[ok], 0])
        out[blk] = np.bincount(key // q_len, minlength=blk.size)
        start = int(blk[-1]) + 1
    return out


def seeds_along_query(query_poses: NDArray[np.float64], seeds: int, stretch_m: float) -> bool:
    """Whether the query is cut into more stretches of ``stretch_m`` of travel than ``seeds``
    seeds can cover (a whole session, not a task cut around its overlap): only then do seeds come
    from along it (:func:`covering_seeds`) and near-copies of a settled hypothesis's seed get
    skipped (``robust``)."""
    travel = se2.travel_distance(query_poses)
    stretches = int(np.floor(travel[-1] / stretch_m)) + 1 if travel.size else 0
    return stretches > seeds


def covering_seeds(query_poses: NDArray[np.float64], reference_poses: NDArray[np.float64], pairs: NDArray[np.int64],
                   top: NDArray[np.int64], count: int, stretch_m: float, window_m: float,
                   radius_m: float, min_ratio: float = 0.0) -> NDArray[np.int64]:
    """Indices into ``pairs`` (C, sorted by retrieval score, best first) of the seeds: the
    retrieval's ``top`` seeds, then at most ``count`` seeds from along the whole query that are
    better supported than every one of ``top`` and reach ``min_ratio`` of the best candidate's
    support (module docstring), best supported first."""
    top = np.asarray(top, dtype=np.int64).reshape(-1)
    travel = se2.travel_distance(query_poses)
    # K seeds can cover at most K stretches: only a query of more stretches needs seeds from along it
    # (a 400 m task cut around its overlap holds 8 and keeps the retrieval's seeds as they are).
    if pairs.shape[0] == 0 or count <= 0 or not seeds_along_query(query_poses, max(count, top.size), stretch_m):
        return top
    # Step 1: every pair of C of the query poses one every D / 2 of travel.
    sampled = np.zeros(query_poses.shape[0], dtype=bool)
    sampled[np.unique(np.floor(travel / (radius_m / 2.0)), return_index=True)[1]] = True
    candidates = np.flatnonzero(sampled[pairs[:, 0]])
    support = local_support(query_poses, reference_poses, pairs, candidates, window_m, radius_m, sampled)
    bar = (int(local_support(query_poses, reference_poses, pairs, top, window_m, radius_m, sampled).max())
           if top.size else -1)
    # Step 3: per stretch of travel, its best-supported candidate (ties: score, i.e. index in C).
    stretch = np.floor(travel[pairs[candidates, 0]] / stretch_m).astype(np.int64)
    by = np.lexsort((candidates, -support, stretch))
    head = np.ones(by.size, dtype=bool)
    head[1:] = stretch[by][1:] != stretch[by][:-1]
    winners = by[head]
    winners = winners[(support[winners] > bar) & (support[winners] >= min_ratio * support.max(initial=0))]
    # Step 4: by support, skipping a candidate on a chosen seed's alignment within its window.
    winners = winners[np.lexsort((candidates[winners], -support[winners]))]
    chosen: list[int] = top.tolist()
    extra = 0
    for w in winners.tolist():
        c = int(candidates[w])
        if c in chosen or any(_same_alignment(query_poses, reference_poses, pairs, travel, s, c, window_m, radius_m)
                              for s in chosen):
            continue
        chosen.append(c)
        extra += 1
        if extra == count:
            break
    return np.array(chosen, dtype=np.int64)


def _same_alignment(query_poses: NDArray[np.float64], reference_poses: NDArray[np.float64], pairs: NDArray[np.int64],
                    travel: NDArray[np.float64], chosen: int, candidate: int, window_m: float, radius_m: float) -> bool:
    """True when ``candidate`` lies within ``window_m`` of travel of ``chosen`` and within D of its
    reference pose under ``chosen``'s rigid alignment (the two would grow the same hypothesis)."""
    qc, rc = pairs[chosen]
    qk, rk = pairs[candidate]
    if abs(travel[qk] - travel[qc]) > window_m:
        return False
    t = se2.rigid_alignment(query_poses[qc], reference_poses[rc])
    moved = se2.compose(t, query_poses[qk][None, :])[0]
    return bool(np.hypot(*(moved[:2] - reference_poses[rk, :2])) <= radius_m)
