"""Running one pair job: retrieval, the method, the acceptance test, one atomic JSON file.

:func:`run_pair_job` is the function an executor runs (a process pool, a Dask worker): it takes
a :class:`~deformap.multisession.plan.PairJob`, reads the two map files itself, and writes
``DIR/pairs/<query>__<reference>.json`` atomically before it returns, so a pair that finished is
on disk whatever happens to the run afterwards. A self pair (a session against itself) keeps only
correspondences more than ``loop_travel_m`` apart in travel: the session's revisits, not its
neighbouring images (:func:`revisit_retrieval`).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from deformap import scoring
from deformap.geometry import se2
from deformap.atomic import write_json
from deformap.config import Config
from deformap.maps import Map
from deformap.multisession.plan import PairJob
from deformap.multisession.verify import verify

RESULT_FORMAT = "deformap-merge-pair"


EXACT_FRONT_END = "exact"
"""The retrieval front-end of the dense C (exhaustive L2 k-NN)."""


REVISIT_BLOCK_ROWS = 256
"""Query rows per block of the revisit search's distance matrix (bounds its memory)."""


def revisit_retrieval(session: Map, config: Config) -> Any:
    """C of a session against itself: each image's ``per_query`` nearest images by exact L2
    among those more than ``loop_travel_m`` away in travel (its revisits, never its neighbours),
    sorted by distance, the ``seeds`` best as seeds."""
    from deformap.retrieval import RetrievalResult
    from deformap.retrieval.distances import pair_l2

    travel = se2.travel_distance(session.poses)
    desc = session.descriptors
    n, k = len(session), config.retrieval.per_query
    mean = desc.mean(axis=0, dtype=np.float64)
    centred = desc.astype(np.float64) - mean
    sq = np.einsum("ij,ij->i", centred, centred)
    qi_parts, ri_parts = [], []
    for start in range(0, n, REVISIT_BLOCK_ROWS):  # blocks of rows, not a loop over images
        stop = min(n, start + REVISIT_BLOCK_ROWS)
        d = sq[None, :] - 2.0 * (centred[start:stop] @ centred.T)
        near = np.abs(travel[start:stop, None] - travel[None, :]) <= config.loop_travel_m
        d[near] = np.inf
        keep = min(k, n)
        idx = np.argpartition(d, keep - 1, axis=1)[:, :keep] if keep < n else np.tile(np.arange(n), (stop - start, 1))
        valid = np.isfinite(np.take_along_axis(d, idx, axis=1))
        rows = np.repeat(np.arange(start, stop), keep).reshape(-1, keep)
        qi_parts.append(rows[valid])
        ri_parts.append(idx[valid])
    qi = np.concatenate(qi_parts).astype(np.int64) if qi_parts else np.zeros(0, dtype=np.int64)
    ri = np.concatenate(ri_parts).astype(np.int64) if ri_parts else np.zeros(0, dtype=np.int64)
    dist = pair_l2(desc, desc, qi, ri)
    order = np.lexsort((ri, qi, dist))
    pairs = np.column_stack([qi[order], ri[order]]).astype(np.int64).reshape(-1, 2)
    distances = dist[order]
    s = min(config.retrieval.seeds, pairs.shape[0])
    return RetrievalResult(pairs=pairs, distances=distances, seeds=pairs[:s].copy(), seed_distances=distances[:s].copy(),
                           queries=n, queries_with_candidates=int(np.unique(qi).size), buckets_probed=0,
                           candidates_compared=n * n, buckets_dropped=0)


def _ground_truth_check(query: Map, reference: Map, loops: np.ndarray, radius_m: float, is_self: bool,
                        loop_travel_m: float) -> dict[str, Any] | None:
    """Evaluation only (never read by the test): true loops, and metres of the query's ground
    truth within D (``radius_m``) of the reference's; for a self pair only poses more than
    ``loop_travel_m`` apart in travel count (its revisits, not its own neighbourhood)."""
    if query.ground_truth is None or reference.ground_truth is None:
        return None
    from scipy.spatial import cKDTree

    true = int(scoring.consistent(query.ground_truth, reference.ground_truth, loops, radius_m).sum()) if len(loops) else 0
    tree = cKDTree(reference.ground_truth[:, :2])
    if is_self:
        travel = se2.travel_distance(query.ground_truth)
        near = tree.query_ball_point(query.ground_truth[:, :2], radius_m)
        overlap = sum(1 for i, js in enumerate(near) if any(abs(travel[i] - travel[j]) > loop_travel_m for j in js))
    else:
        d, _ = tree.query(query.ground_truth[:, :2])
        overlap = int((d <= radius_m).sum())
    step = float(np.median(np.linalg.norm(np.diff(query.ground_truth[:, :2], axis=0), axis=1))) if len(query) > 1 else 0.0
    return {"true_loops": true, "loops": int(len(loops)), "overlap_m": round(overlap * step, 1)}


def best_hypothesis(ranked: Any, dense_pairs: np.ndarray, config: Config) -> tuple[Any, int | None]:
    """The hypothesis the acceptance test judges, and its rank (0-based) in the method's list.

    Among the method's first ``merge_hypotheses`` hypotheses with a merged map, the one with
    the most pairs of the dense C within D (ties: the method's order). A method that ranks by
    descriptor distance (naive) puts a look-alike place first as often as not; the score on C
    is what tells a shared street from it (docs/merge.md).
    """
    best, best_rank, best_score = None, None, -1
    for rank, h in enumerate(list(ranked)[: config.merge.hypotheses]):
        if h.merged_query is None or h.merged_reference is None:
            continue
        score = scoring.consistency_score(h.merged_query, h.merged_reference, dense_pairs, config.match_radius_m)
        if score > best_score:
            best, best_rank, best_score = h, rank, score
    return best, best_rank


def compute_pair(job: PairJob) -> dict[str, Any]:
    """The pair's result (JSON-ready); see :func:`run_pair_job`."""
    from deformap.io.map import read_map
    from deformap.matching import match, run_retrieval

    started = time.perf_counter()
    # The pair's method and acceptance test take the merge's loop model (merge.loop_sigma_xy_m).
    config = Config.from_dict(job.config)
    config = config.replace(loops=config.merge_loop_model())
    query = read_map(job.query.path)
    reference = query if job.is_self else read_map(job.reference.path)
    t0 = time.perf_counter()
    if job.is_self:
        outcome = match(query, reference, job.method, config, retrieval=revisit_retrieval(query, config))
        dense = outcome.retrieval
    else:
        # The acceptance test and the loops read the dense C of exhaustive retrieval: the hash
        # table's C is sparse (a few hundred pairs for 2,600 images), too few loops for a joint map.
        retrievals: dict[str, Any] = {}
        outcome = match(query, reference, job.method, config, retrievals=retrievals)
        dense = retrievals.get(EXACT_FRONT_END)
        if dense is None:
            dense = run_retrieval(EXACT_FRONT_END, query, reference, config)
    retrieval, ranked, front_end = outcome.retrieval, outcome.ranked, outcome.front_end
    method_s = outcome.method_seconds
    retrieval_s = time.perf_counter() - t0 - method_s
    best, best_rank = best_hypothesis(ranked, dense.pairs, config)
    t0 = time.perf_counter()
    verdict = verify(query, reference, None if best is None else best.merged_query,
                     None if best is None else best.merged_reference, dense.pairs, config)
    verify_s = time.perf_counter() - t0
    loops = verdict.loops
    if job.is_self and loops.shape[0]:
        # (i, j) and (j, i) are the same loop of one session: keep each once, i < j.
        loops = np.unique(np.sort(loops, axis=1), axis=0)
    return {
        "format": RESULT_FORMAT,
        "key": job.key,
        "query": job.query.name,
        "reference": job.reference.name,
        "method": job.method,
        "accepted": verdict.accepted,
        "reason": verdict.reason,
        "score": None if best is None or best.score is None else int(best.score),
        "best_rank": best_rank,
        "candidate_loops": verdict.candidate_loops,
        "consistent_loops": verdict.consistent_loops,
        "overlap_m": [round(v, 1) for v in verdict.overlap_m],
        "transform": [float(v) for v in verdict.transform],
        "loops": loops.tolist(),
        "retrieval": {"front_end": front_end, "correspondences": int(np.asarray(retrieval.pairs).reshape(-1, 2).shape[0]),
                      "seeds": int(np.asarray(retrieval.seeds).reshape(-1, 2).shape[0]),
                      "dense_correspondences": int(np.asarray(dense.pairs).reshape(-1, 2).shape[0])},
        "hypotheses": len(ranked),
        "seconds": round(time.perf_counter() - started, 3),
        "seconds_parts": {"retrieval": round(retrieval_s, 3), "method": round(method_s, 3),
                          "verify": round(verify_s, 3)},
        "ground_truth": _ground_truth_check(query, reference, loops, config.match_radius_m, job.is_self,
                                            config.loop_travel_m),
    }


def run_pair_job(job: PairJob) -> dict[str, Any]:
    """Compute one pair and write its JSON file atomically; returns the result.

    Runs in a worker (process pool or Dask): everything it needs is in ``job``.
    """
    from threadpoolctl import threadpool_limits

    # One pair per core: BLAS threads inside a worker would fight the other workers.
    with threadpool_limits(1):
        result = compute_pair(job)
    write_json(job.out_file, result)
    return result


def read_pair_file(path: str | Path, key: str) -> dict[str, Any] | None:
    """A finished pair's result if ``path`` holds one for exactly this ``key``, else None."""
    try:
        result = json.loads(Path(path).read_text())
    except (FileNotFoundError, json.JSONDecodeError, UnicodeDecodeError, IsADirectoryError):
        return None
    if not isinstance(result, dict) or result.get("format") != RESULT_FORMAT or result.get("key") != key:
        return None
    if not {"accepted", "loops", "transform", "query", "reference"} <= set(result):
        return None
    return result
