"""KITTI odometry poses (``poses/NN.txt``) and times (``times/NN.txt``), read to and written from
planar trajectories.

Each pose line holds the first three rows of a 4x4 camera pose (row-major, 12 numbers, metres) in
the frame of the first camera pose (Geiger, Lenz and Urtasun, CVPR 2012). KITTI's camera axes are
x right, y down, z forward, so the ground plane is x-z. The planar pose is ``(u, v, θ) = (t_x, t_z,
atan2(R_zz, R_xz))``: the position in (x, z) and the direction of the camera's forward axis (third
column of R) in that plane. Driving turns the camera about y, which is a proper rotation of the
(x, z) plane, so SE(2) composition holds in (u, v) (:class:`~deformap.io.poses.Plane` ``("xz",
"z")``; another plane can be chosen). A times file has one number (seconds) per pose line.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from deformap.atomic import write_text
from deformap.errors import TrajectoryFileError
from deformap.io.poses import (Plane, Trajectory, check_increasing, check_level, data_lines, format_rows,
                               parse_numbers)

FIELDS = tuple(f"r{i}{j}" if j < 3 else f"t{'xyz'[i]}" for i in range(3) for j in range(4))
"""The 12 numbers of a line: ``r00 r01 r02 tx r10 r11 r12 ty r20 r21 r22 tz``."""
DEFAULT_PLANE = Plane("xz", "z")
"""KITTI's ground plane: camera x-z, heading of the forward (z) axis."""


def _read_rows(path: str | os.PathLike[str]) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    p = str(path)
    lines = data_lines(p)
    values = np.array([parse_numbers(p, n, text.split(), FIELDS) for n, text in lines], dtype=np.float64)
    return values, np.array([n for n, _ in lines], dtype=np.int64)


def read_kitti_poses(path: str | os.PathLike[str]) -> NDArray[np.float64]:
    """(N, 3, 4) pose matrices ``[R | t]`` of a KITTI pose file (errors name line and field)."""
    values, _ = _read_rows(path)
    return values.reshape(-1, 3, 4)


def ground_plane_poses(matrices: NDArray[np.float64], plane: Plane = DEFAULT_PLANE) -> NDArray[np.float64]:
    """(N, 3) planar poses (``(t_x, t_z, heading)`` by default; metres, radians) of (N, 3, 4) poses."""
    m = np.asarray(matrices, dtype=np.float64)
    poses, _ = plane.project(m[:, :, :3], m[:, :, 3])
    return poses


def read_kitti_times(path: str | os.PathLike[str]) -> NDArray[np.float64]:
    """(N,) strictly increasing times (seconds) of a KITTI ``times/NN.txt``."""
    p = str(path)
    lines = data_lines(p)
    times = np.array([parse_numbers(p, n, text.split(), ("time",))[0] for n, text in lines], dtype=np.float64)
    check_increasing(p, times, np.array([n for n, _ in lines], dtype=np.int64), "time")
    return times


def read_kitti(path: str | os.PathLike[str], plane: Plane = DEFAULT_PLANE,
               times_path: str | os.PathLike[str] | None = None) -> Trajectory:
    """Read a KITTI pose file (and optionally its times file) and project it to ``plane``.

    Raises:
        TrajectoryFileError: a bad line (line and field named), an empty file, a times file whose
            line count differs from the pose count.
    """
    p = str(path)
    values, numbers = _read_rows(p)
    matrices = values.reshape(-1, 3, 4)
    poses, level = plane.project(matrices[:, :, :3], matrices[:, :, 3])
    check_level(p, level, numbers, plane, FIELDS[plane.indices[1] * 4 + plane.indices[2]])
    times = None
    if times_path is not None:
        times = read_kitti_times(times_path)
        if times.shape[0] != poses.shape[0]:
            raise TrajectoryFileError(str(times_path), 0, "time",
                                      f"{times.shape[0]} times for the {poses.shape[0]} poses of {p}")
    return Trajectory(poses=poses, timestamps=times, lines=numbers, path=p,
                      source={"format": "kitti", "projection": plane.describe(),
                              "times": None if times_path is None else str(times_path)})


def read_kitti_ground_plane(path: str | os.PathLike[str]) -> NDArray[np.float64]:
    """The planar trajectory (N, 3) of one KITTI pose file, in the default plane."""
    return read_kitti(path).poses


def write_kitti(path: str | os.PathLike[str], poses: ArrayLike, plane: Plane = DEFAULT_PLANE) -> Path:
    """Write planar poses (N, 3) as a KITTI pose file (12 numbers a line), atomically.

    The format has no times: write them with :func:`write_kitti_times` beside it.
    """
    rotations, positions = plane.embed(np.asarray(poses, dtype=np.float64).reshape(-1, 3))
    matrices = np.concatenate([rotations, positions[:, :, None]], axis=2).reshape(-1, 12)
    write_text(path, format_rows(matrices))
    return Path(path)


def write_kitti_times(path: str | os.PathLike[str], timestamps: ArrayLike) -> Path:
    """Write (N,) times in seconds, one per line (KITTI's ``times/NN.txt``), atomically."""
    write_text(path, format_rows(np.asarray(timestamps, dtype=np.float64).reshape(-1, 1)))
    return Path(path)
