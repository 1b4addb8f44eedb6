"""The dataset readers (deformap.io: NCLT ground truth, odometry, Cam5 images; NCLT GPS; KITTI) and the
benchmark sessions built from them (deformap.experiment.sessions, deformap.experiment.gps)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from deformap.errors import InputError
from deformap.experiment.gps import GpsCleaning, clean_track, resample_track, to_local_metric
from deformap.experiment.sessions import gps_sessions, interpolate_poses, kitti_sessions, nclt_sessions
from deformap.io.kitti import ground_plane_poses, read_kitti_ground_plane, read_kitti_poses
from deformap.io.map import write_map
from deformap.io.nclt import list_cam5_images, read_ground_truth, read_odometry
from deformap.io.nclt_gps import read_nclt_gps
from deformap.maps import Map
from deformap.odometry import exact_odometry
from deformap.experiment.sources import data_root

DATA = data_root() or Path("no-shared-data")
T0 = 1326030975784970  # an NCLT utime (microseconds)


# -- NCLT ---------------------------------------------------------------------------------------

def write_nclt_session(root: Path, date: str, n: int = 30, images: bool = True) -> None:
    """A session in NCLT's layout: ground truth (first row NaN, as in the real files), odometry
    and covariance at 100 Hz, and Cam5 images every 0.5 s (1 m/s straight along x)."""
    t = T0 + np.arange(n) * 1_000_000
    gt = np.column_stack([t, np.arange(n, dtype=float), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n),
                          np.full(n, 0.1)])
    gt[0, 1:] = np.nan
    np.savetxt(root / f"groundtruth_{date}.csv", gt, delimiter=",", fmt=["%d"] + ["%.6f"] * 6)
    sensor = root / date
    sensor.mkdir(parents=True)
    mu = np.column_stack([t, np.arange(n) * 0.9, np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), np.full(n, 0.2)])
    np.savetxt(sensor / "odometry_mu_100hz.csv", mu, delimiter=",", fmt=["%d"] + ["%.6f"] * 6)
    cov6 = np.diag([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    cov6[0, 1] = cov6[1, 0] = 0.5
    cov6[0, 5] = cov6[5, 0] = 0.25
    upper = cov6[np.triu_indices(6)]
    cov = np.column_stack([t, np.tile(upper, (n, 1))])
    np.savetxt(sensor / "odometry_cov_100hz.csv", cov, delimiter=",", fmt=["%d"] + ["%.6f"] * 21)
    if images:
        cam = sensor / "lb3" / "Cam5"
        cam.mkdir(parents=True)
        for k in range(2, 2 * n - 4):
            (cam / f"{T0 + k * 500_000}.tiff").write_bytes(b"")


def test_nclt_ground_truth_skips_nan_rows(tmp_path: Path) -> None:
    write_nclt_session(tmp_path, "2012-01-22")
    track = read_ground_truth(tmp_path / "groundtruth_2012-01-22.csv")
    assert track.utime[0] == T0 + 1_000_000
    assert track.poses.shape == (29, 3)
    np.testing.assert_allclose(track.poses[0], [1.0, 0.0, 0.1])


def test_nclt_odometry_covariance_is_the_planar_block(tmp_path: Path) -> None:
    write_nclt_session(tmp_path, "2012-01-22")
    odo = read_odometry(tmp_path / "2012-01-22" / "odometry_mu_100hz.csv", tmp_path / "2012-01-22" / "odometry_cov_100hz.csv")
    np.testing.assert_allclose(odo.poses[3], [2.7, 0.0, 0.2])
    # (x, y, yaw) rows and columns of the 6x6 matrix
    np.testing.assert_allclose(odo.covariance[0], [[1.0, 0.5, 0.25], [0.5, 2.0, 0.0], [0.25, 0.0, 6.0]])


def test_nclt_bad_column_count_is_an_input_error(tmp_path: Path) -> None:
    (tmp_path / "groundtruth_x.csv").write_text("1,2,3\n4,5,6\n")
    with pytest.raises(InputError, match="expected 7"):
        read_ground_truth(tmp_path / "groundtruth_x.csv")


def test_cam5_images_and_pose_interpolation(tmp_path: Path) -> None:
    write_nclt_session(tmp_path, "2012-01-22")
    utime, names = list_cam5_images(tmp_path / "2012-01-22")
    assert names[0] == f"lb3/Cam5/{T0 + 1_000_000}.tiff"
    track = read_ground_truth(tmp_path / "groundtruth_2012-01-22.csv")
    np.testing.assert_allclose(interpolate_poses(track, utime[:2])[:, 0], [1.0, 1.5])


def test_nclt_sessions_from_ground_truth_and_real_descriptors(tmp_path: Path) -> None:
    write_nclt_session(tmp_path, "2012-01-22")
    (s,) = nclt_sessions(tmp_path, dates=("2012-01-22",))
    assert s.name == "01" and s.descriptors is None
    assert len(s) == 54 and s.image_names[0] == f"{T0 + 1_000_000}.tiff"
    # a descriptor file (map format with image names) for half the images
    names = s.image_names[::2]
    gt = np.zeros((len(names), 3))
    odo, cov = exact_odometry(gt)
    desc = np.arange(len(names) * 4, dtype=np.float32).reshape(-1, 4)
    ddir = tmp_path / "desc"
    write_map(ddir / "2012-01-22.npz", Map.from_odometry("d", odo, cov, desc, image_names=names))
    (real,) = nclt_sessions(tmp_path, dates=("2012-01-22",), descriptor_dir=ddir)
    assert len(real) == len(names) and real.image_names == names
    np.testing.assert_array_equal(real.descriptors, desc)


def test_nclt_sessions_without_images_use_ground_truth_rows(tmp_path: Path) -> None:
    write_nclt_session(tmp_path, "2012-03-31", images=False)
    (s,) = nclt_sessions(tmp_path, dates=("2012-03-31",))
    assert s.name == "03" and len(s) == 29 and s.image_names is None
    with pytest.raises(InputError, match="groundtruth_2012-08-04"):
        nclt_sessions(tmp_path, dates=("2012-08-04",))


# -- GPS ----------------------------------------------------------------------------------------

def test_local_metric_projection_hand_values() -> None:
    lat0 = np.radians(42.29)
    xy = to_local_metric(np.array([lat0 + 1e-5, lat0]), np.array([0.0, 1e-5]), (lat0, 0.0))
    # meridian radius at 42.29 deg is 6.3643e6 m; prime vertical 6.3880e6 m times cos(lat)
    np.testing.assert_allclose(xy[0], [0.0, 63.643], atol=0.01)
    np.testing.assert_allclose(xy[1], [47.261, 0.0], atol=0.01)


def write_gps(path: Path) -> None:
    """1.3 m/s due north, a fix every 0.1 s, each fix repeated once (stale), one 200 m spike and a
    60 s outage."""
    lat0, lon0 = np.radians(42.29), np.radians(-83.71)
    rows = []
    t = 0.0
    north = 0.0
    for k in range(400):
        if k == 200:
            t += 60.0
        t += 0.1
        north += 0.13
        lat = lat0 + north / 6.3643e6 + (200.0 / 6.3643e6 if k == 100 else 0.0)
        for rep in range(2):
            rows.append([T0 + int(t * 1e6) + rep * 20_000, 3 - rep, 0, lat, lon0, np.nan, 0.0, 1.3])
    np.savetxt(path, np.array(rows), delimiter=",", fmt=["%d", "%d", "%d", "%.15f", "%.15f", "%f", "%f", "%f"])


def test_gps_cleaning_drops_stale_fixes_and_jumps_and_splits_outages(tmp_path: Path) -> None:
    write_gps(tmp_path / "gps.csv")
    log = read_nclt_gps(tmp_path / "gps.csv")
    assert log.utime.shape == (800,)
    track = clean_track(log, None, GpsCleaning())
    assert track.dropped["stale"] == 400
    assert track.dropped["jump"] == 1
    assert np.unique(track.piece).tolist() == [0, 1]
    times, poses, piece = resample_track(track, GpsCleaning())
    steps = np.linalg.norm(np.diff(poses[piece == 0, :2], axis=0), axis=1)
    np.testing.assert_allclose(steps, 1.0, atol=0.02)
    np.testing.assert_allclose(poses[:, 2], np.pi / 2, atol=0.05)  # heading north
    assert np.all(np.diff(times) > 0)


def test_gps_log_needs_five_columns(tmp_path: Path) -> None:
    (tmp_path / "gps.csv").write_text("1,2,3\n")
    with pytest.raises(InputError):
        read_nclt_gps(tmp_path / "gps.csv")


@pytest.mark.skipif(not (DATA / "nclt_gps_2012-01-08" / "gps.csv").is_file(), reason="shared NCLT GPS log absent")
def test_real_nclt_gps_log_gives_four_clean_windows() -> None:
    sessions, report = gps_sessions(DATA / "nclt_gps_2012-01-08", windows=4)
    assert [s.name for s in sessions] == ["w0", "w1", "w2", "w3"]
    assert report["dropped"]["jump"] > 0 and report["dropped"]["stale"] > 0
    for s in sessions:
        assert len(s) > 1000
        same_run = s.run[1:] == s.run[:-1]
        steps = np.linalg.norm(np.diff(s.ground_truth[:, :2], axis=0), axis=1)[same_run]
        assert steps.max() < 1.5


# -- KITTI --------------------------------------------------------------------------------------

def test_kitti_ground_plane_projection(tmp_path: Path) -> None:
    a = np.pi / 2  # turned about y by 90 deg: forward (z) becomes +x
    rot = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    rows = [np.hstack([np.eye(3), [[0], [0], [0]]]), np.hstack([np.eye(3), [[0], [0.5], [2.0]]]),
            np.hstack([rot, [[3.0], [0], [2.0]]])]
    np.savetxt(tmp_path / "00.txt", np.array([r.ravel() for r in rows]))
    planar = read_kitti_ground_plane(tmp_path / "00.txt")
    np.testing.assert_allclose(planar, [[0, 0, np.pi / 2], [0, 2, np.pi / 2], [3, 2, 0]], atol=1e-12)
    np.testing.assert_allclose(ground_plane_poses(read_kitti_poses(tmp_path / "00.txt")), planar)
    (tmp_path / "bad.txt").write_text("1 2 3\n")
    with pytest.raises(InputError, match=r"bad.txt:1: field .tx.: too few numbers: expected 12"):
        read_kitti_poses(tmp_path / "bad.txt")


@pytest.mark.skipif(not (DATA / "kitti_odometry_poses" / "poses" / "00.txt").is_file(), reason="shared KITTI poses absent")
def test_real_kitti_sequences() -> None:
    sessions = kitti_sessions(DATA / "kitti_odometry_poses")
    assert [s.name for s in sessions] == ["kitti00", "kitti02", "kitti05", "kitti06", "kitti09"]
    assert len(sessions[0]) == 4541
    # the car drives forward: motion direction agrees with the projected heading
    gt = sessions[0].ground_truth
    d = np.diff(gt[:, :2], axis=0)
    moving = np.linalg.norm(d, axis=1) > 0.5
    ang = np.arctan2(d[moving, 1], d[moving, 0]) - gt[:-1][moving, 2]
    assert np.median(np.abs((ang + np.pi) % (2 * np.pi) - np.pi)) < 0.05


def write_long_nclt_session(root: Path, date: str, n: int = 300) -> tuple[str, ...]:
    """Ground truth 1 m apart along x (a straight street), Cam5 images at the ground-truth times."""
    t = T0 + np.arange(n) * 1_000_000
    gt = np.column_stack([t, np.arange(n, dtype=float), np.zeros((n, 4)), np.zeros(n)])
    np.savetxt(root / f"groundtruth_{date}.csv", gt, delimiter=",", fmt=["%d"] + ["%.6f"] * 6)
    cam = root / date / "lb3" / "Cam5"
    cam.mkdir(parents=True)
    for u in t:
        (cam / f"{u}.tiff").write_bytes(b"")
    return tuple(f"{u}.tiff" for u in t)


def test_benchmark_from_nclt_ground_truth_and_real_descriptors(tmp_path: Path) -> None:
    from deformap.experiment.build import BuildParams, build_benchmark
    from deformap.config import Config

    data, ddir = tmp_path / "nclt", tmp_path / "descriptors"
    data.mkdir()
    field = np.random.default_rng(0).standard_normal((300, 24)).astype(np.float32)
    for date in ("2012-01-22", "2012-03-31"):
        names = write_long_nclt_session(data, date)
        odo, cov = exact_odometry(np.zeros((300, 3)))
        write_map(ddir / f"{date}.npz", Map.from_odometry(date, odo, cov, field, image_names=names))
    manifest = build_benchmark(tmp_path / "bench", data="nclt", config=Config().replace(pca_dim=16, code_bits=8),
                               params=BuildParams(pairs=1), seed=0, data_dir=data, descriptor_dir=ddir)
    assert [s["name"] for s in manifest["sessions"]] == ["01", "03"]
    assert [s["descriptors"] for s in manifest["sessions"]] == ["real", "real"]
    assert len(manifest["tasks"]) == 4  # (01, 03) and (03, 01), two scenarios each
    query = load_map_file(tmp_path / "bench" / manifest["tasks"][0]["query"])
    start, stop = manifest["tasks"][0]["query_range"]
    np.testing.assert_array_equal(query.descriptors, field[start:stop])
    assert query.image_names[0] == f"{T0 + start * 1_000_000}.tiff"


def load_map_file(path: Path) -> Map:
    from deformap.io.map import read_map

    return read_map(path)
