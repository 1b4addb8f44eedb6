"""What the trajectory text formats (TUM, KITTI, CSV, g2o) share: the planar trajectory they read
into, the ground-plane projection of 3-D poses, and line-by-line number parsing that names the file,
the line and the field of any bad value.

**Projection.** A 3-D pose (rotation ``R``, position ``t``, world frame) becomes the planar pose
``(t[a], t[b], atan2(R[b, f], R[a, f]))``: its position in the plane spanned by the world axes
``a`` and ``b``, and the heading in that plane of the body's *forward* axis ``f`` (column ``f`` of
``R``). The plane is oriented by the order of its axes: the heading turns from ``a`` towards
``b``, so ``(a, b, heading)`` composes as SE(2) for any motion that turns about the plane's normal
``a × b``. Conventions per format (each can be changed, see :class:`Plane`):

- TUM (``timestamp tx ty tz qx qy qz qw``): plane ``xy``, forward ``x`` (yaw of a z-up frame);
- KITTI (camera x right, y down, z forward): plane ``xz``, forward ``z`` (the camera's viewing
  direction; with y down, ``x × z`` points up, so the heading is counter-clockwise seen from above).

Writing embeds a planar pose back as the rotation about the plane's normal that gives the forward
axis that heading, at height 0 off the plane: reading a written file gives the same planar poses
to rounding (about 1e-15).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from deformap.errors import TrajectoryFileError

FloatArray = NDArray[np.float64]
AXES = "xyz"


@dataclass(frozen=True)
class Plane:
    """The ground plane of a 3-D trajectory: world axes ``axes[0]``, ``axes[1]`` and the body's
    ``forward`` axis, whose direction in the plane is the planar heading (see the module docstring).

    ``Plane.parse("xz", "z")``; ``forward`` must be one of the plane's two axes (the body axis that
    lies in the plane when the body is level).
    """

    axes: str = "xy"
    forward: str = "x"

    def __post_init__(self) -> None:
        if len(self.axes) != 2 or any(c not in AXES for c in self.axes) or self.axes[0] == self.axes[1]:
            raise ValueError(f"plane: expected two different axes of x, y, z such as 'xy' or 'xz', got {self.axes!r}")
        if self.forward not in self.axes:
            raise ValueError(f"forward axis: must be one of the plane's axes {self.axes[0]!r} or {self.axes[1]!r}, "
                             f"got {self.forward!r}")

    @property
    def indices(self) -> tuple[int, int, int]:
        """``(a, b, f)`` as 0-based indices of x, y, z."""
        return AXES.index(self.axes[0]), AXES.index(self.axes[1]), AXES.index(self.forward)

    @property
    def normal(self) -> FloatArray:
        """The unit normal ``a × b`` of the oriented plane, in world coordinates."""
        a, b, _ = self.indices
        e = np.eye(3)
        return np.cross(e[a], e[b])

    def describe(self) -> str:
        """One line for reports: ``plane xz, heading of the forward axis z``."""
        return f"plane {self.axes}, heading of the forward axis {self.forward}"

    def project(self, rotations: FloatArray, positions: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Planar poses (N, 3) of 3-D poses, and the in-plane length (N,) of the forward axis.

        Args:
            rotations: (N, 3, 3) body-to-world rotations; positions: (N, 3) metres.

        Returns:
            ``(poses, level)``: poses ``(t_a, t_b, heading)`` (metres, radians in ``[-pi, pi)``)
            and ``level`` = the length of the forward axis's projection (1 for a level body, 0
            when the forward axis is perpendicular to the plane and the heading is undefined).
        """
        a, b, f = self.indices
        ca, cb = rotations[:, a, f], rotations[:, b, f]
        heading = np.arctan2(cb, ca)  # in (-pi, pi]; pi is written -pi like everywhere in deformap
        heading = np.where(heading >= np.pi, heading - 2.0 * np.pi, heading)
        return np.column_stack([positions[:, a], positions[:, b], heading]), np.hypot(ca, cb)

    def embed_angle(self, poses: FloatArray) -> FloatArray:
        """Angle (N,) of the rotation about :attr:`normal` whose forward axis has each heading."""
        a, b, f = self.indices
        e = np.eye(3)
        base = math.atan2(e[f][b], e[f][a])  # heading of the forward axis before any rotation
        return np.asarray(poses, dtype=np.float64)[:, 2] - base

    def embed(self, poses: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(N, 3, 3) rotations and (N, 3) positions of planar poses (height 0 off the plane)."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        a, b, _ = self.indices
        alpha = self.embed_angle(poses)
        n = self.normal
        # Rodrigues: R = I + sin(α) [n]x + (1 - cos(α)) [n]x²
        k = np.array([[0.0, -n[2], n[1]], [n[2], 0.0, -n[0]], [-n[1], n[0], 0.0]])
        s, c = np.sin(alpha)[:, None, None], np.cos(alpha)[:, None, None]
        rotations = np.eye(3) + s * k + (1.0 - c) * (k @ k)
        positions = np.zeros((poses.shape[0], 3))
        positions[:, a] = poses[:, 0]
        positions[:, b] = poses[:, 1]
        return rotations, positions

    def embed_quaternions(self, poses: FloatArray) -> tuple[FloatArray, FloatArray]:
        """(N, 4) unit quaternions ``(qx, qy, qz, qw)`` and (N, 3) positions of planar poses."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        _, positions = self.embed(poses)
        half = 0.5 * self.embed_angle(poses)
        quats = np.column_stack([np.outer(np.sin(half), self.normal), np.cos(half)])
        return quats, positions


def parse_plane(axes: str | None, forward: str | None, default: Plane) -> Plane:
    """A :class:`Plane` from command-line words, each falling back to ``default``'s.

    A plane given without a forward axis takes the default's forward axis when it lies in the new
    plane, else the plane's first axis. Raises ValueError (with the reason) for an invalid choice.
    """
    if axes is None and forward is None:
        return default
    plane_axes = (axes or default.axes).lower()
    if forward is None:
        forward = default.forward if default.forward in plane_axes else plane_axes[:1]
    return Plane(plane_axes, forward.lower())


def quaternion_rotations(quats: FloatArray) -> FloatArray:
    """(N, 3, 3) rotations of (N, 4) quaternions ``(qx, qy, qz, qw)`` (Hamilton, normalised here)."""
    q = np.asarray(quats, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    x, y, z, w = q.T
    return np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], axis=-1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], axis=-1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1),
    ], axis=1)


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Planar poses read from a trajectory file.

    Attributes:
        poses: (N, 3) ``(x, y, theta)`` in the file's world frame after projection (metres, radians).
        timestamps: (N,) seconds as written in the file, or None when the format has none.
        lines: (N,) 1-based line number of each pose in its file (for messages).
        path: the file read.
        source: JSON-ready facts about the reading (format, projection).
    """

    poses: FloatArray
    timestamps: FloatArray | None
    lines: NDArray[np.int64]
    path: str
    source: dict[str, object]

    def __len__(self) -> int:
        return int(self.poses.shape[0])


# -- text parsing -----------------------------------------------------------------------------


def data_lines(path: str | os.PathLike[str], comment: str = "#") -> list[tuple[int, str]]:
    """``(line number, text)`` of each line holding data: blank lines and ``comment`` lines skipped.

    Raises:
        TrajectoryFileError: the file is missing, a folder, not text, or has no data line.
    """
    p = str(path)
    if not os.path.exists(p):
        raise TrajectoryFileError(p, 0, "<file>", "no such file")
    if os.path.isdir(p):
        raise TrajectoryFileError(p, 0, "<file>", "is a folder, expected a text file")
    try:
        with open(p, encoding="utf-8") as handle:
            text = handle.read()
    except UnicodeDecodeError:
        raise TrajectoryFileError(p, 0, "<file>", "not a text file (not UTF-8)") from None
    except OSError as exc:
        raise TrajectoryFileError(p, 0, "<file>", f"cannot be read ({exc.strerror or exc})") from None
    out = []
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if stripped and not stripped.startswith(comment):
            out.append((number, stripped))
    if not out:
        raise TrajectoryFileError(p, 0, "<file>", "empty: no data line")
    return out


def parse_numbers(path: str, line: int, tokens: Sequence[str], names: Sequence[str]) -> list[float]:
    """The finite numbers of one line's ``tokens``, one per field of ``names``.

    Raises:
        TrajectoryFileError: too few or too many numbers (the first missing field is named), a
            token that is not a number, or a NaN/inf (the field and the value are named).
    """
    if len(tokens) < len(names):
        raise TrajectoryFileError(path, line, names[len(tokens)],
                                  f"too few numbers: expected {len(names)} ({' '.join(names)}), got {len(tokens)}")
    if len(tokens) > len(names):
        raise TrajectoryFileError(path, line, "<line>",
                                  f"too many numbers: expected {len(names)} ({' '.join(names)}), got {len(tokens)}")
    values = []
    for token, name in zip(tokens, names):
        try:
            value = float(token)
        except ValueError:
            raise TrajectoryFileError(path, line, name, f"not a number ({token!r})") from None
        if not math.isfinite(value):
            raise TrajectoryFileError(path, line, name, f"not a finite number ({token!r})")
        values.append(value)
    return values


def check_increasing(path: str, times: FloatArray, lines: NDArray[np.int64], field: str = "timestamp") -> None:
    """Raise a :class:`TrajectoryFileError` at the first time not strictly after the one before."""
    bad = np.flatnonzero(np.diff(times) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise TrajectoryFileError(path, int(lines[i]), field,
                                  f"not increasing: {float(times[i])!r} after {float(times[i - 1])!r} (line {int(lines[i - 1])})")


def check_level(path: str, level: FloatArray, lines: NDArray[np.int64], plane: Plane, field: str) -> None:
    """Raise where the forward axis is (nearly) perpendicular to the plane: no heading there."""
    bad = np.flatnonzero(level < 1e-6)
    if bad.size:
        i = int(bad[0])
        raise TrajectoryFileError(path, int(lines[i]), field,
                                  f"the forward axis {plane.forward} is perpendicular to the plane {plane.axes}, "
                                  "so the pose has no heading there (choose another --plane/--forward)")


def wrap_if_outside(theta: FloatArray) -> FloatArray:
    """Angles wrapped to ``[-pi, pi)``, leaving those already inside bit-for-bit unchanged."""
    theta = np.asarray(theta, dtype=np.float64)
    inside = (theta >= -np.pi) & (theta < np.pi)
    return np.where(inside, theta, (theta + np.pi) % (2.0 * np.pi) - np.pi)


def format_number(value: float) -> str:
    """The shortest text that reads back as exactly ``value`` (Python's ``repr``)."""
    return repr(float(value))


def format_rows(rows: FloatArray) -> str:
    """Space-separated rows of round-trip-exact numbers, one line each."""
    return "".join(" ".join(map(format_number, row)) + "\n" for row in np.asarray(rows, dtype=np.float64).tolist())
