"""The NCLT dataset's files (University of Michigan North Campus Long-Term; Carlevaris-Bianco,
Ushani and Eustice, IJRR 2016) read into planar tracks. Reading only: interpolating the ground
truth at image times is :func:`deformap.experiment.sessions.interpolate_poses`.

Files (headerless CSV, ``utime`` first: microseconds since the Unix epoch):
- ``groundtruth_<date>.csv``: ``utime, x, y, z, roll, pitch, yaw`` (metres, radians), the SLAM/RTK
  ground truth in a local frame with z down; the first rows may be NaN and are skipped.
- ``odometry_mu_100hz.csv``: ``utime, x, y, z, roll, pitch, yaw``: the integrated wheel odometry
  pose at 100 Hz, in the odometry frame.
- ``odometry_cov_100hz.csv``: ``utime`` then the 21 entries of the upper triangle (row-major) of
  the 6x6 covariance of (x, y, z, roll, pitch, yaw).
- images ``lb3/Cam5/<utime>.tiff`` (Cam5 is the front-facing camera of the Ladybug3).

Planar poses are ``(x, y, yaw)``: yaw turns x towards y, so they compose as SE(2) in the (x, y)
plane whatever the sign of z.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from deformap.errors import InputError

UPPER_TRIANGLE_6 = np.triu_indices(6)
"""Row-major order of the 21 covariance entries of ``odometry_cov_100hz.csv``."""
PLANAR = np.array([0, 1, 5])
"""Indices of x, y and yaw in NCLT's 6-vector (x, y, z, roll, pitch, yaw)."""


def _read_csv(path: str | os.PathLike[str], columns: int) -> NDArray[np.float64]:
    try:
        raw = np.genfromtxt(path, delimiter=",", dtype=np.float64)
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc})") from None
    raw = np.atleast_2d(raw)
    if raw.size == 0:
        raise InputError(f"{path}: no rows")
    if raw.shape[1] != columns:
        raise InputError(f"{path}: expected {columns} comma-separated columns, got {raw.shape[1]}")
    return raw


@dataclass(frozen=True)
class PlanarTrack:
    """Times (microseconds) and planar poses ``(x, y, yaw)`` (metres, radians)."""

    utime: NDArray[np.int64]
    poses: NDArray[np.float64]


def read_ground_truth(path: str | os.PathLike[str]) -> PlanarTrack:
    """Read ``groundtruth_<date>.csv``; rows with any NaN are skipped, rows sorted by time."""
    raw = _read_csv(path, 7)
    raw = raw[np.isfinite(raw).all(axis=1)]
    if raw.shape[0] == 0:
        raise InputError(f"{path}: no finite ground-truth row")
    raw = raw[np.argsort(raw[:, 0], kind="stable")]
    return PlanarTrack(utime=raw[:, 0].astype(np.int64), poses=raw[:, [1, 2, 6]].copy())


@dataclass(frozen=True)
class NcltOdometry:
    """Integrated odometry poses (x, y, yaw) and their planar (3, 3) covariances (m², rad²)."""

    utime: NDArray[np.int64]
    poses: NDArray[np.float64]
    covariance: NDArray[np.float64]


def read_odometry(mu_path: str | os.PathLike[str], cov_path: str | os.PathLike[str]) -> NcltOdometry:
    """Read ``odometry_mu_100hz.csv`` with ``odometry_cov_100hz.csv``; rows are matched by utime."""
    mu = _read_csv(mu_path, 7)
    cov = _read_csv(cov_path, 22)
    mu_t = mu[:, 0].astype(np.int64)
    cov_t = cov[:, 0].astype(np.int64)
    common, im, ic = np.intersect1d(mu_t, cov_t, return_indices=True)
    if common.shape[0] == 0:
        raise InputError(f"{mu_path} and {cov_path}: no utime in common")
    full = np.zeros((common.shape[0], 6, 6))
    full[:, UPPER_TRIANGLE_6[0], UPPER_TRIANGLE_6[1]] = cov[ic, 1:]
    full = full + np.swapaxes(full, 1, 2) - full * np.eye(6)  # mirror, diagonal once
    planar = full[:, PLANAR][:, :, PLANAR]
    return NcltOdometry(utime=common, poses=mu[im][:, [1, 2, 6]].copy(), covariance=planar)


def list_cam5_images(session_dir: str | os.PathLike[str]) -> tuple[NDArray[np.int64], list[str]]:
    """utimes (sorted) and paths relative to ``session_dir`` of ``lb3/Cam5/<utime>.tiff``."""
    folder = Path(session_dir) / "lb3" / "Cam5"
    if not folder.is_dir():
        raise InputError(f"{folder}: no Cam5 image folder")
    entries = []
    for p in folder.iterdir():
        if p.suffix.lower() == ".tiff" and p.stem.isdigit():
            entries.append((int(p.stem), f"lb3/Cam5/{p.name}"))
    if not entries:
        raise InputError(f"{folder}: no <utime>.tiff images")
    entries.sort()
    return np.array([e[0] for e in entries], dtype=np.int64), [e[1] for e in entries]
