"""SE(2) algebra on arrays of poses ``(x, y, theta)``: metres and radians.

A pose ``p`` in frame ``A`` maps points from the pose's local frame into ``A``:
``point_A = R(theta) @ point_local + (x, y)``. Every function broadcasts over leading dimensions
(``(..., 3)`` arrays) and returns angles wrapped to ``[-pi, pi)``.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def wrap_angle(theta: ArrayLike) -> FloatArray:
    """Wrap angles (radians) to ``[-pi, pi)``."""
    theta = np.asarray(theta, dtype=np.float64)
    return (theta + np.pi) % (2.0 * np.pi) - np.pi


def _as_poses(poses: ArrayLike, name: str = "poses") -> FloatArray:
    arr = np.asarray(poses, dtype=np.float64)
    if arr.shape[-1:] != (3,):
        raise ValueError(f"{name}: expected shape (..., 3), got {arr.shape}")
    return arr


def compose(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """``a ⊕ b``: pose ``b`` (expressed in the frame of ``a``) expressed in ``a``'s parent frame."""
    a = _as_poses(a, "a")
    b = _as_poses(b, "b")
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    return np.stack([x, y, wrap_angle(a[..., 2] + b[..., 2])], axis=-1)


def inverse(a: ArrayLike) -> FloatArray:
    """``a⁻¹``, so that ``compose(a, inverse(a))`` is the identity."""
    a = _as_poses(a, "a")
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = -(c * a[..., 0] + s * a[..., 1])
    y = -(-s * a[..., 0] + c * a[..., 1])
    return np.stack([x, y, wrap_angle(-a[..., 2])], axis=-1)


def between(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """``a⁻¹ ⊕ b``: pose ``b`` expressed in the frame of pose ``a`` (both in the same frame)."""
    a = _as_poses(a, "a")
    b = _as_poses(b, "b")
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    dx = b[..., 0] - a[..., 0]
    dy = b[..., 1] - a[..., 1]
    return np.stack([c * dx + s * dy, -s * dx + c * dy, wrap_angle(b[..., 2] - a[..., 2])], axis=-1)


def transform_points(pose: ArrayLike, points: ArrayLike) -> FloatArray:
    """Map ``(..., 2)`` points from the local frame of ``pose`` into its parent frame."""
    pose = _as_poses(pose, "pose")
    pts = np.asarray(points, dtype=np.float64)
    if pts.shape[-1:] != (2,):
        raise ValueError(f"points: expected shape (..., 2), got {pts.shape}")
    c, s = np.cos(pose[..., 2]), np.sin(pose[..., 2])
    x = pose[..., 0] + c * pts[..., 0] - s * pts[..., 1]
    y = pose[..., 1] + s * pts[..., 0] + c * pts[..., 1]
    return np.stack([x, y], axis=-1)


def relative_motions(poses: ArrayLike) -> FloatArray:
    """Odometry of a trajectory: ``between(poses[i], poses[i+1])`` for each step, shape (N-1, 3)."""
    poses = _as_poses(poses)
    return between(poses[:-1], poses[1:])


def integrate(motions: ArrayLike, start: ArrayLike = (0.0, 0.0, 0.0)) -> FloatArray:
    """Dead reckoning: chain relative motions (N-1, 3) from ``start``; returns (N, 3) poses.

    The inverse of :func:`relative_motions` up to floating-point error. Sequential by nature, but
    vectorised: the heading is a cumulative sum, then each step's translation is rotated by the
    heading before it and cumulatively summed.
    """
    motions = _as_poses(motions, "motions")
    start = _as_poses(start, "start").reshape(3)
    headings = start[2] + np.concatenate([[0.0], np.cumsum(motions[:, 2])])
    c, s = np.cos(headings[:-1]), np.sin(headings[:-1])
    steps = np.stack([c * motions[:, 0] - s * motions[:, 1], s * motions[:, 0] + c * motions[:, 1]], axis=-1)
    xy = start[:2] + np.concatenate([np.zeros((1, 2)), np.cumsum(steps, axis=0)])
    return np.column_stack([xy, wrap_angle(headings)])


def travel_distance(poses: ArrayLike) -> FloatArray:
    """Cumulative distance travelled (metres) along a trajectory, shape (N,), starting at 0."""
    poses = _as_poses(poses)
    if poses.shape[0] == 0:
        return np.zeros(0)
    steps = np.linalg.norm(np.diff(poses[:, :2], axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def rigid_alignment(query_pose: ArrayLike, reference_pose: ArrayLike) -> FloatArray:
    """The transform ``T`` (query frame → reference frame) with ``compose(T, query_pose) = reference_pose``."""
    return compose(reference_pose, inverse(query_pose))


def adjoint(poses: ArrayLike) -> FloatArray:
    """The adjoint matrices ``Ad_T`` (..., 3, 3) of poses ``T = (x, y, theta)``.

    Tangent vectors are ordered ``(v_x, v_y, omega)`` (metres, radians), as in gtsam's Pose2, and
    ``T ⊕ Exp(xi) = Exp(Ad_T xi) ⊕ T``: ``Ad_T`` carries a perturbation expressed in the local
    frame of ``T`` into ``T``'s parent frame. ``Ad_T = [[R, (y, -x)ᵀ], [0, 0, 1]]``.
    """
    poses = _as_poses(poses)
    c, s = np.cos(poses[..., 2]), np.sin(poses[..., 2])
    out = np.zeros(poses.shape[:-1] + (3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 0, 2] = c, -s, poses[..., 1]
    out[..., 1, 0], out[..., 1, 1], out[..., 1, 2] = s, c, -poses[..., 0]
    out[..., 2, 2] = 1.0
    return out


def logmap(poses: ArrayLike) -> FloatArray:
    """The SE(2) logarithm (..., 3) of poses: the tangent vector ``(v_x, v_y, omega)`` with
    ``Exp(xi) = T`` (gtsam's ``Pose2.Logmap``), metres and radians, ``omega`` in ``[-pi, pi)``.

    ``v = V(omega)⁻¹ t`` with ``V = [[a, -b], [b, a]]``, ``a = sin(ω)/ω``, ``b = (1 - cos(ω))/ω``;
    a series replaces ``a`` and ``b`` near ``ω = 0``.
    """
    poses = _as_poses(poses)
    w = wrap_angle(poses[..., 2])
    small = np.abs(w) < 1e-6
    safe = np.where(small, 1.0, w)
    a = np.where(small, 1.0 - w**2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, w / 2.0 - w**3 / 24.0, (1.0 - np.cos(safe)) / safe)
    det = a**2 + b**2
    x, y = poses[..., 0], poses[..., 1]
    return np.stack([(a * x + b * y) / det, (-b * x + a * y) / det, w], axis=-1)
