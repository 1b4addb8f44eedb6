"""The paper's metric (docs/design.md, "Evaluation") on small hand-made cases; counts worked out in comments."""

from __future__ import annotations

import numpy as np
import pytest

from deformap.evaluation import Quality, evaluate_hypothesis, mean_summaries, top_x_means

D = 10.0
# Ground truth: reference poses at x = 0, 20, 40, 60; query poses at x = 1, 21, 41 (world frame).
REF_GT = np.array([[0, 0, 0], [20, 0, 0], [40, 0, 0], [60, 0, 0]], dtype=float)
QRY_GT = np.array([[1, 0, 0], [21, 0, 0], [41, 0, 0]], dtype=float)
# G = {(0,0), (1,1), (2,2)}.


def test_all_right() -> None:
    # The hypothesis puts the query exactly where the ground truth does: H = G.
    # TP = 3 (all of H consistent with GT), FP = 0, FN = 0 (every G pair within D in the merge).
    q = evaluate_hypothesis(QRY_GT, REF_GT, QRY_GT, REF_GT, [0, 1, 2], D)
    assert (q.tp, q.fp, q.fn) == (3, 0, 0)
    assert (q.precision, q.recall, q.f_measure) == (1.0, 1.0, 1.0)


def test_all_wrong() -> None:
    # The merge shifts the query by +20 m: H = {(0,1), (1,2), (2,3)}; each pair is 19 m apart in GT,
    # so TP = 0, FP = 3. G's pairs are 20 m apart in the merge: FN = 3.
    merged_q = QRY_GT + [20, 0, 0]
    q = evaluate_hypothesis(QRY_GT, REF_GT, merged_q, REF_GT, [1, 2, 3], D)
    assert (q.tp, q.fp, q.fn) == (0, 3, 3)
    assert (q.precision, q.recall, q.f_measure) == (0.0, 0.0, 0.0)


def test_partly_right() -> None:
    # The merge keeps q0, q1 right and throws q2 200 m away: H = {(0,0), (1,1)}.
    # TP = 2, FP = 0; G's (2,2) is 200 m apart in the merge: FN = 1.
    # P = 1, R = 2/3, F = 2 * 1 * 2/3 / (5/3) = 0.8.
    merged_q = QRY_GT.copy()
    merged_q[2] = [241, 0, 0]
    q = evaluate_hypothesis(QRY_GT, REF_GT, merged_q, REF_GT, [0, 1, -1], D)
    assert (q.tp, q.fp, q.fn) == (2, 0, 1)
    assert q.recall == pytest.approx(2 / 3) and q.f_measure == pytest.approx(0.8)


def test_pair_in_g_consistent_with_hypothesis_but_not_in_h_is_not_fn() -> None:
    # The merge places q0 at x = 9: r0 is 9 m away (within D) but the hypothesis's H assigns
    # nothing for q0 (say it dropped it): (0,0) in G is consistent with the merge, so not a FN.
    merged_q = QRY_GT.copy()
    merged_q[0] = [9, 0, 0]
    q = evaluate_hypothesis(QRY_GT, REF_GT, merged_q, REF_GT, [-1, 1, 2], D)
    assert (q.tp, q.fp, q.fn) == (2, 0, 0)


def test_no_counterpart_anywhere() -> None:
    # Query 500 m from every reference pose: G is empty. The hypothesis matches nothing either.
    # TP = FP = FN = 0: every ratio has a zero denominator and is 0.
    far = QRY_GT + [500, 0, 0]
    q = evaluate_hypothesis(far, REF_GT, far, REF_GT, [-1, -1, -1], D)
    assert (q.tp, q.fp, q.fn) == (0, 0, 0)
    assert (q.precision, q.recall, q.f_measure) == (0.0, 0.0, 0.0)


def test_top_x_means() -> None:
    good, bad = Quality(3, 0, 0), Quality(0, 3, 3)
    s = top_x_means([good, bad, good], top_x=(1, 2, 5))
    assert s.f_measure == {1: 1.0, 2: 0.5, 5: pytest.approx(2 / 3)}
    assert s.to_dict()["precision"] == {"1": 1.0, "2": 0.5, "5": pytest.approx(2 / 3)}


def test_empty_hypothesis_list_scores_zero() -> None:
    s = top_x_means([], top_x=(1, 10))
    assert s.precision == {1: 0.0, 10: 0.0} and s.recall == {1: 0.0, 10: 0.0}


def test_mean_over_tasks() -> None:
    a = top_x_means([Quality(1, 0, 0)], (1,))
    b = top_x_means([Quality(0, 1, 0)], (1,))
    assert mean_summaries([a, b]).precision == {1: 0.5}
    with pytest.raises(ValueError):
        mean_summaries([])
