"""Sessions for the benchmark builder: one ground-truth trajectory per session (world frame,
metres and radians), down-sampled to about one pose per metre, with real or simulated descriptors.

Sources: the synthetic campus (:func:`synthetic_sessions`), NCLT ground truth with optional real
descriptors (:func:`nclt_sessions`), the NCLT 2012-01-08 consumer GPS log split into time windows
(:func:`gps_sessions`) and KITTI odometry ground truth (:func:`kitti_sessions`). Readers of the
file formats live in :mod:`deformap.io` (:mod:`~deformap.io.nclt`, :mod:`~deformap.io.nclt_gps`,
:mod:`~deformap.io.kitti`); the GPS cleaning in :mod:`deformap.experiment.gps`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from deformap.geometry import se2
from deformap.experiment.tasks import downsample_by_distance
from deformap.errors import InputError
from deformap.io.nclt import PlanarTrack


@dataclass(frozen=True, eq=False)
class Session:
    """One session's true trajectory.

    Attributes:
        name: session name ("01", "w2", "kitti00").
        ground_truth: (N, 3) true poses in the world frame.
        season: the appearance season used when descriptors are simulated.
        descriptors: (N, D) float32 real or world-provided descriptors, or None to simulate them
            per task map from the ground truth.
        run: (N,) id of the continuous piece each pose belongs to (a map never spans two).
        timestamps: optional (N,) strictly increasing times (s).
        image_names: optional N image names.
        facts: JSON-ready facts about the source (recorded in the manifest).
    """

    name: str
    ground_truth: NDArray[np.float64]
    season: int
    descriptors: NDArray[np.float32] | None = None
    run: NDArray[np.int64] | None = None
    timestamps: NDArray[np.float64] | None = None
    image_names: tuple[str, ...] | None = None
    facts: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.ground_truth.shape[0])

    def take(self, idx: NDArray[np.int64]) -> Session:
        """The session restricted to pose indices ``idx`` (in order)."""
        return Session(
            name=self.name,
            ground_truth=self.ground_truth[idx],
            season=self.season,
            descriptors=None if self.descriptors is None else self.descriptors[idx],
            run=None if self.run is None else self.run[idx],
            timestamps=None if self.timestamps is None else self.timestamps[idx],
            image_names=None if self.image_names is None else tuple(self.image_names[i] for i in idx),
            facts=self.facts,
        )

    def length_m(self) -> float:
        return float(se2.travel_distance(self.ground_truth)[-1])


def downsample_session(session: Session, spacing_m: float) -> Session:
    """About one pose per ``spacing_m`` metres travelled (the paper's down-sampling)."""
    return session.take(downsample_by_distance(session.ground_truth, spacing_m))


def _clean_times(t: NDArray[np.float64] | None) -> NDArray[np.float64] | None:
    """Times kept only where strictly increasing (the map type requires it)."""
    if t is None or (t.shape[0] > 1 and not (np.diff(t) > 0).all()):
        return None
    return t


def synthetic_sessions(seed: int) -> list[Session]:
    """The synthetic campus's four full sessions (world-provided descriptors and seasons)."""
    from deformap.synthetic.world import build_world

    world = build_world(seed=seed)
    out = []
    for k, (name, m) in enumerate(sorted(world.sessions.items())):
        if m.ground_truth is None:
            raise InputError(f"synthetic session {name}: no ground truth")
        out.append(Session(
            name=name, ground_truth=m.ground_truth, season=int(m.metadata.get("season", k)),
            descriptors=m.descriptors, timestamps=_clean_times(m.timestamps), image_names=m.image_names,
            facts={"source": "synthetic", **{k2: v for k2, v in m.metadata.items() if isinstance(v, (int, float, str))}},
        ))
    return out


REVISIT_SEQUENCES = ("00", "02", "05", "06", "09")
"""KITTI sequences whose drives pass the same streets again (the candidate maps of the kitti benchmark)."""


def kitti_sessions(data_dir: Path, sequences: tuple[str, ...] | None = None) -> list[Session]:
    """KITTI sequences with revisits as sessions (one drive each; passes pair within a drive)."""
    from deformap.io.kitti import read_kitti_ground_plane

    out = []
    for k, seq in enumerate(sequences or REVISIT_SEQUENCES):
        path = Path(data_dir) / "poses" / f"{seq}.txt"
        if not path.is_file():
            raise InputError(f"{path}: KITTI pose file not found (expected <data-dir>/poses/NN.txt)")
        gt = read_kitti_ground_plane(path)
        out.append(Session(name=f"kitti{seq}", ground_truth=gt, season=0,
                           facts={"source": "kitti", "sequence": seq, "frames": int(gt.shape[0])}))
    return out


def gps_sessions(data_dir: Path, windows: int, cleaning: Any = None) -> tuple[list[Session], dict[str, Any]]:
    """The NCLT 2012-01-08 GPS log, cleaned, resampled at 1 m and split into ``windows`` equal time
    windows ("w0", "w1", ...), each a session with its own season; returns the cleaning report too."""
    from deformap.experiment.gps import GpsCleaning, clean_track, resample_track
    from deformap.io.nclt_gps import read_nclt_gps

    params = cleaning or GpsCleaning()
    path = Path(data_dir) / "gps.csv"
    if not path.is_file():
        raise InputError(f"{path}: NCLT gps.csv not found")
    track = clean_track(read_nclt_gps(path), None, params)
    times, poses, piece = resample_track(track, params)
    edges = np.linspace(times[0], times[-1], windows + 1)
    window = np.clip(np.searchsorted(edges, times, side="right") - 1, 0, windows - 1)
    sessions = []
    for w in range(windows):
        idx = np.flatnonzero(window == w)
        if idx.shape[0] < 2:
            continue
        sessions.append(Session(
            name=f"w{w}", ground_truth=poses[idx], season=w, run=piece[idx], timestamps=_clean_times(times[idx]),
            facts={"source": "nclt-gps", "window_start_s": float(edges[w] - edges[0]),
                   "window_stop_s": float(edges[w + 1] - edges[0])},
        ))
    report = {"fixes_kept": int(track.xy.shape[0]), "dropped": track.dropped,
              "pieces": int(np.unique(piece).shape[0]), "poses": int(poses.shape[0]),
              "cleaning": {k: float(v) for k, v in vars(params).items()}}
    return sessions, report


def interpolate_poses(track: PlanarTrack, utime: NDArray[np.int64]) -> NDArray[np.float64]:
    """Planar poses at ``utime`` by linear interpolation (yaw unwrapped), clamped at the ends."""
    t = track.utime.astype(np.float64)
    q = np.asarray(utime, dtype=np.float64)
    yaw = np.unwrap(track.poses[:, 2])
    out = np.column_stack([np.interp(q, t, track.poses[:, 0]), np.interp(q, t, track.poses[:, 1]),
                           np.interp(q, t, yaw)])
    out[:, 2] = (out[:, 2] + np.pi) % (2 * np.pi) - np.pi
    return out


NCLT_PAPER_SESSIONS = ("2012-01-22", "2012-03-31", "2012-08-04", "2012-11-17")


def _find(root: Path, pattern: str) -> Path | None:
    found = sorted(root.rglob(pattern))
    return found[0] if found else None


def nclt_sessions(
    data_dir: Path, dates: tuple[str, ...] | None = None, descriptor_dir: Path | None = None
) -> list[Session]:
    """NCLT sessions from ``groundtruth_<date>.csv`` files found under ``data_dir``.

    ``dates`` default: every ``groundtruth_<date>.csv`` found (sorted); the paper used
    :data:`NCLT_PAPER_SESSIONS`.

    Poses are the ground truth at the Cam5 image times when a ``<date>/lb3/Cam5`` folder exists
    (image names kept), else the ground-truth rows themselves. With ``descriptor_dir``, the file
    ``<descriptor_dir>/<date>.npz`` (a deformap map file with ``image_names``, as written by
    ``deformap features``) gives real descriptors, matched to the poses by image file name; poses
    without a descriptor are dropped. Without it, appearance is simulated (season = session order).
    Session names are the paper's: "01" for 2012-01-22 and so on (month of the date).
    """
    from deformap.io.nclt import list_cam5_images, read_ground_truth

    if dates is None:
        dates = tuple(sorted({p.stem[len("groundtruth_"):] for p in Path(data_dir).rglob("groundtruth_*.csv")}))
        if not dates:
            raise InputError(f"{data_dir}: no groundtruth_<date>.csv file found")
    out = []
    for k, date in enumerate(dates):
        gt_path = _find(Path(data_dir), f"groundtruth_{date}.csv")
        if gt_path is None:
            raise InputError(f"{data_dir}: no groundtruth_{date}.csv found")
        track = read_ground_truth(gt_path)
        cam = _find(Path(data_dir), f"{date}/lb3/Cam5")
        names: tuple[str, ...] | None = None
        if cam is not None:
            utime, rel = list_cam5_images(cam.parent.parent)
            inside = (utime >= track.utime[0]) & (utime <= track.utime[-1])
            utime = utime[inside]
            names = tuple(Path(r).name for r, ok in zip(rel, inside) if ok)
            poses = interpolate_poses(track, utime)
        else:
            utime, poses = track.utime, track.poses
        descriptors = None
        if descriptor_dir is not None:
            from deformap.io.map import read_map

            dmap = read_map(Path(descriptor_dir) / f"{date}.npz")
            if dmap.image_names is None or names is None:
                raise InputError(f"{descriptor_dir}/{date}.npz: descriptors need image_names and a Cam5 folder to match poses")
            lookup = {Path(n).name: i for i, n in enumerate(dmap.image_names)}
            have = np.array([n in lookup for n in names], dtype=bool)
            if not have.any():
                raise InputError(f"{descriptor_dir}/{date}.npz: no image name matches the Cam5 images of {date}")
            keep = np.flatnonzero(have)
            descriptors = dmap.descriptors[[lookup[names[i]] for i in keep]]
            utime, poses, names = utime[keep], poses[keep], tuple(names[i] for i in keep)
        out.append(Session(
            name=date[5:7] if len(date) >= 7 else date, ground_truth=poses, season=k,
            descriptors=descriptors, timestamps=utime.astype(np.float64) * 1e-6, image_names=names,
            facts={"source": "nclt", "date": date, "descriptors": "real" if descriptors is not None else "simulated"},
        ))
    return out
