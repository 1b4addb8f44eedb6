"""Running one pair job: the matcher (retrieval, the method, its verdict), one atomic JSON file.

:func:`run_pair_job` is the function an executor runs (a process pool, a Dask worker): it takes
a :class:`~deformap.multisession.plan.PairJob`, reads the two map files itself, and writes
``DIR/pairs/<query>__<reference>.json`` atomically before it returns, so a pair that finished is
on disk whatever happens to the run afterwards. A self pair (a session against itself) is matched
on its revisits, correspondences more than ``loop_travel_m`` apart in travel, not its neighbouring
images: :func:`deformap.matching.match` does that for any pair of one session
(:mod:`deformap.retrieval.revisits`).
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

RESULT_FORMAT = "deformap-merge-pair"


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


def spread_evenly(loops: np.ndarray, cap: int) -> np.ndarray:
    """At most ``cap`` loops, evenly spaced in the order of their query index."""
    if loops.shape[0] <= cap:
        return loops
    ordered = loops[np.lexsort((loops[:, 1], loops[:, 0]))]
    return ordered[np.unique(np.linspace(0, ordered.shape[0] - 1, cap).round().astype(np.int64))]


def query_transform(query: Map, merged_query: np.ndarray | None, loops: np.ndarray) -> np.ndarray:
    """The query's own frame in the reference frame ``(x m, y m, θ rad)``: the rigid SE(2) fit of
    the query's dead-reckoned poses onto its merged poses at the loops' query poses (where the
    merged map is tied to the reference); the identity with fewer than two loops."""
    from deformap.trajectory_error import align_se2

    if merged_query is None or loops.shape[0] < 2:
        return np.zeros(3)
    q = np.unique(loops[:, 0])
    if q.size < 2:
        return np.zeros(3)
    return np.asarray(align_se2(query.poses[q], np.asarray(merged_query, dtype=np.float64)[q]), dtype=np.float64)


def compute_pair(job: PairJob) -> dict[str, Any]:
    """The pair's result (JSON-ready); see :func:`run_pair_job`.

    The pair is the matcher's: :func:`deformap.matching.match` with the job's method and config,
    and its verdict (:mod:`deformap.methods.robust.verdict`) decides. An accepted pair gives the
    joint graph the rank-1 hypothesis's loops that its merged map satisfies (pairs of C within D
    facing the same way: :attr:`Verdict.support`, the loops grown along the aligned streets
    included; at most ``merge.max_loops``, evenly spread over the query's travel) and the query's
    frame in the reference frame from its merged poses. A self pair runs the same pipeline, which
    matches one session on its revisits (:mod:`deformap.retrieval.revisits`): two copies of the
    session, merged and judged as two maps.
    """
    from deformap.io.map import read_map
    from deformap.matching import match

    started, cpu_started = time.perf_counter(), time.process_time()
    config = Config.from_dict(job.config)
    query = read_map(job.query.path)
    reference = query if job.is_self else read_map(job.reference.path)
    outcome = match(query, reference, job.method, config)
    retrieval, ranked, front_end, verdict = outcome.retrieval, outcome.ranked, outcome.front_end, outcome.verdict
    best = ranked[0] if len(ranked) else None
    accepted = verdict is not None and verdict.matched
    support = np.zeros((0, 2), dtype=np.int64) if verdict is None else np.asarray(verdict.support, dtype=np.int64)
    transform = query_transform(query, None if best is None else best.merged_query, support)
    loops = spread_evenly(support, config.merge.max_loops) if accepted else np.zeros((0, 2), dtype=np.int64)
    if job.is_self and loops.shape[0]:
        # (i, j) and (j, i) are the same loop of one session: keep each once, i < j.
        loops = np.unique(np.sort(loops, axis=1), axis=0)
    seconds = time.perf_counter() - started
    evidence = {} if verdict is None else dict(verdict.evidence)
    return {
        "format": RESULT_FORMAT,
        "key": job.key,
        "query": job.query.name,
        "reference": job.reference.name,
        "method": job.method,
        "accepted": accepted,
        "reason": "no verdict" if verdict is None else verdict.reason,
        "confidence": None if verdict is None else verdict.confidence,
        "verdict_evidence": evidence,
        "score": None if best is None or best.score is None else int(best.score),
        "candidate_loops": 0 if best is None else int(np.asarray(best.constraints).reshape(-1, 2).shape[0]),
        "consistent_loops": int(support.shape[0]),
        "overlap_m": [round(float(v), 1) for v in evidence.get("extent_m", (0.0, 0.0))],
        "transform": [float(v) for v in transform],
        "loops": loops.tolist(),
        "retrieval": {"front_end": front_end, "correspondences": int(np.asarray(retrieval.pairs).reshape(-1, 2).shape[0]),
                      "seeds": int(np.asarray(retrieval.seeds).reshape(-1, 2).shape[0])},
        "hypotheses": len(ranked),
        "seconds": round(seconds, 3),
        "cpu_seconds": round(time.process_time() - cpu_started, 3),
        "seconds_parts": {"retrieval": round(outcome.retrieval_seconds, 3), "method": round(outcome.method_seconds, 3),
                          "rest": round(max(seconds - outcome.retrieval_seconds - outcome.method_seconds, 0.0), 3)},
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
