"""KITTI odometry ground-truth poses (``poses/NN.txt``) projected to SE(2) on the ground plane.

Each row holds the first three rows of a 4x4 camera pose (row-major, metres) in the frame of the
first camera pose. KITTI's camera axes are x right, y down, z forward, so the ground plane is x-z.
The planar pose is ``(u, v, θ) = (t_x, t_z, atan2(R_zz, R_xz))``: the position in (x, z) and the
direction of the camera's forward axis (third column of R) in that plane. Driving turns the camera
about y, which is a proper rotation of the (x, z) plane, so SE(2) composition holds in (u, v).
"""

from __future__ import annotations

import os

import numpy as np
from numpy.typing import NDArray

from deformap.errors import InputError

REVISIT_SEQUENCES = ("00", "02", "05", "06", "09")
"""Sequences whose drives pass the same streets again (the candidate maps of the kitti benchmark)."""


def read_kitti_poses(path: str | os.PathLike[str]) -> NDArray[np.float64]:
    """(N, 3, 4) pose matrices from a KITTI ``poses/NN.txt`` (12 floats per row)."""
    try:
        raw = np.loadtxt(path, dtype=np.float64, ndmin=2)
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: cannot read KITTI poses ({exc})") from None
    if raw.shape[1] != 12:
        raise InputError(f"{path}: expected 12 numbers per row, got {raw.shape[1]}")
    if not np.isfinite(raw).all():
        raise InputError(f"{path}: non-finite value in row {int(np.flatnonzero(~np.isfinite(raw).all(axis=1))[0])}")
    return raw.reshape(-1, 3, 4)


def ground_plane_poses(matrices: NDArray[np.float64]) -> NDArray[np.float64]:
    """(N, 3) planar poses ``(t_x, t_z, heading)`` (metres, radians) from (N, 3, 4) camera poses."""
    m = np.asarray(matrices, dtype=np.float64)
    heading = np.arctan2(m[:, 2, 2], m[:, 0, 2])
    return np.column_stack([m[:, 0, 3], m[:, 2, 3], heading])


def read_kitti_ground_plane(path: str | os.PathLike[str]) -> NDArray[np.float64]:
    """The planar ground-truth trajectory of one KITTI sequence file."""
    return ground_plane_poses(read_kitti_poses(path))
