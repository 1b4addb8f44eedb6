"""Quality of a ranked list of hypotheses against ground truth (docs/design.md, "Evaluation"), for the
``evaluate`` command, the demo and the benchmark.

Each hypothesis is judged by :func:`deformap.evaluation.evaluate_hypothesis`. A hypothesis whose
graph solve failed has no merged map and so finds nothing: no true or false positive, and every
ground-truth correspondence missed (precision = recall = F = 0).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Protocol

import numpy as np

from deformap.config import Config
from deformap.errors import InputError
from deformap.evaluation import Quality, evaluate_hypothesis, ground_truth_correspondences
from deformap.maps import Map, same_session


class JudgeableHypothesis(Protocol):
    """What the assessment reads of a hypothesis (a live one or one read from a match file)."""

    merged_query: np.ndarray | None
    merged_reference: np.ndarray | None
    correspondences: np.ndarray
    failed: str | None


def require_ground_truth(query: Map, reference: Map) -> tuple[np.ndarray, np.ndarray]:
    """The two maps' ground truth, or an :class:`InputError` naming the map without it."""
    for role, m in (("query", query), ("reference", reference)):
        if m.ground_truth is None:
            raise InputError(f"{role} map '{m.name}' has no ground truth: evaluation needs it")
    return query.ground_truth, reference.ground_truth  # type: ignore[return-value]


def ranked_qualities(query: Map, reference: Map, hypotheses: Iterable[JudgeableHypothesis], config: Config) -> list[Quality]:
    """Quality of each hypothesis, in rank order, up to the first one that cannot be judged.

    A hypothesis can be judged when it has merged poses or failed (then it scores 0). A match
    file stores merged poses for its top N only, so the list stops where they stop.
    """
    query_gt, reference_gt = require_ground_truth(query, reference)
    radius = config.match_radius_m
    # One session against itself is judged on its revisits (deformap.maps.same_session).
    apart = config.loop_travel_m if same_session(query, reference) else None
    missed_all: Quality | None = None
    out: list[Quality] = []
    for h in hypotheses:
        if h.merged_query is None or h.merged_reference is None:
            if h.failed is None:
                break
            if missed_all is None:
                g = ground_truth_correspondences(query_gt, reference_gt, radius, apart)
                missed_all = Quality(tp=0, fp=0, fn=int((g >= 0).sum()))
            out.append(missed_all)
            continue
        if h.merged_query.shape[0] != len(query) or h.merged_reference.shape[0] != len(reference):
            raise InputError(
                f"hypothesis poses ({h.merged_query.shape[0]} query, {h.merged_reference.shape[0]} reference) "
                f"do not fit the maps ({len(query)} and {len(reference)} poses)"
            )
        out.append(evaluate_hypothesis(query_gt, reference_gt, h.merged_query, h.merged_reference,
                                       h.correspondences, radius, apart))
    return out
