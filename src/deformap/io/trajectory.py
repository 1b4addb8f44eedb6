"""The one table of trajectory formats, and the entry points that read it.

:data:`TRAJECTORY_FORMATS` holds one :class:`TrajectoryFormat` per format (its reader, writer,
file extension and default ground plane), registered with :func:`register_format`: the importer
(:func:`read_trajectory`), the exporter (:mod:`deformap.io.exporter`), the merge's trajectory
files (:mod:`deformap.multisession.export`), the ``--format`` choices of ``deformap import`` and
``deformap export`` and the tests all read it. A new format is one module that calls
:func:`register_format` (and is imported by ``deformap.io``).

Guessing looks at the first data line (blank and ``#`` lines skipped): a line starting with an
upper-case tag (``VERTEX_SE2``, ``EDGE_SE2``, ...) is g2o; a line with commas is CSV (its header);
otherwise 8 numbers are TUM and 12 numbers KITTI. Anything else cannot be told apart and is an
error asking for ``--format``.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from deformap.geometry import se2
from deformap.errors import TrajectoryFileError
from deformap.io import csv as csv_format
from deformap.io import g2o, kitti, tum
from deformap.io.poses import Plane, Trajectory, data_lines
from deformap.maps import Map
from deformap.plugins import import_package_modules

Reader = Callable[[str, "Plane | None", "str | None"], Trajectory]
"""``(path, plane or None for the format's default, KITTI-style times path or None) -> Trajectory``."""
Writer = Callable[[Path, NDArray[np.float64], Map, "Plane | None"], list[Path]]
"""``(path, (N, 3) planar poses (x m, y m, θ rad), the map they belong to (timestamps, odometry),
plane or None) -> the files written``."""


@dataclass(frozen=True)
class TrajectoryFormat:
    """One trajectory format.

    Attributes:
        name: what ``--format`` takes.
        extension: the file ending written (without the dot).
        plane: the default ground plane of a 3-D format; None for a planar one.
        read: its :data:`Reader`; write: its :data:`Writer`.
    """

    name: str
    extension: str
    plane: Plane | None
    read: Reader
    write: Writer


TRAJECTORY_FORMATS: dict[str, TrajectoryFormat] = {}
"""The registered formats by name, in registration order."""


def register_format(name: str, extension: str, plane: Plane | None, read: Reader, write: Writer) -> TrajectoryFormat:
    """Add a format to :data:`TRAJECTORY_FORMATS` (ValueError for a name already taken)."""
    if name in TRAJECTORY_FORMATS:
        raise ValueError(f"trajectory format {name!r} is already registered")
    TRAJECTORY_FORMATS[name] = TrajectoryFormat(name, extension, plane, read, write)
    return TRAJECTORY_FORMATS[name]


def format_names() -> tuple[str, ...]:
    """Names of the registered formats (the ``--format`` choices)."""
    return tuple(TRAJECTORY_FORMATS)


def get_format(name: str, path: str | os.PathLike[str] | None = None) -> TrajectoryFormat:
    """The format registered as ``name``; a :class:`TrajectoryFileError` naming ``path`` if none."""
    try:
        return TRAJECTORY_FORMATS[name]
    except KeyError:
        raise TrajectoryFileError(str(path or "<format>"), 0, "<format>",
                                  f"unknown format {name!r}; choose one of {', '.join(TRAJECTORY_FORMATS)}") from None
_IO_PATH = [str(Path(__file__).resolve().parent)]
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
    """Read a trajectory file of any registered format (guessed when ``format`` is None).

    Args:
        plane: the ground plane of TUM and KITTI poses (default: the format's own, see
            :mod:`deformap.io.poses`); ignored by the planar formats.
        times_path: KITTI only: the times file (one number per pose line).
    """
    spec = get_format(format or guess_format(path), path)
    return spec.read(path, plane, times_path)


def odometry_edges(m: Map, offset: int = 0) -> g2o.G2oEdges:
    """The map's odometry as g2o edges ``offset+i -> offset+i+1`` (information = inverse covariance)."""
    n = len(m) - 1
    i = np.arange(n, dtype=np.int64) + offset
    return g2o.G2oEdges.from_arrays(i, i + 1, m.odometry, g2o.information_from_covariance(m.odometry_cov))


def _write_kitti(path: Path, poses: NDArray[np.float64], m: Map, plane: Plane | None) -> list[Path]:
    out = [kitti.write_kitti(path, poses, plane or kitti.DEFAULT_PLANE)]
    if m.timestamps is not None:
        out.append(kitti.write_kitti_times(path.with_suffix(".times.txt"), m.timestamps))
    return out


register_format("tum", "tum", tum.DEFAULT_PLANE,
                lambda path, plane, _times: tum.read_tum(path, plane or tum.DEFAULT_PLANE),
                lambda path, poses, m, plane: [tum.write_tum(path, poses, m.timestamps, plane or tum.DEFAULT_PLANE)])
register_format("kitti", "txt", kitti.DEFAULT_PLANE,
                lambda path, plane, times: kitti.read_kitti(path, plane or kitti.DEFAULT_PLANE, times), _write_kitti)
register_format("g2o", "g2o", None, lambda path, _plane, _times: g2o_trajectory(g2o.read_g2o(path)),
                lambda path, poses, m, _plane: [g2o.write_g2o(path, poses, odometry_edges(m))])
register_format("csv", "csv", None, lambda path, _plane, _times: csv_format.read_csv(path),
                lambda path, poses, m, _plane: [csv_format.write_csv(path, poses, m.timestamps)])


# A contributor's format is one module of deformap.io calling register_format: import them all.
import_package_modules("deformap.io", _IO_PATH)
