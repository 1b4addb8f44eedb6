"""The match output file: ranked hypotheses as JSON, its writer and its reader.

Layout: ``{"method", "verdict", "confidence", "reason", "verdict_evidence", "hypotheses": [{"rank",
"score", "constraints", "correspondences", "merged_poses"?, ...}], "config", "seed", ...}``. Ranks start at 1. ``correspondences`` holds the
0-based reference index for each query pose, -1 for none. ``merged_poses`` (both maps in the
reference frame, ``[[x, y, θ], ...]``) is written for the top ``keep_poses`` hypotheses only, to
keep files small; a failed hypothesis has ``score`` null, no merged poses and its ``failed``
reason. ``seed`` is null: matching draws no random numbers.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from deformap.atomic import write_json
from deformap.config import Config
from deformap.errors import InputError
from deformap.hypotheses import Hypothesis
from deformap.io.jsonfile import read_json
from deformap.methods import RankedHypotheses
from deformap.methods.robust.verdict import Verdict

DEFAULT_KEEP_POSES = 10


def _pair(p: tuple[int, int] | None) -> list[int] | None:
    return None if p is None else [int(p[0]), int(p[1])]


def hypothesis_record(h: Hypothesis, rank: int, with_poses: bool) -> dict[str, Any]:
    """One hypothesis as a JSON-ready dict (``rank`` 1-based)."""
    record: dict[str, Any] = {
        "rank": rank,
        "score": h.score,
        "constraints": h.constraints.tolist(),
        "correspondences": h.correspondences.tolist(),
        "index": h.index,
        "origin": h.origin,
        "parent": h.parent,
        "added": _pair(h.added),
        "seed_pair": _pair(h.seed_pair),
        "seed_distance": h.seed_distance,
        "generation": h.generation,
        "failed": h.failed,
        "solve_iterations": h.solve_iterations,
        "solve_seconds": round(h.solve_seconds, 6),
    }
    if with_poses and h.merged_query is not None and h.merged_reference is not None:
        record["merged_poses"] = {"query": h.merged_query.tolist(), "reference": h.merged_reference.tolist()}
    return record


def match_payload(
    result: RankedHypotheses, config: Config, *, keep_poses: int = DEFAULT_KEEP_POSES,
    extra: dict[str, Any] | None = None, verdict: Verdict | None = None,
) -> dict[str, Any]:
    """The whole match output as a JSON-ready dict; with a ``verdict``, its top-level ``verdict``
    ("match" or "no match"), ``confidence`` (0 to 1), ``reason`` (one line) and
    ``verdict_evidence`` (docs/verdict.md)."""
    if keep_poses < 0:
        raise InputError(f"keep-poses: must be non-negative, got {keep_poses}")
    payload: dict[str, Any] = {
        "method": result.method,
        "front_end": result.front_end,
        "hypotheses": [hypothesis_record(h, i + 1, i < keep_poses) for i, h in enumerate(result)],
        "keep_poses": keep_poses,
        "solves": result.solves,
        "solve_seconds": round(result.solve_seconds, 6),
        "seconds": round(result.seconds, 6),
        "exhausted": result.exhausted,
        "failed": result.failed,
    }
    if verdict is not None:
        payload.update(verdict=verdict.verdict, confidence=verdict.confidence, reason=verdict.reason,
                       verdict_evidence=dict(verdict.evidence))
    payload.update(extra or {})
    payload["config"] = config.to_dict()
    payload["seed"] = None
    return payload


def write_match(
    path: str | os.PathLike[str], result: RankedHypotheses, config: Config, *,
    keep_poses: int = DEFAULT_KEEP_POSES, extra: dict[str, Any] | None = None, verdict: Verdict | None = None,
) -> Path:
    """Write :func:`match_payload` to ``path`` as JSON, atomically; returns the path.

    The bytes depend only on the payload (keys in a fixed order, fixed indentation), so the same
    result always gives the same file.
    """
    write_json(path, match_payload(result, config, keep_poses=keep_poses, extra=extra, verdict=verdict))
    return Path(path)


@dataclass(frozen=True)
class StoredHypothesis:
    """A hypothesis read back from a match file (poses only where the file has them)."""

    rank: int
    score: int | None
    constraints: np.ndarray
    correspondences: np.ndarray
    merged_query: np.ndarray | None
    merged_reference: np.ndarray | None
    failed: str | None


@dataclass(frozen=True)
class MatchFile:
    """A match output read from disk."""

    method: str
    hypotheses: tuple[StoredHypothesis, ...]
    payload: dict[str, Any]


def read_match(path: str | Path) -> MatchFile:
    """Read a match output; anything else raises :class:`InputError` naming the file and field."""
    path = Path(path)
    payload = read_json(path, InputError, "no such file", "not a match output (not JSON: {exc})",
                        "cannot be read as a match output")
    if not isinstance(payload, dict) or "method" not in payload or not isinstance(payload.get("hypotheses"), list):
        raise InputError(f"{path}: not a match output (needs the keys 'method' and 'hypotheses')")
    if not isinstance(payload["method"], str):
        raise InputError(f"{path}: field 'method': must be a string, got {payload['method']!r}")
    out = []
    for i, rec in enumerate(payload["hypotheses"]):
        where = f"{path}: hypotheses[{i}]"
        if not isinstance(rec, dict) or "correspondences" not in rec or "rank" not in rec:
            raise InputError(f"{where}: needs 'rank' and 'correspondences'")
        try:
            corr = np.asarray(rec["correspondences"], dtype=np.int64).reshape(-1)
            constraints = np.asarray(rec.get("constraints", []), dtype=np.int64).reshape(-1, 2)
            poses = rec.get("merged_poses")
            mq = mr = None
            if poses is not None:
                mq = np.asarray(poses["query"], dtype=np.float64).reshape(-1, 3)
                mr = np.asarray(poses["reference"], dtype=np.float64).reshape(-1, 3)
        except (TypeError, ValueError, KeyError, OverflowError) as exc:
            raise InputError(f"{where}: malformed field ({exc})") from None
        if mq is not None and mq.shape[0] != corr.shape[0]:
            raise InputError(f"{where}: {mq.shape[0]} merged query poses for {corr.shape[0]} correspondences")
        for name, arr in (("merged_poses.query", mq), ("merged_poses.reference", mr)):
            if arr is not None and not np.isfinite(arr).all():
                raise InputError(f"{where}: field '{name}': non-finite value (NaN or infinity)")
        rank, score, failed = rec["rank"], rec.get("score"), rec.get("failed")
        if isinstance(rank, bool) or not isinstance(rank, int) or not 1 <= rank < 2**63:
            raise InputError(f"{where}: field 'rank': must be a positive integer, got {rank!r}")
        if score is not None and (isinstance(score, bool) or not isinstance(score, (int, float))
                                  or not np.isfinite(float(score) if abs(score) < 1e308 else np.inf)):
            raise InputError(f"{where}: field 'score': must be a finite number or null, got {score!r}")
        if failed is not None and not isinstance(failed, str):
            raise InputError(f"{where}: field 'failed': must be a string or null, got {failed!r}")
        out.append(StoredHypothesis(rank, score, constraints, corr, mq, mr, failed))
    out.sort(key=lambda h: h.rank)
    return MatchFile(method=str(payload["method"]), hypotheses=tuple(out), payload=payload)
