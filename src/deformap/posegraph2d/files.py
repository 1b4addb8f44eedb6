"""Reading a g2o file as a :class:`~deformap.posegraph2d.graph.PoseGraph2D`, and writing what
``deformap solve`` outputs (JSON, g2o, TUM), atomically. The g2o text itself is read by
:mod:`deformap.io.g2o`; this module checks what ``solve`` needs of it and names the file, line,
field and value of anything it cannot use.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from deformap.geometry import se2
from deformap.errors import ConfigError, TrajectoryFileError
from deformap.io.g2o import G2oEdges, read_g2o, write_g2o
from deformap.io.tum import write_tum
from deformap.posegraph2d.graph import Edges, PoseGraph2D
from deformap.posegraph2d.params import SolveParams

INFO_FIELDS = ("I11", "I12", "I13", "I22", "I23", "I33")


def _check_information(path: str, edges: G2oEdges) -> None:
    """Every information matrix finite and positive definite (else the line is named)."""
    info = edges.information
    bad = ~np.isfinite(info).all(axis=(1, 2))
    eig = np.full((len(edges), 3), -1.0)
    eig[~bad] = np.linalg.eigvalsh(info[~bad])
    bad |= eig.min(axis=1) <= 0.0
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        upper = info[k][np.triu_indices(3)]
        raise TrajectoryFileError(path, int(edges.lines[k]), "I11..I33",
                                  "information matrix is not positive definite "
                                  f"({' '.join(f'{v:g}' for v in upper)})")


def read_pose_graph(path: str | os.PathLike[str]) -> PoseGraph2D:
    """Read a 2-D g2o file for ``solve`` (module docstring of :mod:`deformap.posegraph2d.graph`).

    Raises:
        TrajectoryFileError: as :func:`deformap.io.g2o.read_g2o`, and for: no edges, an edge to
            itself or to an id without a ``VERTEX_SE2`` (when the file has vertices), ids that are
            not consecutive, a consecutive pair of ids without an odometry edge, an information
            matrix that is not positive definite.
    """
    g = read_g2o(path)
    p = g.path
    e = g.edges
    if len(e) == 0:
        raise TrajectoryFileError(p, 0, "EDGE_SE2", "no edges: a pose graph needs odometry edges")
    self_edge = np.flatnonzero(e.i == e.j)
    if self_edge.size:
        k = int(self_edge[0])
        raise TrajectoryFileError(p, int(e.lines[k]), "j", f"edge from vertex {int(e.i[k])} to itself")
    _check_information(p, e)
    if g.ids.size:
        known = np.isin(np.concatenate([e.i, e.j]), g.ids)
        if not known.all():
            k = int(np.flatnonzero(~known)[0]) % len(e)
            field, value = ("i", e.i[k]) if not np.isin(e.i[k], g.ids) else ("j", e.j[k])
            raise TrajectoryFileError(p, int(e.lines[k]), field, f"vertex {int(value)} has no VERTEX_SE2 line")
        ids = np.sort(g.ids)
    else:
        ids = np.unique(np.concatenate([e.i, e.j]))
    gaps = np.flatnonzero(np.diff(ids) != 1)
    if gaps.size:
        k = int(gaps[0])
        raise TrajectoryFileError(p, 0, "id", f"vertex ids are not consecutive: {int(ids[k])} is followed by "
                                  f"{int(ids[k + 1])}")
    first = int(ids[0])
    i, j = e.i - first, e.j - first
    edges = Edges(i, j, e.measurement, e.information, e.lines)
    odometry = np.abs(i - j) == 1
    steps = np.zeros(ids.size - 1, dtype=bool)
    steps[np.minimum(i, j)[odometry]] = True
    if not steps.all():
        k = int(np.flatnonzero(~steps)[0])
        raise TrajectoryFileError(p, 0, "EDGE_SE2", f"no odometry edge between vertices {int(ids[k])} and "
                                  f"{int(ids[k + 1])} (every consecutive pair of ids needs one)")
    graph = PoseGraph2D(ids=ids, initial=np.zeros((ids.size, 3)), odometry=edges.take(odometry),
                        loops=edges.take(~odometry), path=p)
    if g.ids.size:
        initial = g.poses[np.argsort(g.ids)]
    else:
        initial = se2.integrate(graph.chain_steps()[0])
    fixed = tuple(int(f) - first for f in g.fixed if first <= f <= int(ids[-1]))
    return PoseGraph2D(ids=ids, initial=initial, odometry=graph.odometry, loops=graph.loops, fixed=fixed, path=p)


def write_solved_g2o(path: str | os.PathLike[str], graph: PoseGraph2D, poses: np.ndarray,
                     inlier: np.ndarray) -> None:
    """The solved graph as g2o: every vertex at its solved pose, the odometry, and the loops
    judged inliers (in input order), with the file's ids."""
    first = int(graph.ids[0])
    kept = graph.loops.take(np.asarray(inlier, dtype=bool))
    both = Edges.concatenate([graph.odometry, kept])
    edges = G2oEdges.from_arrays(both.i + first, both.j + first, both.measurement, both.information)
    write_g2o(path, poses, edges, ids=graph.ids, fixed=tuple(first + f for f in graph.fixed))


def write_solved_tum(path: str | os.PathLike[str], graph: PoseGraph2D, poses: np.ndarray) -> None:
    """The solved poses as a TUM trajectory (timestamp = vertex id, plane xy at height 0)."""
    write_tum(path, poses, timestamps=graph.ids.astype(np.float64))


def read_solve_params(path: str | os.PathLike[str] | None) -> SolveParams:
    """The parameters of ``--config FILE``: a JSON object whose ``solve`` key holds
    :class:`SolveParams` fields (a ``deformap solve`` output's ``config`` record works too);
    None gives the defaults. Keys for other commands are ignored: one config file serves all."""
    if path is None:
        return SolveParams()
    try:
        values = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such config file") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid JSON ({exc})") from None
    except (OSError, RecursionError) as exc:
        raise ConfigError(f"{path}: cannot be read as a config ({type(exc).__name__}: {exc})") from None
    if not isinstance(values, dict):
        raise ConfigError(f"{path}: expected a JSON object of parameters")
    if isinstance(values.get("config"), dict):  # a result file's record
        values = values["config"]
    try:
        return SolveParams.from_dict(values.get("solve", {}))
    except (TypeError, ConfigError) as exc:
        raise ConfigError(f"{path}: {exc}") from None
