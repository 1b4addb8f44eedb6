"""Consumer GPS logs as ground-truth-like trajectories: projecting latitude/longitude to a local
metric frame, robust cleaning, and resampling along the path (the log itself is read by
:func:`deformap.io.nclt_gps.read_nclt_gps`).

The local frame is east-north (x east, y north, metres) about a reference latitude/longitude, by
the local tangent-plane (equirectangular) approximation with the WGS84 radii of curvature at the
reference latitude; over a campus (about 1 km) its error is far below the GPS noise.

Cleaning (:func:`clean_track`), in this order, each step for a stated reason:
1. drop rows with a non-finite latitude or longitude, sort by time, drop repeated times;
2. drop *stale* fixes: a row whose position equals the previous row's (the receiver repeats the
   last fix between updates, which would fake a stop);
3. drop *jumps*: a fix farther than ``outlier_m`` from the running median position over
   ``median_window_s`` seconds around it (a median ignores isolated spikes of any size);
4. drop fixes that imply a speed above ``max_speed_mps`` from the previous kept fix, allowing
   ``speed_slack_m`` of position noise (fixes come every ~0.1 s, so metre-level noise alone would
   otherwise read as a high speed);
5. split the track where consecutive kept fixes are more than ``max_gap_s`` apart (no interpolation
   across an outage).
Each piece is then smoothed by a centred moving average over ``smooth_window_s`` seconds and
resampled at ``spacing_m`` of travel (:func:`resample_track`), the heading taken from the direction
of motion over ``heading_baseline_m`` metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import median_filter

from deformap.geometry import se2
from deformap.errors import InputError
from deformap.io.nclt_gps import GpsLog

WGS84_A = 6378137.0
WGS84_E2 = 6.69437999014e-3

FloatArray = NDArray[np.float64]


def to_local_metric(
    latitude_rad: FloatArray, longitude_rad: FloatArray, origin: tuple[float, float]
) -> FloatArray:
    """(N, 2) east-north metres of lat/lon (radians) about ``origin = (lat0, lon0)`` (radians)."""
    lat0, lon0 = origin
    s = np.sin(lat0)
    w = np.sqrt(1.0 - WGS84_E2 * s * s)
    prime_vertical = WGS84_A / w
    meridian = WGS84_A * (1.0 - WGS84_E2) / w**3
    east = prime_vertical * np.cos(lat0) * (np.asarray(longitude_rad) - lon0)
    north = meridian * (np.asarray(latitude_rad) - lat0)
    return np.column_stack([east, north])


@dataclass(frozen=True)
class GpsCleaning:
    """Parameters of :func:`clean_track` and :func:`resample_track` (seconds, metres, m/s)."""

    median_window_s: float = 10.0
    outlier_m: float = 8.0
    max_speed_mps: float = 3.0
    speed_slack_m: float = 2.0
    max_gap_s: float = 10.0
    smooth_window_s: float = 3.0
    spacing_m: float = 1.0
    heading_baseline_m: float = 2.0
    min_piece_m: float = 20.0


@dataclass(frozen=True)
class CleanTrack:
    """A cleaned track: kept times (s), east-north positions (m), and the piece id of each fix."""

    time_s: FloatArray
    xy: FloatArray
    piece: NDArray[np.int64]
    dropped: dict[str, int]


def _running_median(t: FloatArray, v: FloatArray, window_s: float) -> FloatArray:
    # median over a fixed number of samples matching the median sampling interval
    dt = float(np.median(np.diff(t))) if t.shape[0] > 1 else 1.0
    size = max(1, int(round(window_s / max(dt, 1e-3))) | 1)
    return median_filter(v, size=size, mode="nearest")


def clean_track(log: GpsLog, origin: tuple[float, float] | None, params: GpsCleaning) -> CleanTrack:
    """Clean a raw GPS log (see the module docstring for the steps and why).

    ``origin`` is the (lat, lon) of the local frame; None takes the median fix.
    """
    dropped: dict[str, int] = {}
    finite = np.isfinite(log.latitude_rad) & np.isfinite(log.longitude_rad)
    dropped["non_finite"] = int((~finite).sum())
    order = np.argsort(log.utime[finite], kind="stable")
    t_us = log.utime[finite][order]
    lat = log.latitude_rad[finite][order]
    lon = log.longitude_rad[finite][order]
    uniq = np.concatenate([[True], np.diff(t_us) > 0])
    dropped["repeated_time"] = int((~uniq).sum())
    t_us, lat, lon = t_us[uniq], lat[uniq], lon[uniq]
    if t_us.shape[0] < 2:
        raise InputError(f"GPS log: {t_us.shape[0]} usable fixes, need at least 2")
    if origin is None:
        origin = (float(np.median(lat)), float(np.median(lon)))
    xy = to_local_metric(lat, lon, origin)
    t = (t_us - t_us[0]) * 1e-6

    fresh = np.concatenate([[True], np.any(np.diff(xy, axis=0) != 0, axis=1)])
    dropped["stale"] = int((~fresh).sum())
    t, xy = t[fresh], xy[fresh]

    med = np.column_stack([_running_median(t, xy[:, 0], params.median_window_s),
                           _running_median(t, xy[:, 1], params.median_window_s)])
    near = np.linalg.norm(xy - med, axis=1) <= params.outlier_m
    dropped["jump"] = int((~near).sum())
    t, xy = t[near], xy[near]

    # speed gate against the last kept fix: sequential by nature, but a single pass over fixes
    keep = np.ones(t.shape[0], dtype=bool)
    last = 0
    for k in range(1, t.shape[0]):
        dt = t[k] - t[last]
        if dt > params.max_gap_s or np.hypot(*(xy[k] - xy[last])) <= params.max_speed_mps * dt + params.speed_slack_m:
            last = k
        else:
            keep[k] = False
    dropped["speed"] = int((~keep).sum())
    t, xy = t[keep], xy[keep]

    piece = np.concatenate([[0], np.cumsum(np.diff(t) > params.max_gap_s)]).astype(np.int64)
    return CleanTrack(time_s=t + t_us[0] * 1e-6, xy=xy, piece=piece, dropped=dropped)


def resample_track(track: CleanTrack, params: GpsCleaning) -> tuple[FloatArray, FloatArray, NDArray[np.int64]]:
    """Smooth each piece and resample it every ``spacing_m`` metres of travel.

    Returns:
        ``(time_s (N,), poses (N, 3), piece (N,))``: interpolated times, poses (x east, y north,
        heading from the direction of motion, radians) and the piece id of each pose. Pieces shorter
        than ``min_piece_m`` are dropped.
    """
    times, poses, pieces = [], [], []
    for pid in np.unique(track.piece):
        sel = track.piece == pid
        t, xy = track.time_s[sel], track.xy[sel]
        if t.shape[0] < 3:
            continue
        dt = float(np.median(np.diff(t)))
        w = max(1, int(round(params.smooth_window_s / max(dt, 1e-3))))
        kernel = np.ones(w) / w
        pad = w // 2
        smooth = np.column_stack([
            np.convolve(np.pad(xy[:, i], (pad, w - 1 - pad), mode="edge"), kernel, mode="valid") for i in range(2)
        ])
        travel = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(smooth, axis=0), axis=1))])
        if travel[-1] < params.min_piece_m:
            continue
        # strictly increasing travel for interpolation
        inc = np.concatenate([[True], np.diff(travel) > 1e-9])
        travel, smooth, t = travel[inc], smooth[inc], t[inc]
        marks = np.arange(0.0, travel[-1], params.spacing_m)
        x = np.interp(marks, travel, smooth[:, 0])
        y = np.interp(marks, travel, smooth[:, 1])
        ts = np.interp(marks, travel, t)
        ahead = np.clip(np.searchsorted(marks, marks + params.heading_baseline_m / 2), 0, marks.shape[0] - 1)
        behind = np.clip(np.searchsorted(marks, marks - params.heading_baseline_m / 2), 0, marks.shape[0] - 1)
        heading = np.arctan2(y[ahead] - y[behind], x[ahead] - x[behind])
        times.append(ts)
        poses.append(np.column_stack([x, y, se2.wrap_angle(heading)]))
        pieces.append(np.full(marks.shape[0], pid, dtype=np.int64))
    if not poses:
        raise InputError("GPS log: no piece of the cleaned track is long enough to resample")
    return np.concatenate(times), np.concatenate(poses), np.concatenate(pieces)
