"""The NCLT consumer GPS log ``gps.csv`` (University of Michigan North Campus Long-Term;
Carlevaris-Bianco, Ushani and Eustice, IJRR 2016): headerless rows ``utime, mode, num_sats, lat,
lng, alt, track, speed`` with latitude and longitude in radians (NCLT devkit ``read_gps.py``).

Reading only; cleaning and resampling the track is :mod:`deformap.experiment.gps`.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from deformap.errors import InputError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class GpsLog:
    """Raw fixes: ``utime`` (microseconds since the Unix epoch), latitude and longitude (radians)."""

    utime: NDArray[np.int64]
    latitude_rad: FloatArray
    longitude_rad: FloatArray
    mode: NDArray[np.int64]


def read_nclt_gps(path: str | os.PathLike[str]) -> GpsLog:
    """Read an NCLT ``gps.csv``: headerless rows ``utime, mode, num_sats, lat, lng, alt, track,
    speed`` with latitude and longitude in radians (NCLT devkit ``read_gps.py``)."""
    try:
        raw = np.genfromtxt(path, delimiter=",", dtype=np.float64)
    except OSError as exc:
        raise InputError(f"{path}: cannot read GPS log ({exc})") from None
    raw = np.atleast_2d(raw)
    if raw.size == 0 or raw.shape[1] < 5:
        raise InputError(f"{path}: expected at least 5 comma-separated columns (utime, mode, num_sats, lat, lng), got {raw.shape}")
    return GpsLog(
        utime=raw[:, 0].astype(np.int64),
        latitude_rad=raw[:, 3],
        longitude_rad=raw[:, 4],
        mode=np.nan_to_num(raw[:, 1], nan=-1).astype(np.int64),
    )


