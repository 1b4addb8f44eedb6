"""The absolute trajectory error (ATE) of merged sessions, on the project's one SE(2) alignment.

The alignment is :func:`deformap.trajectory_error.align_se2` (least squares over positions, no
scale); the ATE is the root mean square of the position errors after it, in metres.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from deformap.geometry import se2
from deformap.trajectory_error import align_se2, single_map_error


def ate_m(estimate: NDArray[np.float64], truth: NDArray[np.float64]) -> float:
    """ATE (m) of one trajectory after its own SE(2) fit to its ground truth."""
    return float(single_map_error(estimate, truth))


def merged_ate_m(estimates: dict[str, NDArray[np.float64]], truths: dict[str, NDArray[np.float64]]
                 ) -> dict[str, float]:
    """Each session's ATE (m) after **one** SE(2) fit of all the sessions together to their ground
    truth (the merged map is moved as one rigid body, never session by session)."""
    names = list(estimates)
    est = np.concatenate([estimates[n] for n in names])
    gt = np.concatenate([truths[n] for n in names])
    moved = se2.transform_points(align_se2(est, gt), est[:, :2])
    err = np.linalg.norm(moved - gt[:, :2], axis=1)
    out, start = {}, 0
    for n in names:
        k = len(estimates[n])
        out[n] = float(np.sqrt(np.mean(err[start:start + k] ** 2)))
        start += k
    return out
