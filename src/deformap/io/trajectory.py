"""One entry point to the trajectory formats: guess a file's format from its content, read any of
them into a planar :class:`~deformap.io.poses.Trajectory`.

Guessing looks at the first data line (blank and ``#`` lines skipped): a line starting with an
upper-case tag (``VERTEX_SE2``, ``EDGE_SE2``, ...) is g2o; a line with commas is CSV (its header);
otherwise 8 numbers are TUM and 12 numbers KITTI. Anything else cannot be told apart and is an
error asking for ``--format``.
"""

from __future__ import annotations

import os
import re

import numpy as np

from deformap import se2
from deformap.errors import TrajectoryFileError
from deformap.io import csv as csv_format
from deformap.io import g2o, kitti, tum
from deformap.io.poses import Plane, Trajectory, data_lines

FORMATS = ("tum", "kitti", "g2o", "csv")
"""The trajectory formats deformap reads and writes."""
EXTENSIONS = {"tum": "tum", "kitti": "txt", "g2o": "g2o", "csv": "csv"}
"""File ending written for each format."""
DEFAULT_PLANES = {"tum": tum.DEFAULT_PLANE, "kitti": kitti.DEFAULT_PLANE}
"""The ground plane of each 3-D format (the planar formats need none)."""
_TAG = re.compile(r"^[A-Z][A-Z0-9_:]*$")


def guess_format(path: str | os.PathLike[str]) -> str:
    """The format of a trajectory file, from its first data line (see the module docstring).

    Raises:
        TrajectoryFileError: the file is missing or empty, or its first line fits no format.
    """
    p = str(path)
    number, text = data_lines(p)[0]
    first = text.split()[0]
    if _TAG.match(first):
        return "g2o"
    if "," in text:
        return "csv"
    count = len(text.split())
    if count == len(tum.FIELDS):
        return "tum"
    if count == len(kitti.FIELDS):
        return "kitti"
    raise TrajectoryFileError(p, number, "<format>",
                              f"cannot tell the format from a line of {count} fields (TUM has 8, KITTI 12, "
                              "g2o starts with a tag, CSV has commas); give --format tum|kitti|g2o|csv")


def g2o_trajectory(graph: g2o.G2oGraph) -> Trajectory:
    """The vertex poses of a g2o graph in id order; an edges-only graph gives the dead reckoning of
    its sequential edges ``k -> k+1`` from the origin (see :func:`sequential_odometry`)."""
    if graph.ids.size:
        order = np.argsort(graph.ids, kind="stable")
        ids = graph.ids[order]
        check_consecutive(graph.path, ids, graph.vertex_lines[order])
        return Trajectory(poses=graph.poses[order], timestamps=None, lines=graph.vertex_lines[order], path=graph.path,
                          source={"format": "g2o", "projection": "planar VERTEX_SE2 poses, no projection", "poses": "vertices"})
    ids = np.unique(np.concatenate([graph.edges.i, graph.edges.j]))
    if ids.size == 0:
        raise TrajectoryFileError(graph.path, 0, "<file>", "no VERTEX_SE2 and no EDGE_SE2 line")
    check_consecutive(graph.path, ids, None)
    odo, _, lines = sequential_odometry(graph, int(ids[0]), ids.shape[0])
    return Trajectory(poses=se2.integrate(odo), timestamps=None, lines=np.concatenate([[lines[0]], lines]),
                      path=graph.path,
                      source={"format": "g2o", "projection": "planar EDGE_SE2 measurements, no projection",
                              "poses": "dead reckoning of the sequential edges (the file has no vertices)"})


def check_consecutive(path: str, ids: np.ndarray, lines: np.ndarray | None) -> None:
    """Raise unless the sorted vertex ids are consecutive integers (a map is one chain of poses)."""
    gap = np.flatnonzero(np.diff(ids) != 1)
    if gap.size:
        k = int(gap[0])
        line = 0 if lines is None else int(lines[k + 1])
        raise TrajectoryFileError(path, line, "id", f"vertex ids jump from {int(ids[k])} to {int(ids[k + 1])}: "
                                  "a map needs one chain of consecutive ids")


def sequential_odometry(graph: g2o.G2oGraph, first_id: int, count: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The odometry of a chain of ``count`` vertices from ``first_id``: for each step ``k -> k+1`` the
    first edge from ``k`` to ``k+1`` in the file.

    Returns:
        ``(measurement (count-1, 3), information (count-1, 3, 3), lines (count-1,))``.

    Raises:
        TrajectoryFileError: a step has no edge ``k -> k+1`` (the file's line of vertex k+1, or 0).
    """
    e = graph.edges
    step = e.i - first_id
    sequential = (e.j == e.i + 1) & (step >= 0) & (step < count - 1)
    idx = np.flatnonzero(sequential)
    # the first edge of each step wins; later duplicates are treated like loop closures
    steps, first = np.unique(step[idx], return_index=True)
    if steps.shape[0] != count - 1:
        have = np.zeros(count - 1, dtype=bool)
        have[steps] = True
        k = int(np.flatnonzero(~have)[0])
        raise TrajectoryFileError(graph.path, 0, "EDGE_SE2",
                                  f"no odometry edge {first_id + k} -> {first_id + k + 1}: a map needs an edge "
                                  "between each pair of consecutive vertices")
    chosen = idx[first]
    return e.measurement[chosen], e.information[chosen], e.lines[chosen]


def read_trajectory(path: str | os.PathLike[str], format: str | None = None, plane: Plane | None = None,
                    times_path: str | os.PathLike[str] | None = None) -> Trajectory:
    """Read a trajectory file of any of :data:`FORMATS` (guessed when ``format`` is None).

    Args:
        plane: the ground plane of TUM and KITTI poses (default: the format's own, see
            :mod:`deformap.io.poses`); ignored by the planar formats.
        times_path: KITTI only: the times file (one number per pose line).
    """
    fmt = format or guess_format(path)
    if fmt not in FORMATS:
        raise TrajectoryFileError(str(path), 0, "<format>", f"unknown format {fmt!r}; choose one of {', '.join(FORMATS)}")
    if fmt == "tum":
        return tum.read_tum(path, plane or tum.DEFAULT_PLANE)
    if fmt == "kitti":
        return kitti.read_kitti(path, plane or kitti.DEFAULT_PLANE, times_path)
    if fmt == "csv":
        return csv_format.read_csv(path)
    return g2o_trajectory(g2o.read_g2o(path))
