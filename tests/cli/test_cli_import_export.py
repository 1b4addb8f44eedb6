"""``deformap import`` and ``deformap export``: round trips, g2o odometry, images, bad input, evo."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from deformap import methods
from deformap.geometry import se2
from deformap.cli.app import main
from deformap.config import Config
from deformap.io.importer import compound_odometry
from deformap.io import csv as csv_format
from deformap.io import g2o, kitti, tum
from deformap.io.descriptors import DescriptorSet, write_descriptors
from deformap.io.map import read_map, write_map
from deformap.io.match import write_match
from deformap.odometry import covariances
from deformap.testing.correspondences import brute_force
from deformap.testing.roads import road_pair
from deformap.experiment.sources import data_root

DATA = data_root() or Path("no-shared-data")
SMALL = Config().replace(seeds=3, keep=2, iterations=2)


def _run(argv: list[str]) -> int:
    with pytest.raises(SystemExit) as info:
        main(argv)
    return int(info.value.code)


def _poses(n: int, seed: int = 0) -> np.ndarray:
    """A wiggly drive, about 1 m per step."""
    rng = np.random.default_rng(seed)
    motion = np.column_stack([np.full(n - 1, 1.0), np.zeros(n - 1), rng.normal(0, 0.1, n - 1)])
    return se2.integrate(motion, start=(10.0, -5.0, 0.3))


def _descriptors(path: Path, n: int, names: list[str] | None = None) -> Path:
    rng = np.random.default_rng(1)
    return write_descriptors(path, DescriptorSet(rng.random((n, 6), dtype=np.float32),
                                                 tuple(names or [f"{k:06d}.png" for k in range(n)])))


def angle_error(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(se2.wrap_angle(a - b)).max())


@pytest.mark.parametrize("fmt", ["tum", "kitti", "csv", "g2o"])
def test_import_of_a_written_file_gives_its_poses(tmp_path: Path, fmt: str) -> None:
    poses = _poses(30)
    times = 100.0 + 0.1 * np.arange(30)
    path = tmp_path / f"p.{fmt}"
    if fmt == "tum":
        tum.write_tum(path, poses, times)
    elif fmt == "kitti":
        kitti.write_kitti(path, poses)
    elif fmt == "csv":
        csv_format.write_csv(path, poses, times)
    else:
        g2o.write_g2o(path, poses, g2o.G2oEdges.from_arrays(
            np.arange(29), np.arange(1, 30), se2.relative_motions(poses), np.tile(np.diag([4.0, 9.0, 16.0]), (29, 1, 1))))
    desc = _descriptors(tmp_path / "d.npz", 30)
    assert _run(["import", str(path), "--descriptors", str(desc), "-o", str(tmp_path / "m.npz"),
                 "--json", str(tmp_path / "r.json")]) == 0
    m = read_map(tmp_path / "m.npz")
    assert np.abs(m.poses[:, :2] - poses[:, :2]).max() < 1e-9
    assert angle_error(m.poses[:, 2], poses[:, 2]) < 1e-9
    assert np.abs(m.odometry - se2.relative_motions(poses)).max() < 1e-9
    if fmt == "g2o":
        np.testing.assert_allclose(m.odometry_cov, np.tile(np.diag([1 / 4, 1 / 9, 1 / 16]), (29, 1, 1)))
    else:
        np.testing.assert_allclose(m.odometry_cov, covariances(Config().odometry.sigmas(m.odometry)))
    assert m.image_names == tuple(f"{k:06d}.png" for k in range(30))
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["format"] == fmt and report["poses"] == 30 and report["images"]["method"] == "order"


def test_plane_option_and_down_sampling(tmp_path: Path) -> None:
    poses = _poses(60)
    # a KITTI file written in the x-y plane with the x axis forward reads back only in that plane
    kitti.write_kitti(tmp_path / "p.txt", poses, plane=tum.DEFAULT_PLANE)
    desc = _descriptors(tmp_path / "d.npz", 60)
    assert _run(["import", str(tmp_path / "p.txt"), "--plane", "xy", "--forward", "x", "--descriptors", str(desc),
                 "--downsample", "--config", str(_config(tmp_path, pose_spacing_m=2.5)),
                 "-o", str(tmp_path / "m.npz")]) == 0
    m = read_map(tmp_path / "m.npz")
    assert len(m) == 24  # 59 m travelled, one pose per 2.5 m
    kept = [int(n[:6]) for n in m.image_names or ()]
    np.testing.assert_allclose(m.poses, poses[kept], atol=1e-9)
    np.testing.assert_allclose(m.odometry, se2.relative_motions(poses[kept]), atol=1e-9)


def _config(tmp_path: Path, **fields: float) -> Path:
    path = tmp_path / "config.json"
    path.write_text(json.dumps(fields))
    return path


def test_g2o_down_sampling_compounds_edges_and_covariance() -> None:
    import gtsam

    odo = np.array([[1.0, 0.2, 0.3], [2.0, -0.1, -0.5], [0.5, 0.0, 0.1]])
    cov = np.stack([np.diag([0.01, 0.02, 0.003]), np.diag([0.02, 0.01, 0.001]), np.diag([0.01, 0.01, 0.01])])
    out, out_cov = compound_odometry(odo, cov, np.array([0, 2, 3]))
    np.testing.assert_allclose(out[0], se2.compose(odo[0], odo[1]))
    np.testing.assert_allclose(out[1], odo[2])
    ad = gtsam.Pose2(*odo[1]).inverse().AdjointMap()
    np.testing.assert_allclose(out_cov[0], ad @ cov[0] @ ad.T + cov[1])
    np.testing.assert_allclose(out_cov[1], cov[2])


@pytest.mark.parametrize("name", ["intel.g2o", "manhattanOlson3500.g2o"])
def test_real_g2o_graph_imports_to_its_odometry_edges(tmp_path: Path, name: str) -> None:
    path = DATA / "pose_graphs_2d" / "vertigo" / name
    if not path.is_file():
        pytest.skip("shared pose graphs absent")
    rows = [line.split() for line in path.read_text().splitlines() if line.startswith("EDGE_SE2")]
    edges = np.array([[float(v) for v in r[1:]] for r in rows])
    sequential = edges[edges[:, 1] == edges[:, 0] + 1]
    sequential = sequential[np.argsort(sequential[:, 0], kind="stable")]
    n = int(sequential.shape[0]) + 1
    desc = _descriptors(tmp_path / "d.npz", n)
    assert _run(["import", str(path), "--descriptors", str(desc), "-o", str(tmp_path / "m.npz"),
                 "--json", str(tmp_path / "r.json")]) == 0
    m = read_map(tmp_path / "m.npz")
    np.testing.assert_array_equal(m.odometry[:, :2], sequential[:, 2:4])
    np.testing.assert_allclose(m.odometry[:, 2], se2.wrap_angle(sequential[:, 4]), atol=1e-15)
    info = np.zeros((n - 1, 3, 3))
    info[:, [0, 0, 0, 1, 1, 2], [0, 1, 2, 1, 2, 2]] = sequential[:, 5:]
    info = info + np.swapaxes(info, 1, 2) - info * np.eye(3)
    np.testing.assert_allclose(np.linalg.inv(m.odometry_cov), info, rtol=1e-9)
    report = json.loads((tmp_path / "r.json").read_text())
    assert report["loop_edges_dropped"] == len(rows) - (n - 1)


def test_images_matched_by_time_with_descriptors_computed(tmp_path: Path) -> None:
    from PIL import Image

    poses = _poses(20)
    times = 50.0 + 0.1 * np.arange(20)  # poses at 10 Hz
    tum.write_tum(tmp_path / "p.tum", poses, times)
    folder = tmp_path / "images"
    folder.mkdir()
    rng = np.random.default_rng(3)
    image_times = 50.0 + 0.3 * np.arange(7) + 0.004  # images at 3.3 Hz, 4 ms after a pose
    for t in image_times:
        Image.fromarray(rng.integers(0, 255, (32, 64, 3), dtype=np.uint8)).save(folder / f"{t:.3f}.png")
    assert _run(["import", str(tmp_path / "p.tum"), "--images", str(folder), "-o", str(tmp_path / "m.npz"),
                 "--json", str(tmp_path / "r.json")]) == 0
    m = read_map(tmp_path / "m.npz")
    assert len(m) == 7 and m.descriptors.shape[0] == 7
    assert m.timestamps is not None
    np.testing.assert_allclose(m.timestamps, times[::3][:7])
    report = json.loads((tmp_path / "r.json").read_text())["images"]
    assert report["method"] == "time" and report["matched"] == 7 and report["poses_without_image"] == 13
    assert report["max_dt_s"] == pytest.approx(0.004, abs=1e-6)
    assert (tmp_path / ".deformap-cache").is_dir()  # the features pipeline's cache was used


BAD_INPUT = [
    ("p.tum", "0 1 2 3 0 0 0 1\n1 1 2 3 0 0 1\n", r"p\.tum:2: field 'qw': too few numbers"),
    ("p.tum", "0 1 2 3 0 0 0 1\n1 1 two 3 0 0 0 1\n", r"p\.tum:2: field 'ty': not a number"),
    ("p.tum", "0 1 2 3 0 0 0 1\n1 1 2 3 nan 0 0 1\n", r"p\.tum:2: field 'qx': not a finite number"),
    ("p.tum", "0 1 2 3 0 0 0 1\n0 1 2 3 0 0 0 1\n", r"p\.tum:2: field 'timestamp': not increasing"),
    ("p.g2o", "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\nVERTEX_XYZ 2 0 0 0\n",
     r"p\.g2o:4: field 'tag': unknown tag 'VERTEX_XYZ'"),
    ("p.tum", "", r"p\.tum: field '<file>': empty"),
    ("p.g2o", "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nVERTEX_SE2 2 2 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 -1 0 1\n"
     "EDGE_SE2 1 2 1 0 0 1 0 0 1 0 1\n", r"p\.g2o:4: field 'information': not positive definite"),
    ("p.g2o", "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nVERTEX_SE2 2 2 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n",
     r"p\.g2o: field 'EDGE_SE2': no odometry edge 1 -> 2"),
]


@pytest.mark.parametrize(("name", "text", "message"), BAD_INPUT)
def test_bad_input_is_one_line_exit_2_and_no_output(tmp_path: Path, capsys, name: str, text: str,
                                                    message: str) -> None:
    (tmp_path / name).write_text(text)
    desc = _descriptors(tmp_path / "d.npz", 3)
    out = tmp_path / "m.npz"
    fmt = ["--format", "tum"] if name.endswith(".tum") else []
    assert _run(["import", str(tmp_path / name), *fmt, "--descriptors", str(desc), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("deformap: error: ")
    import re

    assert re.search(message, err), err
    assert not out.exists()
    assert {p.name for p in tmp_path.iterdir()} == {name, "d.npz"}


def test_fewer_images_than_poses_names_the_first_pose_line_without_one(tmp_path: Path, capsys) -> None:
    kitti.write_kitti(tmp_path / "p.txt", _poses(5))
    (tmp_path / "list.txt").write_text("a.png\nb.png\nc.png\n")
    assert _run(["import", str(tmp_path / "p.txt"), "--images", str(tmp_path / "list.txt"),
                 "--match-images", "order", "-o", str(tmp_path / "m.npz")]) == 2
    err = capsys.readouterr().err
    assert "p.txt:4: field 'image': no image for this pose" in err and "3 images for 5 poses" in err
    assert not (tmp_path / "m.npz").exists()


# -- export -----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def matched(tmp_path_factory):
    d = tmp_path_factory.mktemp("export")
    rp = road_pair(120.0, shape="l", query_range=(0.2, 0.9), descriptor_noise=0.2, seed=7)
    query = rp.query.replace(timestamps=1000.0 + 0.5 * np.arange(len(rp.query)))
    reference = rp.reference  # no timestamps: TUM gets the pose index
    write_map(d / "q.npz", query)
    write_map(d / "r.npz", reference)
    res = methods.multiple(query, reference, brute_force(query, reference), SMALL)
    write_match(d / "m.json", res, SMALL, keep_poses=2)
    return d, query, reference, res


@pytest.mark.parametrize("fmt", ["tum", "kitti", "g2o", "csv"])
def test_export_then_import_gives_the_merged_poses_back(matched, tmp_path: Path, fmt: str) -> None:
    d, query, reference, res = matched
    out = tmp_path / "out"
    assert _run(["export", str(d / "m.json"), str(d / "q.npz"), str(d / "r.npz"), "--rank", "1", "-o", str(out),
                 "--format", fmt]) == 0
    ext = {"tum": "tum", "kitti": "txt", "g2o": "g2o", "csv": "csv"}[fmt]
    for role, m, merged in (("query", query, res[0].merged_query), ("reference", reference, res[0].merged_reference)):
        path = out / f"{role}.{ext}"
        desc = _descriptors(tmp_path / f"{role}_d.npz", len(m))
        extra = ["--times", str(out / f"{role}.times.txt")] if fmt == "kitti" and m.timestamps is not None else []
        assert _run(["import", str(path), *extra, "--descriptors", str(desc), "-o", str(tmp_path / f"{role}.npz")]) == 0
        back = read_map(tmp_path / f"{role}.npz")
        assert np.abs(back.poses[:, :2] - merged[:, :2]).max() < 1e-9
        assert angle_error(back.poses[:, 2], merged[:, 2]) < 1e-9
        if m.timestamps is not None and fmt != "g2o":
            np.testing.assert_allclose(back.timestamps, m.timestamps, rtol=0, atol=1e-9)
        if fmt == "g2o":  # each map's own odometry travels with its merged poses
            np.testing.assert_allclose(back.odometry, m.odometry, atol=1e-12)
            np.testing.assert_allclose(back.odometry_cov, m.odometry_cov, rtol=1e-9)


def test_exported_tum_and_kitti_are_read_by_evo(matched, tmp_path: Path) -> None:
    file_interface = pytest.importorskip("evo.tools.file_interface")
    d, query, reference, res = matched
    for fmt in ("tum", "kitti"):
        assert _run(["export", str(d / "m.json"), str(d / "q.npz"), str(d / "r.npz"), "-o", str(tmp_path / fmt),
                     "--format", fmt]) == 0
    for role, m, merged in (("query", query, res[0].merged_query), ("reference", reference, res[0].merged_reference)):
        traj = file_interface.read_tum_trajectory_file(str(tmp_path / "tum" / f"{role}.tum"))
        np.testing.assert_allclose(traj.positions_xyz[:, :2], merged[:, :2], atol=1e-9)
        np.testing.assert_allclose(traj.positions_xyz[:, 2], 0.0, atol=1e-12)
        want_t = m.timestamps if m.timestamps is not None else np.arange(len(m), dtype=float)
        np.testing.assert_allclose(traj.timestamps, want_t)
        yaw = np.arctan2(traj.orientations_quat_wxyz[:, 3], traj.orientations_quat_wxyz[:, 0]) * 2
        assert angle_error(yaw, merged[:, 2]) < 1e-9
        poses = file_interface.read_kitti_poses_file(str(tmp_path / "kitti" / f"{role}.txt"))
        np.testing.assert_allclose(poses.positions_xyz[:, [0, 2]], merged[:, :2], atol=1e-9)
        np.testing.assert_allclose(poses.positions_xyz[:, 1], 0.0, atol=1e-12)


def test_merged_g2o_is_read_by_gtsam_with_both_odometries_and_the_loops(matched, tmp_path: Path) -> None:
    import gtsam

    d, query, reference, res = matched
    assert _run(["export", str(d / "m.json"), str(d / "q.npz"), str(d / "r.npz"), "-o", str(tmp_path),
                 "--format", "g2o"]) == 0
    graph, values = gtsam.readG2o(str(tmp_path / "merged.g2o"), False)
    q, r = len(query), len(reference)
    best = res[0]
    assert values.size() == q + r
    assert graph.size() == (q - 1) + (r - 1) + len(best.constraints)
    np.testing.assert_allclose([values.atPose2(q + 2).x(), values.atPose2(q + 2).y()], best.merged_reference[2, :2])
    text = (tmp_path / "merged.g2o").read_text().splitlines()
    loops = [line.split() for line in text if line.startswith("EDGE_SE2") and int(line.split()[2]) >= q
             and int(line.split()[1]) < q]
    assert sorted((int(a), int(b) - q) for _, a, b, *rest in loops) == sorted(map(tuple, best.constraints.tolist()))
    assert text[-1] == f"FIX {q}"
    # re-optimising the exported graph from its own vertices stays where deformap left it
    graph.add(gtsam.PriorFactorPose2(q, values.atPose2(q), gtsam.noiseModel.Isotropic.Sigma(3, 1e-6)))
    again = gtsam.GaussNewtonOptimizer(graph, values).optimize()
    moved = max(np.hypot(again.atPose2(k).x() - values.atPose2(k).x(), again.atPose2(k).y() - values.atPose2(k).y())
                for k in range(q + r))
    assert moved < 1e-3


def test_export_errors(matched, tmp_path: Path, capsys) -> None:
    d, *_ = matched
    args = [str(d / "m.json"), str(d / "q.npz"), str(d / "r.npz"), "-o", str(tmp_path / "o")]
    assert _run(["export", *args, "--rank", "5"]) == 2
    assert "rank 5 field 'merged_poses': not in the file" in capsys.readouterr().err
    assert _run(["export", *args, "--rank", "99"]) == 2
    assert "no rank 99" in capsys.readouterr().err
    assert not (tmp_path / "o" / "query.tum").exists()


def test_evaluate_reports_trajectory_error(matched, tmp_path: Path) -> None:
    from deformap.trajectory_error import merged_map_error

    d, query, reference, res = matched
    assert _run(["evaluate", str(d / "m.json"), str(d / "q.npz"), str(d / "r.npz"), "--json", str(tmp_path / "e.json")]) == 0
    payload = json.loads((tmp_path / "e.json").read_text())
    want = merged_map_error(res[0].merged_query, res[0].merged_reference, query.ground_truth, reference.ground_truth)
    assert payload["ate"]["rank_1"]["merged_m"] == pytest.approx(want.merged_m)
    assert payload["per_hypothesis"][0]["ate_query_m"] == pytest.approx(want.query_m)
    assert len(payload["per_hypothesis"]) == payload["hypotheses_judged"] == 2  # merged poses of the top 2 only
    assert "Horn/Umeyama" in payload["ate"]["alignment"]
