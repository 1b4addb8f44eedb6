"""Trajectory formats (TUM, KITTI, g2o, CSV): round trips, projection conventions, bad lines."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from deformap.geometry import se2
from deformap.errors import InputError, TrajectoryFileError
from deformap.io import csv as csv_format
from deformap.io import g2o, kitti, tum
from deformap.io.poses import Plane, quaternion_rotations
from deformap.io.trajectory import TRAJECTORY_FORMATS, format_names, g2o_trajectory, guess_format, read_trajectory


def planar_poses(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(-500, 500, (n, 2)), rng.uniform(-np.pi, np.pi, n)])


def angle_error(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(se2.wrap_angle(a - b)).max())


@pytest.mark.parametrize("fmt", ["tum", "kitti", "csv", "g2o"])
def test_written_file_reads_back_the_same_poses(tmp_path: Path, fmt: str) -> None:
    poses = planar_poses(40, 1)
    times = np.cumsum(np.full(40, 0.1)) + 1305031102.0
    path = tmp_path / f"t.{fmt}"
    if fmt == "tum":
        tum.write_tum(path, poses, times)
    elif fmt == "kitti":
        kitti.write_kitti(path, poses)
    elif fmt == "csv":
        csv_format.write_csv(path, poses, times)
    else:
        g2o.write_g2o(path, poses)
    assert guess_format(path) == fmt
    back = read_trajectory(path)
    assert np.abs(back.poses[:, :2] - poses[:, :2]).max() < 1e-9
    assert angle_error(back.poses[:, 2], poses[:, 2]) < 1e-9
    if fmt in ("tum", "csv"):
        assert back.timestamps is not None and np.abs(back.timestamps - times).max() < 1e-9
    assert back.lines[0] == (2 if fmt in ("tum", "csv") else 1)  # TUM: a comment line, CSV: the header


@settings(max_examples=30, deadline=None)
@given(theta=st.floats(-np.pi, np.pi - 1e-9), axes=st.sampled_from(["xy", "yx", "xz", "zx", "yz", "zy"]),
       first=st.booleans())
def test_any_plane_embeds_and_projects_back(theta: float, axes: str, first: bool) -> None:
    plane = Plane(axes, axes[0] if first else axes[1])
    pose = np.array([[3.0, -4.0, theta]])
    rot, pos = plane.embed(pose)
    np.testing.assert_allclose(rot[0] @ rot[0].T, np.eye(3), atol=1e-12)
    assert np.linalg.det(rot[0]) == pytest.approx(1.0)
    quats, pos_q = plane.embed_quaternions(pose)
    np.testing.assert_allclose(quaternion_rotations(quats), rot, atol=1e-12)
    back, level = plane.project(rot, pos)
    assert level[0] == pytest.approx(1.0)
    np.testing.assert_allclose(back[0, :2], pose[0, :2], atol=1e-12)
    assert angle_error(back[:, 2], pose[:, 2]) < 1e-12


def test_projection_conventions_by_hand(tmp_path: Path) -> None:
    # TUM: yaw 90 deg about z (qz = qw = 1/sqrt 2): heading pi/2, position x-y
    (tmp_path / "a.tum").write_text(f"0 1 2 3 0 0 {np.sqrt(0.5)} {np.sqrt(0.5)}\n1 2 2 3 0 0 0 1\n")
    tr = tum.read_tum(tmp_path / "a.tum")
    np.testing.assert_allclose(tr.poses, [[1, 2, np.pi / 2], [2, 2, 0]], atol=1e-12)
    # KITTI: identity camera looks along z, which is heading pi/2 in the (x, z) plane
    (tmp_path / "a.txt").write_text("1 0 0 5 0 1 0 -1 0 0 1 7\n")
    np.testing.assert_allclose(kitti.read_kitti(tmp_path / "a.txt").poses, [[5, 7, np.pi / 2]], atol=1e-12)
    # the same KITTI file read in TUM's convention (plane xy, forward x): position (5, -1), heading 0
    np.testing.assert_allclose(kitti.read_kitti(tmp_path / "a.txt", Plane("xy", "x")).poses, [[5, -1, 0]], atol=1e-12)


def test_kitti_written_poses_are_rotations_about_the_camera_y_axis(tmp_path: Path) -> None:
    kitti.write_kitti(tmp_path / "k.txt", [[1.0, 2.0, np.pi / 2], [0.0, 0.0, 0.0]])
    m = kitti.read_kitti_poses(tmp_path / "k.txt")
    np.testing.assert_allclose(m[0], [[1, 0, 0, 1], [0, 1, 0, 0], [0, 0, 1, 2]], atol=1e-15)
    np.testing.assert_allclose(m[1, :, 2], [1, 0, 0], atol=1e-15)  # heading 0: looking along +x
    np.testing.assert_allclose(m[1, 1, :3], [0, 1, 0], atol=1e-15)  # y (down) stays y


def test_g2o_graph_with_edges_round_trip(tmp_path: Path) -> None:
    poses = planar_poses(5, 2)
    info = np.array([[100.0, 1.0, 2.0], [1.0, 200.0, 3.0], [2.0, 3.0, 400.0]])
    edges = g2o.G2oEdges.from_arrays([0, 1, 2, 3, 0], [1, 2, 3, 4, 4], se2.relative_motions(poses[[0, 1, 2, 3, 0, 4]])[
        [0, 1, 2, 3, 4]], np.tile(info, (5, 1, 1)))
    g2o.write_g2o(tmp_path / "g.g2o", poses, edges, fixed=(0,))
    graph = g2o.read_g2o(tmp_path / "g.g2o")
    np.testing.assert_array_equal(graph.ids, np.arange(5))
    np.testing.assert_array_equal(graph.edges.i, edges.i)
    np.testing.assert_array_equal(graph.edges.information, edges.information)
    np.testing.assert_array_equal(graph.edges.measurement, edges.measurement)
    assert graph.fixed == (0,) and graph.edges.lines.tolist() == [6, 7, 8, 9, 10]


def test_g2o_without_vertices_is_the_dead_reckoning_of_its_odometry(tmp_path: Path) -> None:
    (tmp_path / "e.g2o").write_text("EDGE_SE2 0 1 1 0 0.5 1 0 0 1 0 1\n\nEDGE_SE2 1 2 1 0 0 1 0 0 1 0 1\n"
                                    "EDGE_SE2 0 2 0 0 0 1 0 0 1 0 1\n")
    tr = g2o_trajectory(g2o.read_g2o(tmp_path / "e.g2o"))
    np.testing.assert_allclose(tr.poses, se2.integrate([[1, 0, 0.5], [1, 0, 0]]))


def test_written_files_are_byte_deterministic(tmp_path: Path) -> None:
    poses = planar_poses(10, 3)
    for name in ("a", "b"):
        tum.write_tum(tmp_path / f"{name}.tum", poses, np.arange(10.0))
        kitti.write_kitti(tmp_path / f"{name}.txt", poses)
    assert (tmp_path / "a.tum").read_bytes() == (tmp_path / "b.tum").read_bytes()
    assert (tmp_path / "a.txt").read_bytes() == (tmp_path / "b.txt").read_bytes()


BAD = [
    ("tum", "0 1 2 3 0 0 0\n", "t.tum:1: field 'qw': too few numbers"),
    ("tum", "0 1 2 3 0 0 0 1\n1 1 abc 3 0 0 0 1\n", r"t.tum:2: field 'ty': not a number \('abc'\)"),
    ("tum", "0 1 2 3 0 0 0 1\n1 1 2 nan 0 0 0 1\n", r"t.tum:2: field 'tz': not a finite number \('nan'\)"),
    ("tum", "# c\n0 1 2 3 0 0 0 1\n0 1 2 3 0 0 0 1\n", "t.tum:3: field 'timestamp': not increasing"),
    ("tum", "0 1 2 3 0 0 0 0\n", "t.tum:1: field 'qw': the quaternion .* is zero"),
    ("tum", "", "t.tum: field '<file>': empty"),
    ("kitti", "1 0 0 0 0 1 0 0 0 0 1\n", "t.kitti:1: field 'tz': too few numbers"),
    ("kitti", "1 0 0 0 0 1 0 0 0 0 1 0 9\n", "t.kitti:1: field '<line>': too many numbers"),
    ("kitti", "1 0 0 0 0 1 0 0 0 0 1 inf\n", "t.kitti:1: field 'tz': not a finite number"),
    ("g2o", "VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\n", "t.g2o:1: field 'tag': unknown tag 'VERTEX_SE3:QUAT'"),
    ("g2o", "VERTEX_SE2 0 0 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0\n", "t.g2o:2: field 'I33': too few numbers"),
    ("g2o", "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 0 1 0 0\n", "t.g2o:2: field 'id': vertex 0 given twice"),
    ("g2o", "VERTEX_SE2 1.5 0 0 0\n", "t.g2o:1: field 'id': not a non-negative integer"),
    ("csv", "t,x,y,theta\n0,1,2,0\n1,1,x,0\n", "t.csv:3: field 'y': not a number"),
    ("csv", "t,x,y,theta\n0,1,2\n", "t.csv:2: field 'theta': too few values"),
    ("csv", "t,x,y\n0,1,2\n", "t.csv:1: field 'theta': no column named theta"),
    ("csv", "0,1,2,3\n", "t.csv:1: field '<header>': expected a header"),
    ("csv", "t,x,y,theta\n2,1,2,0\n1,1,2,0\n", "t.csv:3: field 't': not increasing"),
]


@pytest.mark.parametrize(("fmt", "text", "message"), BAD)
def test_bad_lines_name_file_line_and_field(tmp_path: Path, fmt: str, text: str, message: str) -> None:
    path = tmp_path / f"t.{fmt}"
    path.write_text(text)
    with pytest.raises(TrajectoryFileError, match=message):
        read_trajectory(path, fmt)


def test_format_guess_and_its_failure(tmp_path: Path) -> None:
    (tmp_path / "f").write_text("# header\n\n1 2 3 4 5\n")
    with pytest.raises(InputError, match=r"f:3: field '<format>': cannot tell the format .* 5 fields.*--format"):
        guess_format(tmp_path / "f")
    (tmp_path / "g").write_text("EDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n")
    assert guess_format(tmp_path / "g") == "g2o"
    with pytest.raises(TrajectoryFileError, match="no such file"):
        guess_format(tmp_path / "none")


def test_read_kitti_with_times_file(tmp_path: Path) -> None:
    kitti.write_kitti(tmp_path / "p.txt", planar_poses(3, 4))
    kitti.write_kitti_times(tmp_path / "t.txt", [0.0, 0.1, 0.2])
    assert kitti.read_kitti(tmp_path / "p.txt", times_path=tmp_path / "t.txt").timestamps.tolist() == [0.0, 0.1, 0.2]
    kitti.write_kitti_times(tmp_path / "t2.txt", [0.0, 0.1])
    with pytest.raises(TrajectoryFileError, match="t2.txt: field 'time': 2 times for the 3 poses"):
        kitti.read_kitti(tmp_path / "p.txt", times_path=tmp_path / "t2.txt")


@pytest.mark.parametrize("fmt", sorted(TRAJECTORY_FORMATS))
def test_every_format_of_the_table_writes_what_it_reads(tmp_path: Path, fmt: str) -> None:
    """The format table's writer and reader of each registered format round-trip a map's poses
    (the file takes the table's extension; g2o's vertices are the poses)."""
    from deformap.testing.roads import road_pair

    m = road_pair(60.0).query
    spec = TRAJECTORY_FORMATS[fmt]
    path = tmp_path / f"poses.{spec.extension}"
    written = spec.write(path, m.poses, m, None)
    assert written[0] == path and path.is_file()
    times = path.with_suffix(".times.txt") if path.with_suffix(".times.txt").is_file() else None
    back = read_trajectory(path, fmt, None, times)
    np.testing.assert_allclose(back.poses[:, :2], m.poses[:, :2], atol=1e-5)
    assert angle_error(back.poses[:, 2], m.poses[:, 2]) < 1e-5
    assert format_names() == tuple(TRAJECTORY_FORMATS)
