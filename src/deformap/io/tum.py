"""The TUM RGB-D trajectory format: one pose per line, ``timestamp tx ty tz qx qy qz qw``.

Timestamps in seconds, position in metres, orientation as a unit quaternion (Hamilton, ``qw``
last) of the body-to-world rotation; ``#`` lines are comments (Sturm et al., "A Benchmark for the
Evaluation of RGB-D SLAM Systems", IROS 2012; the format evo's ``evo_ape tum`` reads). Poses are
projected to the plane ``xy`` with the heading of the body's ``x`` axis (its yaw, for a z-up
world) unless another :class:`~deformap.io.poses.Plane` is given; writing puts planar poses back
in that plane at height 0. Timestamps must strictly increase.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from deformap.atomic import write_text
from deformap.errors import TrajectoryFileError
from deformap.io.poses import (Plane, Trajectory, check_increasing, check_level, data_lines, format_rows,
                               parse_numbers, quaternion_rotations)

FIELDS = ("timestamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw")
DEFAULT_PLANE = Plane("xy", "x")
"""TUM's ground plane: world x-y, heading of the body's x axis (yaw)."""


def read_tum(path: str | os.PathLike[str], plane: Plane = DEFAULT_PLANE) -> Trajectory:
    """Read a TUM trajectory and project it to ``plane``.

    Raises:
        TrajectoryFileError: naming the line and field of a missing, non-numeric or non-finite
            value, a zero quaternion, a timestamp not after the one before, or an empty file.
    """
    p = str(path)
    lines = data_lines(p)
    values = np.array([parse_numbers(p, n, text.split(), FIELDS) for n, text in lines], dtype=np.float64)
    numbers = np.array([n for n, _ in lines], dtype=np.int64)
    norm = np.linalg.norm(values[:, 4:8], axis=1)
    zero = np.flatnonzero(norm < 1e-12)
    if zero.size:
        raise TrajectoryFileError(p, int(numbers[zero[0]]), "qw", "the quaternion (qx qy qz qw) is zero")
    check_increasing(p, values[:, 0], numbers)
    poses, level = plane.project(quaternion_rotations(values[:, 4:8]), values[:, 1:4])
    check_level(p, level, numbers, plane, "qw")
    return Trajectory(poses=poses, timestamps=values[:, 0].copy(), lines=numbers, path=p,
                      source={"format": "tum", "projection": plane.describe()})


def write_tum(path: str | os.PathLike[str], poses: ArrayLike, timestamps: ArrayLike | None = None,
              plane: Plane = DEFAULT_PLANE) -> Path:
    """Write planar poses (N, 3) as a TUM trajectory, atomically; returns the path.

    Args:
        poses: (N, 3) ``(x, y, theta)`` (metres, radians), embedded in ``plane`` at height 0.
        timestamps: (N,) strictly increasing seconds; None writes the pose index (0, 1, 2, ...)
            since the format needs a time on every line.
    """
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    times = np.arange(poses.shape[0], dtype=np.float64) if timestamps is None else np.asarray(timestamps, np.float64)
    if times.shape != (poses.shape[0],):
        raise ValueError(f"timestamps: expected ({poses.shape[0]},), got {times.shape}")
    quats, positions = plane.embed_quaternions(poses)
    write_text(path, "# timestamp tx ty tz qx qy qz qw\n" + format_rows(np.column_stack([times, positions, quats])))
    return Path(path)
