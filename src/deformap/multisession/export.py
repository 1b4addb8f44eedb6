"""Writing the merged map: one npz, per-session trajectories, one g2o pose graph.

Kept behind three small functions so the project's file-format package can take over the
formats without the merge changing: :func:`write_merged_npz`, :func:`write_trajectories`,
:func:`write_g2o`. Every file is written atomically.

- ``merged.npz``: ``names`` (S,) session names, ``offsets`` (S,) first row of each session,
  ``poses`` (N, 3) every session's poses in the common frame (x m, y m, θ rad), ``session`` (N,)
  the session index of each row, ``timestamps`` (N,) seconds (NaN where a map has none).
- ``trajectories/<name>.tum``: TUM RGB-D lines ``t x y z qx qy qz qw``, the pose in the ground
  plane (z = 0, rotation about z by θ); the map's timestamps, or the pose index where it has none.
- ``merged.g2o``: ``VERTEX_SE2 id x y θ`` for every pose (id = offset + index, the joint graph's
  key), ``EDGE_SE2 i j dx dy dθ I11 I12 I13 I22 I23 I33`` for every odometry step (information =
  the inverse odometry covariance) and every loop the joint solve kept (the loop noise's
  information). It holds no prior: fixing the first vertex of each component of the joint graph
  (``merge.json``'s ``joint.components``; vertex 0 when all sessions are linked) at its value
  and solving gives back the merged map.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from deformap.atomic import atomic_open, write_text
from deformap.config import Config
from deformap.maps import Map


def write_merged_npz(path: str | Path, maps: list[Map], poses: dict[str, NDArray[np.float64]]) -> None:
    """The merged map as one npz (module docstring)."""
    names = [m.name for m in maps]
    sizes = np.array([len(m) for m in maps], dtype=np.int64)
    stamps = [m.timestamps if m.timestamps is not None else np.full(len(m), np.nan) for m in maps]
    arrays = {
        "names": np.array(names, dtype=np.str_),
        "offsets": np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64),
        "poses": np.concatenate([poses[n] for n in names]),
        "session": np.repeat(np.arange(len(maps), dtype=np.int64), sizes),
        "timestamps": np.concatenate(stamps).astype(np.float64),
    }
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    with atomic_open(path, "wb") as handle:
        handle.write(buffer.getvalue())


def tum_lines(poses: NDArray[np.float64], timestamps: NDArray[np.float64] | None) -> str:
    """TUM trajectory text of (N, 3) ground-plane poses (module docstring)."""
    t = np.arange(len(poses), dtype=np.float64) if timestamps is None else np.asarray(timestamps, dtype=np.float64)
    half = poses[:, 2] / 2.0
    rows = np.column_stack([t, poses[:, 0], poses[:, 1], np.zeros(len(poses)), np.zeros(len(poses)),
                            np.zeros(len(poses)), np.sin(half), np.cos(half)])
    out = io.StringIO()
    np.savetxt(out, rows, fmt="%.6f %.6f %.6f %.6f %.9f %.9f %.9f %.9f")
    return out.getvalue()


def write_trajectories(folder: str | Path, maps: list[Map], poses: dict[str, NDArray[np.float64]]) -> list[Path]:
    """``folder/<name>.tum`` for every session; returns the paths written."""
    out = []
    for m in maps:
        path = Path(folder) / f"{m.name}.tum"
        write_text(path, tum_lines(poses[m.name], m.timestamps))
        out.append(path)
    return out


def _information_row(cov: NDArray[np.float64]) -> str:
    info = np.linalg.inv(cov)
    return " ".join(f"{v:.9g}" for v in (info[0, 0], info[0, 1], info[0, 2], info[1, 1], info[1, 2], info[2, 2]))


def write_g2o(path: str | Path, maps: list[Map], poses: dict[str, NDArray[np.float64]], offsets: dict[str, int],
              loops: NDArray[np.int64], config: Config) -> None:
    """The joint graph's odometry and kept loops as a g2o file (module docstring).

    ``loops``: (L, 4) (query session index, query pose, reference session index, reference pose).
    """
    lines: list[str] = []
    for m in maps:
        off = offsets[m.name]
        for i, (x, y, th) in enumerate(poses[m.name].tolist()):
            lines.append(f"VERTEX_SE2 {off + i} {x:.9f} {y:.9f} {th:.9f}")
    for m in maps:
        off = offsets[m.name]
        for i, ((dx, dy, dth), cov) in enumerate(zip(m.odometry.tolist(), m.odometry_cov)):
            lines.append(f"EDGE_SE2 {off + i} {off + i + 1} {dx:.9f} {dy:.9f} {dth:.9f} {_information_row(cov)}")
    loop_cov = np.diag([config.loop_sigma_xy_m**2, config.loop_sigma_xy_m**2, config.loop_sigma_theta_rad**2])
    info = _information_row(loop_cov)
    names = [m.name for m in maps]
    for sa, qa, sb, rb in np.asarray(loops, dtype=np.int64).reshape(-1, 4).tolist():
        lines.append(f"EDGE_SE2 {offsets[names[sa]] + qa} {offsets[names[sb]] + rb} 0 0 0 {info}")
    write_text(path, "\n".join(lines) + "\n")
