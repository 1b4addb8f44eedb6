"""Ground-truth quality of image correspondences: the fraction of pairs whose two poses lie
within the match radius in ground truth (docs/design.md, "Hypotheses and their score", consistency with the ground truth)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from deformap.scoring import consistent


def ground_truth_precision(query_ground_truth: ArrayLike | None, reference_ground_truth: ArrayLike | None,
                           pairs: ArrayLike, radius_m: float) -> float | None:
    """Fraction of ``pairs`` (q, r) closer than ``radius_m`` metres in ground truth (world frame).

    None when either map lacks ground truth; 0.0 for no pairs (as docs/design.md, "Evaluation", scores a zero
    denominator).
    """
    if query_ground_truth is None or reference_ground_truth is None:
        return None
    p = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    if p.shape[0] == 0:
        return 0.0
    return float(consistent(query_ground_truth, reference_ground_truth, p, radius_m).mean())
