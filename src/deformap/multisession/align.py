"""Rigid SE(2) fits of point sets and the absolute trajectory error (ATE) of merged sessions.

The fit is the closed-form least-squares rotation and translation (Kabsch / Umeyama without
scale, in 2-D): ``dst ≈ R(θ) src + t`` over positions (metres). The ATE of a trajectory is the
root mean square of its position errors after such a fit to the ground truth, in metres.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from deformap import se2


def fit_se2(source_xy: ArrayLike, target_xy: ArrayLike) -> NDArray[np.float64]:
    """The SE(2) transform ``(x m, y m, θ rad)`` that moves ``source_xy`` onto ``target_xy``
    (both (n, 2), n >= 1) in least squares: ``target ≈ R(θ) source + (x, y)``.

    >>> import numpy as np
    >>> src = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 2.0]])
    >>> dst = se2.transform_points([5.0, -1.0, np.pi / 2], src)
    >>> np.round(fit_se2(src, dst), 6).tolist()
    [5.0, -1.0, 1.570796]
    """
    src = np.asarray(source_xy, dtype=np.float64).reshape(-1, 2)
    dst = np.asarray(target_xy, dtype=np.float64).reshape(-1, 2)
    if src.shape != dst.shape or src.shape[0] == 0:
        raise ValueError(f"fit_se2: need two non-empty (n, 2) arrays of the same shape, got {src.shape} and {dst.shape}")
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - mu_s, dst - mu_d
    # The optimal angle of a 2-D Procrustes problem: atan2 of the cross and dot sums.
    theta = float(np.arctan2((a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]).sum(), (a * b).sum()))
    c, s = np.cos(theta), np.sin(theta)
    t = mu_d - np.array([c * mu_s[0] - s * mu_s[1], s * mu_s[0] + c * mu_s[1]])
    return np.array([t[0], t[1], theta])


def aligned_errors(estimate: ArrayLike, truth: ArrayLike) -> NDArray[np.float64]:
    """(n,) position errors (m) of ``estimate`` after one SE(2) fit of all of it to ``truth``."""
    est = np.asarray(estimate, dtype=np.float64).reshape(-1, 3)
    gt = np.asarray(truth, dtype=np.float64).reshape(-1, 3)
    moved = se2.compose(fit_se2(est[:, :2], gt[:, :2]), est)
    return np.linalg.norm(moved[:, :2] - gt[:, :2], axis=1)


def ate_m(estimate: ArrayLike, truth: ArrayLike) -> float:
    """Absolute trajectory error (RMSE of positions, m) after one SE(2) fit of ``estimate`` to ``truth``."""
    err = aligned_errors(estimate, truth)
    return float(np.sqrt(np.mean(err**2)))


def merged_ate_m(estimates: dict[str, NDArray[np.float64]], truths: dict[str, NDArray[np.float64]]
                 ) -> dict[str, float]:
    """Each session's ATE (m) after **one** SE(2) fit of all the sessions together to their ground
    truth (the merged map is moved as one rigid body, never session by session)."""
    names = list(estimates)
    est = np.concatenate([estimates[n] for n in names])
    gt = np.concatenate([truths[n] for n in names])
    err = aligned_errors(est, gt)
    out, start = {}, 0
    for n in names:
        k = len(estimates[n])
        out[n] = float(np.sqrt(np.mean(err[start:start + k] ** 2)))
        start += k
    return out
