"""2-D pose graphs in g2o's text format: ``VERTEX_SE2 id x y theta`` and ``EDGE_SE2 i j dx dy
dtheta I11 I12 I13 I22 I23 I33``.

An edge measures pose ``j`` in the frame of pose ``i`` (metres, radians) with the information
matrix (inverse covariance, order x, y, theta) given by its upper triangle, row-major (Kümmerle et
al., "g2o: A General Framework for Graph Optimization", ICRA 2011; the layout gtsam's ``readG2o``
reads). ``FIX id`` lines (a pose held fixed by the optimiser) are read and kept. Any other tag is
an error naming the line: this reader reads 2-D graphs only. Blank lines and ``#`` lines are
skipped.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike, NDArray

from deformap.atomic import write_text
from deformap.errors import TrajectoryFileError
from deformap.io.poses import data_lines, format_number, parse_numbers, wrap_if_outside

VERTEX_FIELDS = ("id", "x", "y", "theta")
EDGE_FIELDS = ("i", "j", "dx", "dy", "dtheta", "I11", "I12", "I13", "I22", "I23", "I33")
TAGS = ("VERTEX_SE2", "EDGE_SE2", "FIX")
UPPER = np.triu_indices(3)
"""Row-major order of the six information entries of an edge."""


@dataclass(frozen=True, eq=False)
class G2oEdges:
    """Relative-pose measurements between vertices.

    Attributes:
        i, j: (M,) vertex ids; the measurement is pose ``j`` in the frame of pose ``i``.
        measurement: (M, 3) ``(dx, dy, dtheta)`` metres, radians.
        information: (M, 3, 3) symmetric information matrices (inverse covariance), (x, y, theta).
        lines: (M,) 1-based line of each edge in its file (0 for edges not read from a file).
    """

    i: NDArray[np.int64]
    j: NDArray[np.int64]
    measurement: NDArray[np.float64]
    information: NDArray[np.float64]
    lines: NDArray[np.int64]

    def __len__(self) -> int:
        return int(self.i.shape[0])

    @classmethod
    def from_arrays(cls, i: ArrayLike, j: ArrayLike, measurement: ArrayLike, information: ArrayLike) -> G2oEdges:
        """Edges built in memory (their ``lines`` are 0)."""
        ii = np.asarray(i, dtype=np.int64).reshape(-1)
        return cls(i=ii, j=np.asarray(j, dtype=np.int64).reshape(-1),
                   measurement=np.asarray(measurement, dtype=np.float64).reshape(-1, 3),
                   information=np.asarray(information, dtype=np.float64).reshape(-1, 3, 3),
                   lines=np.zeros(ii.shape[0], dtype=np.int64))

    @classmethod
    def concatenate(cls, parts: list[G2oEdges]) -> G2oEdges:
        """One edge set of several, in order."""
        return cls(*(np.concatenate([getattr(p, name) for p in parts])
                     for name in ("i", "j", "measurement", "information", "lines")))


@dataclass(frozen=True, eq=False)
class G2oGraph:
    """A 2-D pose graph read from a g2o file.

    Attributes:
        ids: (V,) vertex ids with a ``VERTEX_SE2`` line, in file order (empty for an edges-only file).
        poses: (V, 3) their poses ``(x, y, theta)``.
        vertex_lines: (V,) their line numbers.
        edges: every ``EDGE_SE2``, in file order.
        fixed: ids named by ``FIX`` lines.
        path: the file read.
    """

    ids: NDArray[np.int64]
    poses: NDArray[np.float64]
    vertex_lines: NDArray[np.int64]
    edges: G2oEdges
    fixed: tuple[int, ...]
    path: str


def _vertex_id(path: str, line: int, value: float, field: str) -> int:
    if value != int(value) or value < 0:
        raise TrajectoryFileError(path, line, field, f"not a non-negative integer id ({value!r})")
    return int(value)


def read_g2o(path: str | os.PathLike[str]) -> G2oGraph:
    """Read a 2-D g2o file.

    Raises:
        TrajectoryFileError: an unknown tag, a bad number (line and field named), a vertex id
            given twice, or an empty file.
    """
    p = str(path)
    ids, poses, vlines = [], [], []
    ei, ej, meas, info, elines = [], [], [], [], []
    fixed: list[int] = []
    seen: dict[int, int] = {}
    for number, text in data_lines(p):
        tokens = text.split()
        tag = tokens[0]
        if tag == "VERTEX_SE2":
            v = parse_numbers(p, number, tokens[1:], VERTEX_FIELDS)
            vid = _vertex_id(p, number, v[0], "id")
            if vid in seen:
                raise TrajectoryFileError(p, number, "id", f"vertex {vid} given twice (first on line {seen[vid]})")
            seen[vid] = number
            ids.append(vid)
            poses.append(v[1:])
            vlines.append(number)
        elif tag == "EDGE_SE2":
            e = parse_numbers(p, number, tokens[1:], EDGE_FIELDS)
            ei.append(_vertex_id(p, number, e[0], "i"))
            ej.append(_vertex_id(p, number, e[1], "j"))
            meas.append(e[2:5])
            m = np.zeros((3, 3))
            m[UPPER] = e[5:]
            info.append(m + m.T - np.diag(np.diag(m)))
            elines.append(number)
        elif tag == "FIX":
            fixed.extend(_vertex_id(p, number, parse_numbers(p, number, [t], ("id",))[0], "id") for t in tokens[1:])
        else:
            raise TrajectoryFileError(p, number, "tag", f"unknown tag {tag!r} (a 2-D g2o file has {', '.join(TAGS)})")
    measurement = np.array(meas, dtype=np.float64).reshape(-1, 3)
    if measurement.size:
        measurement[:, 2] = wrap_if_outside(measurement[:, 2])
    pose_array = np.array(poses, dtype=np.float64).reshape(-1, 3)
    if pose_array.size:
        pose_array[:, 2] = wrap_if_outside(pose_array[:, 2])
    edges = G2oEdges(i=np.array(ei, dtype=np.int64), j=np.array(ej, dtype=np.int64), measurement=measurement,
                     information=np.array(info, dtype=np.float64).reshape(-1, 3, 3),
                     lines=np.array(elines, dtype=np.int64))
    return G2oGraph(ids=np.array(ids, dtype=np.int64), poses=pose_array, vertex_lines=np.array(vlines, dtype=np.int64),
                    edges=edges, fixed=tuple(fixed), path=p)


def information_from_covariance(cov: ArrayLike) -> NDArray[np.float64]:
    """(M, 3, 3) information matrices of (M, 3, 3) covariances (symmetrised against rounding)."""
    inv = np.linalg.inv(np.asarray(cov, dtype=np.float64).reshape(-1, 3, 3))
    return 0.5 * (inv + np.swapaxes(inv, 1, 2))


def write_g2o(path: str | os.PathLike[str], poses: ArrayLike, edges: G2oEdges | None = None,
              ids: ArrayLike | None = None, fixed: tuple[int, ...] = ()) -> Path:
    """Write a 2-D pose graph, atomically: one ``VERTEX_SE2`` per pose, then one ``EDGE_SE2`` per
    edge (information as its upper triangle), then ``FIX`` lines. Returns the path.

    Args:
        poses: (V, 3) vertex poses (metres, radians).
        edges: the measurements (ids refer to ``ids``); None writes vertices only.
        ids: (V,) vertex ids; default ``0..V-1``.
        fixed: ids held fixed by a g2o optimiser (``FIX id``); gtsam's reader ignores them.
    """
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    vid = np.arange(poses.shape[0]) if ids is None else np.asarray(ids, dtype=np.int64).reshape(-1)
    if vid.shape[0] != poses.shape[0]:
        raise ValueError(f"ids: {vid.shape[0]} ids for {poses.shape[0]} poses")
    out = [f"VERTEX_SE2 {int(k)} " + " ".join(map(format_number, row)) + "\n"
           for k, row in zip(vid.tolist(), poses.tolist())]
    if edges is not None:
        upper = edges.information[:, UPPER[0], UPPER[1]]
        for a, b, m, u in zip(edges.i.tolist(), edges.j.tolist(), edges.measurement.tolist(), upper.tolist()):
            out.append(f"EDGE_SE2 {a} {b} " + " ".join(map(format_number, m + u)) + "\n")
    out.extend(f"FIX {int(k)}\n" for k in fixed)
    write_text(path, "".join(out))
    return Path(path)
