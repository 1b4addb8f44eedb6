"""The paper's map-matching quality (docs/design.md, "Evaluation"): TP/FP/FN, precision, recall, F-measure, and
their means over the top-X ranked hypotheses.

H is a hypothesis's pose correspondences, G the ground-truth correspondences (nearest reference
pose within D in ground truth). Each pair of H ∪ G counts once: TP = in H and consistent with the
ground truth; FP = in H and not consistent with the ground truth; FN = in G and not consistent with
the hypothesis (its merged query and reference poses). Ratios with a zero denominator are 0.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from deformap.scoring import consistent, correspondence_pairs, pose_correspondences


@dataclass(frozen=True)
class Quality:
    """Counts and ratios of one hypothesis against the ground truth."""

    tp: int
    fp: int
    fn: int

    @property
    def precision(self) -> float:
        return self.tp / (self.tp + self.fp) if self.tp + self.fp else 0.0

    @property
    def recall(self) -> float:
        return self.tp / (self.tp + self.fn) if self.tp + self.fn else 0.0

    @property
    def f_measure(self) -> float:
        p, r = self.precision, self.recall
        return 2 * p * r / (p + r) if p + r else 0.0


def ground_truth_correspondences(query_gt: ArrayLike, reference_gt: ArrayLike, radius_m: float,
                                 apart_in_travel_m: float | None = None) -> np.ndarray:
    """G as a correspondence vector: nearest reference pose within ``radius_m`` in ground truth, else -1;
    for one session against itself only poses more than ``apart_in_travel_m`` away in travel (its
    revisits: :func:`deformap.scoring.pose_correspondences`)."""
    return pose_correspondences(query_gt, reference_gt, radius_m, apart_in_travel_m)


def evaluate_hypothesis(
    query_gt: ArrayLike,
    reference_gt: ArrayLike,
    merged_query: ArrayLike,
    merged_reference: ArrayLike,
    correspondences: ArrayLike,
    radius_m: float,
    apart_in_travel_m: float | None = None,
) -> Quality:
    """Quality of one hypothesis.

    Args:
        query_gt, reference_gt: (Q, 3) and (R, 3) ground-truth poses in the world frame.
        merged_query, merged_reference: the hypothesis's merged poses, both in the reference frame.
        correspondences: (Q,) reference index per query pose, -1 for none (the hypothesis's H).
        radius_m: the match radius D in metres.
        apart_in_travel_m: one session against itself: G holds its revisits only, poses more
            than this far apart in travel (``loop_travel_m``); None for two sessions.
    """
    hyp = correspondence_pairs(correspondences)
    gt = correspondence_pairs(ground_truth_correspondences(query_gt, reference_gt, radius_m, apart_in_travel_m))
    hyp_ok = consistent(query_gt, reference_gt, hyp, radius_m)
    tp = int(hyp_ok.sum())
    fp = int(hyp.shape[0] - tp)
    # A pair of G that is also in H is consistent with the hypothesis by construction of H, so
    # counting G's pairs inconsistent with the hypothesis never double-counts a pair of H.
    fn = int((~consistent(merged_query, merged_reference, gt, radius_m)).sum())
    return Quality(tp=tp, fp=fp, fn=fn)


@dataclass(frozen=True)
class TopXSummary:
    """Means of precision, recall and F over the top-X ranked hypotheses, keyed by X."""

    precision: dict[int, float]
    recall: dict[int, float]
    f_measure: dict[int, float]

    def to_dict(self) -> dict[str, dict[str, float]]:
        """JSON form: ``{"precision": {"1": ..}, "recall": {..}, "f_measure": {..}}``."""
        return {
            "precision": {str(k): v for k, v in self.precision.items()},
            "recall": {str(k): v for k, v in self.recall.items()},
            "f_measure": {str(k): v for k, v in self.f_measure.items()},
        }


def top_x_means(ranked: Sequence[Quality], top_x: Iterable[int] = (1, 2, 5, 10)) -> TopXSummary:
    """Mean quality over the first X hypotheses of a ranked list, for each X.

    With fewer than X hypotheses the mean is over those there are; an empty list scores 0
    (a method that proposes nothing has found nothing).
    """
    p: dict[int, float] = {}
    r: dict[int, float] = {}
    f: dict[int, float] = {}
    for x in top_x:
        head = ranked[:x]
        p[x] = float(np.mean([q.precision for q in head])) if head else 0.0
        r[x] = float(np.mean([q.recall for q in head])) if head else 0.0
        f[x] = float(np.mean([q.f_measure for q in head])) if head else 0.0
    return TopXSummary(precision=p, recall=r, f_measure=f)


def judgeable_depths(top_x: Iterable[int], total: int, judged: int) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """Split the depths X into those a ranked list can be judged at and those it cannot.

    ``total`` hypotheses were ranked; the first ``judged`` of them can be judged (a match file
    keeps merged poses for its top N only). The top-X mean needs the first ``min(X, total)``
    hypotheses judged; a list shorter than X is judged over those there are (see
    :func:`top_x_means`), a list whose poses were not kept is not.
    """
    xs = tuple(top_x)
    ok = tuple(x for x in xs if min(x, total) <= judged)
    return ok, tuple(x for x in xs if x not in ok)


def mean_summaries(summaries: Sequence[TopXSummary]) -> TopXSummary:
    """Mean of per-task summaries (the benchmark's table: mean over tasks)."""
    if not summaries:
        raise ValueError("mean_summaries: no task summaries to average")
    keys = list(summaries[0].precision)
    return TopXSummary(
        precision={k: float(np.mean([s.precision[k] for s in summaries])) for k in keys},
        recall={k: float(np.mean([s.recall[k] for s in summaries])) for k in keys},
        f_measure={k: float(np.mean([s.f_measure[k] for s in summaries])) for k in keys},
    )
