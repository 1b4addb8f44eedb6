"""Absolute trajectory error (ATE) of merged maps against ground truth, after one rigid alignment.

The merged poses of a hypothesis are in the reference map's frame, the ground truth in the world
frame; the two differ by an unknown rigid motion. One SE(2) alignment (no scale) is fitted to the
*whole* merged map, query and reference poses together, by least squares on the positions (Horn's
closed form, as Umeyama writes it for 2-D without scale: centre both point sets, rotation from the
SVD of their cross-covariance with the determinant forced to +1, then the translation). Fitting
one transform to both maps means a hypothesis that places the query wrongly against the reference
cannot hide it: the alignment cannot move one map without the other. The error of a pose is the
distance (metres) between its aligned position and its true position; the ATE of a set of poses is
the root mean square of those distances. Headings are not part of the fit or the error.

References: B. K. P. Horn, "Closed-form solution of absolute orientation using unit quaternions",
JOSA A 1987; S. Umeyama, "Least-squares estimation of transformation parameters between two point
patterns", IEEE TPAMI 1991.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from deformap.geometry import se2

FloatArray = NDArray[np.float64]
ALIGNMENT = ("one SE(2) least-squares alignment (Horn/Umeyama, no scale) of the positions of the whole merged "
             "map (query and reference together) onto the ground truth; ATE = RMS position error in metres")


def align_se2(source: ArrayLike, target: ArrayLike) -> FloatArray:
    """The SE(2) transform ``(x, y, θ)`` minimising ``Σ |T · source_i - target_i|²`` over positions.

    Args:
        source, target: (N, 2) or (N, 3) positions (only x, y are used), N >= 2 not all equal.
    """
    src = np.asarray(source, dtype=np.float64)[:, :2]
    dst = np.asarray(target, dtype=np.float64)[:, :2]
    mu_s, mu_t = src.mean(axis=0), dst.mean(axis=0)
    cross = (dst - mu_t).T @ (src - mu_s)
    u, _, vt = np.linalg.svd(cross)
    d = np.diag([1.0, np.sign(np.linalg.det(u @ vt)) or 1.0])
    rot = u @ d @ vt
    shift = mu_t - rot @ mu_s
    return np.array([shift[0], shift[1], float(np.arctan2(rot[1, 0], rot[0, 0]))])


@dataclass(frozen=True)
class TrajectoryError:
    """ATE (metres) of the query part, the reference part and the whole merged map, and the alignment."""

    query_m: float
    reference_m: float
    merged_m: float
    alignment: tuple[float, float, float]

    def to_dict(self) -> dict[str, float | list[float]]:
        return {"query_m": self.query_m, "reference_m": self.reference_m, "merged_m": self.merged_m,
                "alignment": list(self.alignment)}


def _rms(residual: FloatArray) -> float:
    return float(np.sqrt(np.mean(np.sum(residual**2, axis=1)))) if residual.size else 0.0


def merged_map_error(merged_query: ArrayLike, merged_reference: ArrayLike, query_gt: ArrayLike,
                     reference_gt: ArrayLike) -> TrajectoryError:
    """ATE of a merged map (both parts in the reference frame) against the maps' ground truth."""
    mq, mr = np.asarray(merged_query, dtype=np.float64), np.asarray(merged_reference, dtype=np.float64)
    gq, gr = np.asarray(query_gt, dtype=np.float64), np.asarray(reference_gt, dtype=np.float64)
    t = align_se2(np.vstack([mq, mr]), np.vstack([gq, gr]))
    rq = se2.transform_points(t, mq[:, :2]) - gq[:, :2]
    rr = se2.transform_points(t, mr[:, :2]) - gr[:, :2]
    return TrajectoryError(_rms(rq), _rms(rr), _rms(np.vstack([rq, rr])), (float(t[0]), float(t[1]), float(t[2])))


def single_map_error(poses: ArrayLike, ground_truth: ArrayLike) -> float:
    """ATE (metres) of one map's own estimate against its ground truth, aligned on its own."""
    p, g = np.asarray(poses, dtype=np.float64), np.asarray(ground_truth, dtype=np.float64)
    t = align_se2(p, g)
    return _rms(se2.transform_points(t, p[:, :2]) - g[:, :2])
