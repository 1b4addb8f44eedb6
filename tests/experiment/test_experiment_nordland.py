"""The Nordland task builder, on a small stand-in archive (and on the real data when present)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from deformap.geometry import se2
from deformap.experiment.nordland import (
    DATA_FILE,
    END_FRAME,
    FIRST_FRAME,
    build_nordland,
    plan_windows,
    track_geometry,
)
from deformap.config import Config
from deformap.errors import InputError
from deformap.features.patchnorm import patchnorm_descriptors
from deformap.io.map import read_map
from deformap.experiment.sources import data_root

REAL = (data_root() or Path("no-shared-data")) / "nordland_64x32_summer_winter"


@pytest.fixture(scope="module")
def fake_data(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("nordland")
    rng = np.random.default_rng(0)
    n = END_FRAME + 14
    summer = rng.integers(0, 256, (n, 32, 64), dtype=np.uint8)
    winter = np.clip(summer.astype(int) // 2 + 60 + rng.integers(-20, 20, summer.shape), 0, 255).astype(np.uint8)
    np.savez(folder / DATA_FILE, summer=summer, winter=winter, frame=(10 * np.arange(1, n + 1)).astype(np.int32))
    return folder


@pytest.fixture(scope="module")
def built(fake_data: Path, tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[dict]]:
    out = tmp_path_factory.mktemp("bench")
    return out, build_nordland(out, Config(), 3, 1, fake_data)


def test_records_and_files(built: tuple[Path, list[dict]]) -> None:
    out, records = built
    assert len(records) == 10  # 5 sections x 1 pair x 2 scenarios
    assert [r["scenario"] for r in records].count("precise") == 5
    for r in records:
        assert r["query"] == f"maps/{r['id']}_query.npz" and (out / r["query"]).is_file()
        assert r["reference"] == f"maps/{r['id']}_reference.npz" and (out / r["reference"]).is_file()
        assert r["view_overlap_m"] > 0 and r["query_length_m"] > 0 and r["reference_length_m"] > 0
        q0, q1 = r["source"]["query_frames"]
        assert FIRST_FRAME <= q0 < q1 <= END_FRAME and 200 <= q1 - q0 <= 350
    json.dumps(records, allow_nan=False)  # the bench command writes them into its manifest


def test_ground_truth_shared_by_frame_and_descriptors(built: tuple[Path, list[dict]], fake_data: Path) -> None:
    out, records = built
    data = np.load(fake_data / DATA_FILE)
    r = records[0]
    q, ref = read_map(out / r["query"]), read_map(out / r["reference"])
    (q0, q1), (r0, r1) = r["source"]["query_frames"], r["source"]["reference_frames"]
    shared = np.arange(max(q0, r0), min(q1, r1))
    np.testing.assert_array_equal(q.ground_truth[shared - q0], ref.ground_truth[shared - r0])
    assert q.image_names[shared[0] - q0] == f"winter/images-{10 * (shared[0] + 1):05d}.png"
    assert ref.image_names[shared[0] - r0] == f"summer/images-{10 * (shared[0] + 1):05d}.png"
    np.testing.assert_allclose(q.descriptors, patchnorm_descriptors(data["winter"][q0:q1]), atol=1e-6)
    np.testing.assert_allclose(ref.descriptors, patchnorm_descriptors(data["summer"][r0:r1]), atol=1e-6)
    spacing = r["source"]["frame_spacing_m"]
    assert r["view_overlap_m"] == pytest.approx((len(shared) - 1) * spacing, rel=1e-6)


def test_scenarios_noise(built: tuple[Path, list[dict]]) -> None:
    out, records = built
    unc, pre = records[0], records[1]
    assert (unc["scenario"], pre["scenario"]) == ("uncertain", "precise")
    q_unc, q_pre = read_map(out / unc["query"]), read_map(out / pre["query"])
    np.testing.assert_array_equal(q_unc.odometry, q_pre.odometry)  # the same noisy query
    assert q_unc.drift_m() > 1.0
    ref_pre, ref_unc = read_map(out / pre["reference"]), read_map(out / unc["reference"])
    assert ref_pre.drift_m() < 1e-6 and ref_unc.drift_m() > 1.0


def test_same_seed_same_tasks(fake_data: Path, built: tuple[Path, list[dict]], tmp_path: Path) -> None:
    again = build_nordland(tmp_path, Config(), 3, 1, fake_data)
    assert again == built[1]
    np.testing.assert_array_equal(read_map(tmp_path / again[0]["query"]).poses,
                                  read_map(built[0] / again[0]["query"]).poses)


def test_track_is_smooth_and_loop_less() -> None:
    spacing = 6.0
    track = track_geometry(3576, spacing, np.random.default_rng(1))
    np.testing.assert_allclose(np.linalg.norm(np.diff(track[:, :2], axis=0), axis=1), spacing, rtol=1e-3)
    assert np.abs(track[:, 2]).max() <= 0.9
    curvature = np.abs(np.diff(track[:, 2])) / spacing
    assert curvature.max() < 1 / 250.0  # radius at least 250 m
    # within D = 10 m only a frame's direct neighbours: no revisit anywhere on the route
    pairs = cKDTree(track[:, :2]).query_pairs(10.0, output_type="ndarray")
    assert np.abs(pairs[:, 0] - pairs[:, 1]).max() == 1
    assert se2.travel_distance(track)[-1] == pytest.approx(3575 * spacing, rel=1e-3)


def test_windows_overlap_partially() -> None:
    for _, q0, q1, r0, r1 in plan_windows(4, np.random.default_rng(2)):
        shared = min(q1, r1) - max(q0, r0)
        assert 0.3 * (q1 - q0) - 1 <= shared <= 0.8 * (q1 - q0) + 1
        assert shared < r1 - r0  # the reference also covers frames the query does not


def test_bad_inputs(tmp_path: Path, fake_data: Path) -> None:
    with pytest.raises(InputError, match="not found"):
        build_nordland(tmp_path, Config(), 0, 1, tmp_path)
    with pytest.raises(InputError, match="pairs"):
        build_nordland(tmp_path, Config(), 0, 0, fake_data)
    with pytest.raises(InputError, match="nordland_frame_spacing_m"):
        build_nordland(tmp_path, Config().replace(extra={"nordland_frame_spacing_m": -1}), 0, 1, fake_data)


@pytest.mark.skipif(not (REAL / DATA_FILE).is_file(), reason="shared Nordland data not present")
def test_real_data_same_frame_looks_closer(tmp_path: Path) -> None:
    r = build_nordland(tmp_path, Config(), 0, 1, REAL)[0]
    q, ref = read_map(tmp_path / r["query"]), read_map(tmp_path / r["reference"])
    (q0, q1), (r0, r1) = r["source"]["query_frames"], r["source"]["reference_frames"]
    shared = np.arange(max(q0, r0), min(q1, r1))
    same = np.linalg.norm(q.descriptors[shared - q0] - ref.descriptors[shared - r0], axis=1)
    other = np.linalg.norm(q.descriptors[shared - q0] - ref.descriptors[::-1][: len(shared)], axis=1)
    assert same.mean() < other.mean()
