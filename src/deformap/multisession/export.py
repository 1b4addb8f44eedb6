"""Writing the merged map with the project's file formats (:mod:`deformap.io`).

- ``merged.npz`` (:func:`deformap.io.archive.write_npz`, byte-deterministic): ``names`` (S,)
  session names, ``offsets`` (S,) first row of each session, ``poses`` (N, 3) every session's
  poses in the common frame (x m, y m, θ rad), ``session`` (N,) the session index of each row,
  ``timestamps`` (N,) seconds (NaN where a map has none).
- ``trajectories/<name>.tum`` and ``trajectories/<name>.kitti`` (+ ``<name>.times.txt`` where
  the map has timestamps): each session's merged poses in the io package's default ground plane
  (the format table's writers, :data:`deformap.io.trajectory.TRAJECTORY_FORMATS`).
- ``merged.g2o`` (:mod:`deformap.io.g2o`): one vertex per pose (id = the session's offset + pose
  index, the joint graph's key), one edge per odometry step (information = inverse odometry
  covariance) and one per loop the joint solve kept (the loop noise's information). It holds no
  prior: fixing the first vertex of each component of the joint graph (``merge.json``'s
  ``joint.components``; vertex 0 alone when all sessions are linked) and solving gives back the
  merged map.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from deformap.config import Config
from deformap.io.archive import write_npz
from deformap.io.g2o import G2oEdges, information_from_covariance, write_g2o
from deformap.io.trajectory import TRAJECTORY_FORMATS
from deformap.maps import Map


def write_merged_npz(path: str | Path, maps: list[Map], poses: dict[str, NDArray[np.float64]]) -> Path:
    """The merged map as one npz (module docstring)."""
    sizes = np.array([len(m) for m in maps], dtype=np.int64)
    stamps = [m.timestamps if m.timestamps is not None else np.full(len(m), np.nan) for m in maps]
    return write_npz(path, {
        "names": np.array([m.name for m in maps], dtype=np.str_),
        "offsets": np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64),
        "poses": np.concatenate([poses[m.name] for m in maps]),
        "session": np.repeat(np.arange(len(maps), dtype=np.int64), sizes),
        "timestamps": np.concatenate(stamps).astype(np.float64),
    })


def write_trajectories(folder: str | Path, maps: list[Map], poses: dict[str, NDArray[np.float64]]) -> list[Path]:
    """TUM and KITTI files of every session's merged poses in ``folder``; returns the paths."""
    out = []
    for m in maps:
        base = Path(folder) / m.name
        # The format table's writers; the KITTI file takes ".kitti" so the two do not collide by name.
        out += TRAJECTORY_FORMATS["tum"].write(base.with_suffix(".tum"), poses[m.name], m, None)
        out += TRAJECTORY_FORMATS["kitti"].write(base.with_suffix(".kitti"), poses[m.name], m, None)
    return out


def write_merged_g2o(path: str | Path, maps: list[Map], poses: dict[str, NDArray[np.float64]],
                     offsets: dict[str, int], loops: NDArray[np.int64], config: Config) -> Path:
    """The joint graph's odometry and kept loops as a g2o file (module docstring).

    ``loops``: (L, 4) (query session index, query pose, reference session index, reference pose).
    """
    names = [m.name for m in maps]
    loops = np.asarray(loops, dtype=np.int64).reshape(-1, 4)
    starts = np.array([offsets[n] for n in names], dtype=np.int64)
    odo_i = np.concatenate([offsets[m.name] + np.arange(len(m) - 1) for m in maps])
    loop_cov = config.loops.covariance()
    edges = G2oEdges.from_arrays(
        i=np.concatenate([odo_i, starts[loops[:, 0]] + loops[:, 1]]),
        j=np.concatenate([odo_i + 1, starts[loops[:, 2]] + loops[:, 3]]),
        measurement=np.concatenate([*(m.odometry for m in maps), np.zeros((len(loops), 3))]),
        information=np.concatenate([*(information_from_covariance(m.odometry_cov) for m in maps),
                                    np.repeat(information_from_covariance(loop_cov), len(loops), axis=0)]),
    )
    return write_g2o(path, np.concatenate([poses[n] for n in names]), edges)
