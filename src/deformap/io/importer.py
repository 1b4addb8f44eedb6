"""Building a deformap map from a user's own trajectory file (``deformap import``).

What a map needs and where it comes from:

- **poses**: the trajectory file's poses (TUM, KITTI, CSV; g2o vertices), projected to the ground
  plane as :mod:`deformap.io.poses` documents. They stay in the file's own frame.
- **odometry**: for TUM, KITTI and CSV, the relative motion between consecutive kept poses
  (``se2.between``), with the covariance of the config's odometry noise model for that motion
  (:meth:`deformap.config.Config.odometry_noise`). For g2o, the file's own sequential edges
  ``k -> k+1`` with the inverse of their information matrices, so the map's odometry *is* the
  file's odometry. Non-sequential g2o edges are loop closures: a deformap map is loop-less by
  definition, so they are not part of the map; their number is reported and recorded in
  ``metadata["import"]["loop_edges_dropped"]``.
- **down-sampling** (optional): about one pose per ``pose_spacing_m`` metres of travel along the
  file's poses (the first pose whose travel reaches k times the spacing, as the benchmark does).
  Odometry between kept poses is recomputed from the poses (TUM/KITTI/CSV) or, for g2o, the
  composition of the file's edges with their covariance propagated to first order in the tangent
  space (the convention of g2o's and gtsam's information matrices).
- **images**: matched to poses by time (each image's time is the number its file stem spells,
  times a scale; each pose takes its nearest image, poses with none within the tolerance are left
  out, an image serves at most its nearest pose) or by order (image i is pose i; the counts must
  be equal). By default images go by order when there are as many as poses, else by time.
  Matching happens before down-sampling.
- **descriptors**: from a descriptor file (``deformap features`` output; looked up by image file
  name) or computed by the caller from the matched images (the ``features`` pipeline and cache).
- **ground truth** (optional): another trajectory file, matched to the poses by time when both
  have times (within the tolerance), else by order (equal counts).

Nothing here writes files; :func:`import_map` returns the map and a JSON-ready report.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from deformap.geometry import se2
from deformap.config import Config
from deformap.errors import InputError, TrajectoryFileError
from deformap.io.descriptors import DescriptorSet
from deformap.io.g2o import read_g2o
from deformap.io.poses import Plane, Trajectory
from deformap.io.trajectory import g2o_trajectory, guess_format, read_trajectory, sequential_odometry
from deformap.maps import Map
from deformap.odometry import covariances

IntArray = NDArray[np.int64]
FloatArray = NDArray[np.float64]
DEFAULT_TIME_TOLERANCE_S = 0.02
"""Largest time difference (s) between a pose and its image, or a pose and its ground truth."""


@dataclass(frozen=True, eq=False)
class PoseInput:
    """A trajectory file read with the odometry the map will carry.

    ``odometry_information`` is None unless the file brought its own (g2o); ``loop_edges`` counts
    the g2o edges that are not the sequential odometry.
    """

    trajectory: Trajectory
    format: str
    odometry: FloatArray | None
    odometry_information: FloatArray | None
    odometry_lines: IntArray | None
    loop_edges: int = 0


def read_pose_input(path: str | Path, format: str | None = None, plane: Plane | None = None,
                    times_path: str | Path | None = None) -> PoseInput:
    """Read the trajectory file of an import (format guessed when None)."""
    fmt = format or guess_format(path)
    if fmt != "g2o":
        return PoseInput(read_trajectory(path, fmt, plane, times_path), fmt, None, None, None)
    graph = read_g2o(path)
    trajectory = g2o_trajectory(graph)
    first = int(graph.ids.min()) if graph.ids.size else int(min(graph.edges.i.min(), graph.edges.j.min()))
    odo, info, lines = sequential_odometry(graph, first, len(trajectory))
    for value, name in ((graph.edges.i, "i"), (graph.edges.j, "j")):
        outside = np.flatnonzero((value < first) | (value >= first + len(trajectory)))
        if outside.size:
            k = int(outside[0])
            raise TrajectoryFileError(str(path), int(graph.edges.lines[k]), name,
                                      f"vertex {int(value[k])} is not a vertex of the file")
    return PoseInput(trajectory, fmt, odo, info, lines, loop_edges=len(graph.edges) - odo.shape[0])


def covariances_from_information(info: FloatArray, lines: IntArray, path: str) -> FloatArray:
    """(M, 3, 3) covariances of g2o information matrices; one not positive definite is an error
    naming its line and the field ``information``."""
    eig = np.linalg.eigvalsh(info)
    bad = np.flatnonzero(eig.min(axis=1) <= 0)
    if bad.size:
        k = int(bad[0])
        raise TrajectoryFileError(path, int(lines[k]), "information",
                                  f"not positive definite (eigenvalues {', '.join(f'{v:.3g}' for v in eig[k])})")
    cov = np.linalg.inv(info)
    return 0.5 * (cov + np.swapaxes(cov, 1, 2))


def downsample_indices(poses: FloatArray, spacing_m: float) -> IntArray:
    """Indices keeping about one pose per ``spacing_m`` metres travelled: pose k of the result is the
    first whose travel distance reaches ``k * spacing_m`` (the first pose is always kept)."""
    travel = se2.travel_distance(poses)
    marks = np.arange(0.0, travel[-1] + 1e-9, spacing_m)
    idx = np.searchsorted(travel, marks - 1e-9, side="left")
    return np.unique(idx[idx < poses.shape[0]]).astype(np.int64)


def _adjoint_of_inverse(pose: FloatArray) -> FloatArray:
    """gtsam's ``Pose2.inverse().AdjointMap()`` (tangent order x, y, theta)."""
    x, y, th = se2.inverse(pose)
    c, s = math.cos(th), math.sin(th)
    return np.array([[c, -s, y], [s, c, -x], [0.0, 0.0, 1.0]])


def compound_odometry(odometry: FloatArray, cov: FloatArray, keep: IntArray) -> tuple[FloatArray, FloatArray]:
    """Odometry (and covariance) between the kept poses of a chain, by composing the steps between.

    The covariance follows the tangent-space convention of gtsam and g2o: for ``c = a ⊕ b``,
    ``Σc = Ad(b⁻¹) Σa Ad(b⁻¹)ᵀ + Σb``. Consecutive kept poses keep their step unchanged.
    """
    out_odo = np.empty((keep.shape[0] - 1, 3))
    out_cov = np.empty((keep.shape[0] - 1, 3, 3))
    for k, (lo, hi) in enumerate(zip(keep[:-1].tolist(), keep[1:].tolist())):
        acc, sigma = odometry[lo].copy(), cov[lo].copy()
        for step in range(lo + 1, hi):  # one pass over the steps: import time, not a hot path
            ad = _adjoint_of_inverse(odometry[step])
            sigma = ad @ sigma @ ad.T + cov[step]
            acc = se2.compose(acc, odometry[step])
        out_odo[k], out_cov[k] = acc, 0.5 * (sigma + sigma.T)
    return out_odo, out_cov


# -- images -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class ImageList:
    """The images offered for the poses, in their listing order.

    ``paths`` are where to read them (None when they come from a descriptor file only); ``origin``
    names where the list came from (for messages).
    """

    names: tuple[str, ...]
    paths: tuple[Path, ...] | None
    origin: str


def image_times(names: Sequence[str], scale: float) -> FloatArray | None:
    """Times (s) of images whose file stems are numbers (``1305031102.175304.png``), else None."""
    out = []
    for n in names:
        try:
            out.append(float(Path(n).stem) * scale)
        except ValueError:
            return None
    times = np.array(out, dtype=np.float64)
    return times if np.isfinite(times).all() else None


@dataclass(frozen=True)
class ImageMatch:
    """Which pose took which image: ``poses`` (K,) pose indices, ``images`` (K,) image indices, and
    the report (method, counts, time differences)."""

    poses: IntArray
    images: IntArray
    report: dict[str, Any]


def match_images_by_order(trajectory: Trajectory, images: ImageList) -> ImageMatch:
    """Image i is pose i; unequal counts are an error naming the first pose line without an image
    (or the first extra image)."""
    n, k = len(trajectory), len(images.names)
    if k < n:
        raise TrajectoryFileError(trajectory.path, int(trajectory.lines[k]), "image",
                                  f"no image for this pose: {images.origin} has {k} images for {n} poses "
                                  "(matching by order needs one image per pose)")
    if k > n:
        raise InputError(f"{images.origin}: field 'images': {k} images for the {n} poses of {trajectory.path}; "
                         f"image {n + 1} ({images.names[n]!r}) has no pose "
                         "(matching by order needs one image per pose)")
    idx = np.arange(n, dtype=np.int64)
    return ImageMatch(idx, idx, {"method": "order", "images": k, "matched": n})


def nearest(source: FloatArray, targets: FloatArray) -> tuple[IntArray, FloatArray]:
    """Index into sorted ``source`` nearest to each of ``targets``, and the absolute difference."""
    pos = np.clip(np.searchsorted(source, targets), 1, max(source.shape[0] - 1, 1))
    if source.shape[0] == 1:
        idx = np.zeros(targets.shape[0], dtype=np.int64)
    else:
        before, after = source[pos - 1], source[pos]
        idx = np.where(np.abs(targets - before) <= np.abs(after - targets), pos - 1, pos).astype(np.int64)
    return idx, np.abs(source[idx] - targets)


def match_images_by_time(trajectory: Trajectory, images: ImageList, times: FloatArray,
                         tolerance_s: float) -> ImageMatch:
    """Each pose takes its nearest image within ``tolerance_s``; an image serves at most its nearest pose."""
    if trajectory.timestamps is None:
        raise InputError(f"{trajectory.path}: field 'timestamp': the poses have no times, so images cannot be "
                         "matched by time (use --match-images order)")
    order = np.argsort(times, kind="stable")
    idx, dt = nearest(times[order], trajectory.timestamps)
    ok = np.flatnonzero(dt <= tolerance_s)
    # among poses sharing an image keep the nearest: sort by (image, dt), first of each image
    ranked = ok[np.lexsort((dt[ok], idx[ok]))]
    _, first = np.unique(idx[ranked], return_index=True)
    chosen = np.sort(ranked[first])
    if chosen.size == 0:
        raise InputError(f"{images.origin}: field 'images': no image is within {tolerance_s} s of a pose of "
                         f"{trajectory.path} (nearest: {float(dt.min()):.6g} s; check --image-time-scale or "
                         "--tolerance, or use --match-images order)")
    used = dt[chosen]
    report = {
        "method": "time", "images": len(images.names), "matched": int(chosen.size),
        "poses_without_image": int(len(trajectory) - chosen.size), "tolerance_s": tolerance_s,
        "max_dt_s": float(used.max()), "median_dt_s": float(np.median(used)),
    }
    return ImageMatch(chosen.astype(np.int64), order[idx[chosen]].astype(np.int64), report)


def match_ground_truth(trajectory: Trajectory, truth: Trajectory, tolerance_s: float) -> FloatArray:
    """(N, 3) ground-truth poses for each pose of ``trajectory`` (by time when both have times)."""
    if trajectory.timestamps is not None and truth.timestamps is not None:
        idx, dt = nearest(truth.timestamps, trajectory.timestamps)
        far = np.flatnonzero(dt > tolerance_s)
        if far.size:
            k = int(far[0])
            raise TrajectoryFileError(trajectory.path, int(trajectory.lines[k]), "timestamp",
                                      f"no ground-truth pose of {truth.path} within {tolerance_s} s of "
                                      f"{float(trajectory.timestamps[k])!r} (nearest {float(dt[k]):.6g} s away)")
        return truth.poses[idx]
    if len(truth) != len(trajectory):
        raise InputError(f"{truth.path}: field 'poses': {len(truth)} ground-truth poses for the {len(trajectory)} "
                         f"poses of {trajectory.path} (without times on both, they are matched by order)")
    return truth.poses


# -- the whole import ---------------------------------------------------------------------------


@dataclass(frozen=True)
class ImportRequest:
    """What to import (paths and choices of ``deformap import``)."""

    poses: Path
    format: str | None = None
    plane: Plane | None = None  # None: each file in its own format's plane (TUM xy, KITTI xz)
    times: Path | None = None
    name: str | None = None
    images: ImageList | None = None
    descriptors: DescriptorSet | None = None
    descriptors_path: Path | None = None
    ground_truth: Path | None = None
    ground_truth_format: str | None = None
    match_images: str = "auto"
    image_time_scale: float = 1.0
    tolerance_s: float = DEFAULT_TIME_TOLERANCE_S
    downsample: bool = False
    extra_metadata: dict[str, Any] = field(default_factory=dict)


Describe = Callable[[Sequence[int]], DescriptorSet]
"""Computes descriptors for the images at the given indices of the request's image list."""


def import_map(request: ImportRequest, config: Config, describe: Describe | None = None) -> tuple[Map, dict[str, Any]]:
    """Build the map of ``request`` (see the module docstring); returns ``(map, report)``.

    Args:
        describe: computes descriptors of images (by index into ``request.images``); needed when
            the request has images and no descriptor file.

    Raises:
        InputError: any bad input, naming the file, the line where there is one, and the field.
    """
    source = read_pose_input(request.poses, request.format, request.plane, request.times)
    trajectory = source.trajectory
    if len(trajectory) < 2:
        raise TrajectoryFileError(trajectory.path, int(trajectory.lines[0]), "<file>",
                                  f"{len(trajectory)} pose; a map needs at least 2")
    images = request.images
    if images is None and request.descriptors is not None:
        images = ImageList(request.descriptors.image_names, None, str(request.descriptors_path))
    if images is None:
        raise InputError("import: give --images (computed descriptors) or --descriptors FILE: a map needs one "
                         "image descriptor per pose")
    times = image_times(images.names, request.image_time_scale)
    method = request.match_images
    if method == "auto":  # equal counts: by order (KITTI's 000000.png names are frame numbers, not times)
        timed = times is not None and trajectory.timestamps is not None
        method = "time" if timed and len(images.names) != len(trajectory) else "order"
    if method == "time":
        if times is None:
            raise InputError(f"{images.origin}: field 'images': image file names are not numbers, so they carry no "
                             "time (use --match-images order)")
        matched = match_images_by_time(trajectory, images, times, request.tolerance_s)
    else:
        matched = match_images_by_order(trajectory, images)
    keep = matched.poses
    picks = matched.images
    if request.downsample:
        sub = downsample_indices(trajectory.poses[keep], config.pose_spacing_m)
        keep, picks = keep[sub], picks[sub]
    if keep.shape[0] < 2:
        raise InputError(f"{trajectory.path}: {keep.shape[0]} pose left after matching images and down-sampling; "
                         "a map needs at least 2")
    poses = trajectory.poses[keep]
    if source.odometry is not None:
        assert source.odometry_information is not None and source.odometry_lines is not None
        step_cov = covariances_from_information(source.odometry_information, source.odometry_lines, trajectory.path)
        odometry, odometry_cov = compound_odometry(source.odometry, step_cov, keep)
        covariance_source = "g2o information matrices" + (" (compounded)" if np.any(np.diff(keep) > 1) else "")
    else:
        odometry = se2.relative_motions(poses)
        odometry_cov = covariances(config.odometry.sigmas(odometry))
        covariance_source = "config noise model"

    descriptors, descriptor_record = _descriptors(request, images, picks, describe)
    ground_truth = None
    if request.ground_truth is not None:
        truth = read_trajectory(request.ground_truth, request.ground_truth_format, request.plane)
        ground_truth = match_ground_truth(trajectory, truth, request.tolerance_s)[keep]
    timestamps = None if trajectory.timestamps is None else trajectory.timestamps[keep]
    report: dict[str, Any] = {
        "file": str(request.poses), "format": source.format, **trajectory.source,
        "poses_read": len(trajectory), "poses": int(keep.shape[0]),
        "downsampled": bool(request.downsample), "pose_spacing_m": config.pose_spacing_m if request.downsample else None,
        "odometry_covariance": covariance_source, "loop_edges_dropped": source.loop_edges,
        "images": matched.report, "descriptors": descriptor_record,
        "ground_truth": None if request.ground_truth is None else str(request.ground_truth),
        "first_line": int(trajectory.lines[keep[0]]),
    }
    name = request.name or Path(request.poses).stem
    m = Map(
        name=name, poses=poses, odometry=odometry, odometry_cov=odometry_cov, descriptors=descriptors,
        ground_truth=ground_truth, timestamps=timestamps,
        image_names=tuple(images.names[i] for i in picks.tolist()),
        metadata={**request.extra_metadata, "source": "import", "import": report},
    )
    return m, report


def _descriptors(request: ImportRequest, images: ImageList, picks: IntArray,
                 describe: Describe | None) -> tuple[NDArray[np.float32], dict[str, Any]]:
    if request.descriptors is not None:
        ds = request.descriptors
        lookup: dict[str, int] = {}
        for i, n in enumerate(ds.image_names):
            lookup.setdefault(Path(n).name, i)
        rows = []
        for i in picks.tolist():
            key = Path(images.names[i]).name
            if key not in lookup:
                raise InputError(f"{request.descriptors_path}: field 'image_names': no descriptor for image "
                                 f"{images.names[i]!r} of {images.origin}")
            rows.append(lookup[key])
        return ds.descriptors[rows], {**ds.extractor, "file": str(request.descriptors_path)}
    if describe is None:
        raise InputError("import: images were given without a way to describe them")
    result = describe(picks.tolist())
    return result.descriptors, dict(result.extractor)
