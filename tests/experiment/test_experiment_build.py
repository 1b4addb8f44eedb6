"""The benchmark builder: task maps, scenarios, manifest, byte-identical rebuilds."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from deformap.geometry import se2
from deformap.experiment import build as build_mod
from deformap.experiment.build import BuildParams, build_benchmark, build_tasks, plan_pairs
from deformap.experiment.sessions import Session
from deformap.config import Config
from deformap.errors import ConfigError, InputError
from deformap.io.map import read_map
from deformap.testing.bench import circuit_poses, grid_appearance
from deformap.experiment.sources import data_root

RECT = [(0, 0), (100, 0), (100, 50), (0, 50)]
PARAMS = BuildParams(pairs=2, stride_m=50.0, min_length_m=100.0, max_length_m=250.0)


def small_sessions() -> list[Session]:
    """Two sessions driving the same rectangle the same way, one driving it the other way."""
    return [
        Session("a", circuit_poses(RECT, laps=1.5), season=0),
        Session("b", circuit_poses(RECT, laps=1.2, start_m=50.0), season=1),
        Session("c", circuit_poses(RECT, laps=1.0, reverse=True), season=2),
    ]


def test_plan_pairs_only_pairs_sessions_that_see_each_other() -> None:
    planned, segments = plan_pairs(small_sessions(), Config(), PARAMS)
    assert {(p.query_session, p.reference_session) for p in planned} == {("a", "b"), ("b", "a")}
    assert len(planned) == 4
    assert all(p.view_overlap_m > 0 for p in planned)
    assert all(segments[n].shape[0] > 0 for n in "abc")
    overlaps = [p.view_overlap_m for p in planned if p.query_session == "a"]
    assert overlaps == sorted(overlaps, reverse=True)


def test_task_maps_and_scenarios(tmp_path: Path) -> None:
    config = Config()
    records, summary = build_tasks(tmp_path, small_sessions(), config, PARAMS, seed=3, describe=grid_appearance())
    assert len(records) == 8  # 4 pairs x 2 scenarios
    assert [s["poses"] for s in summary["sessions"]] == [450, 360, 300]
    assert {(p["query"], p["reference"], p["tasks"]) for p in summary["session_pairs"]} == {("a", "b", 2), ("b", "a", 2)}
    unc, pre = records[0], records[1]
    assert (unc["scenario"], pre["scenario"]) == ("uncertain", "precise")
    assert unc["query"] == pre["query"] == f"maps/{unc['pair']}_query.npz"
    query = read_map(tmp_path / unc["query"])
    ref_u = read_map(tmp_path / unc["reference"])
    ref_p = read_map(tmp_path / pre["reference"])
    session = {s.name: s for s in small_sessions()}[unc["query_session"]]
    start, stop = unc["query_range"]
    np.testing.assert_allclose(query.ground_truth, session.ground_truth[start:stop])
    np.testing.assert_allclose(query.poses[0], [0.0, 0.0, 0.0])  # own frame
    # precise reference: its estimate is the ground truth seen from its first pose
    np.testing.assert_allclose(ref_p.poses, se2.compose(se2.inverse(ref_p.ground_truth[0]), ref_p.ground_truth), atol=1e-9)
    # uncertain reference: same places and descriptors, noisy odometry that drifts
    np.testing.assert_array_equal(ref_u.descriptors, ref_p.descriptors)
    np.testing.assert_array_equal(ref_u.ground_truth, ref_p.ground_truth)
    assert ref_u.drift_m() > 0.05 and ref_p.drift_m() < 1e-6
    assert query.drift_m() > 0.05
    seasons = {s.name: s.season for s in small_sessions()}
    assert query.metadata["season"] == seasons[unc["query_session"]]
    assert ref_u.metadata["season"] == seasons[unc["reference_session"]]


@pytest.fixture()
def rectangles() -> Iterator[str]:
    """A data source registered for one test: the three small rectangle sessions."""
    from deformap.experiment.sources import LoadedSessions, register_data_source, unregister_data_source

    register_data_source("rectangles", "three sessions round a 100 m x 50 m rectangle (test only)")(
        lambda request: LoadedSessions(small_sessions()))
    try:
        yield "rectangles"
    finally:
        unregister_data_source("rectangles")


def test_build_manifest_and_identical_rebuild(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, rectangles: str) -> None:
    monkeypatch.setattr(build_mod, "simulated_appearance", lambda seed: grid_appearance(seed=seed))
    m1 = build_benchmark(tmp_path / "one", data=rectangles, params=PARAMS, seed=5)
    build_benchmark(tmp_path / "two", data=rectangles, params=PARAMS, seed=5)
    manifest = json.loads((tmp_path / "one" / "manifest.json").read_text())
    assert manifest["seed"] == 5 and manifest["data"] == rectangles and manifest["source"] == {"name": rectangles}
    assert manifest["config"] == Config().to_dict() and manifest["build"]["pairs"] == 2
    assert manifest == m1
    for t in manifest["tasks"]:
        assert {"id", "query", "reference", "scenario", "view_overlap_m"} <= set(t)
        assert (tmp_path / "one" / t["reference"]).is_file()
    files = sorted(p.relative_to(tmp_path / "one") for p in (tmp_path / "one").rglob("*") if p.is_file())
    assert len(files) == 1 + 3 * 4
    for rel in files:
        assert (tmp_path / "one" / rel).read_bytes() == (tmp_path / "two" / rel).read_bytes(), rel
    build_benchmark(tmp_path / "three", data=rectangles, params=PARAMS, seed=6)
    assert (tmp_path / "three" / files[1]).read_bytes() != (tmp_path / "one" / files[1]).read_bytes()


def test_bad_inputs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(ConfigError):
        BuildParams(pairs=0)
    with pytest.raises(InputError, match="unknown --data 'mars'; choose one of synthetic, nclt-gps, kitti"):
        build_benchmark(tmp_path, data="mars")
    with pytest.raises(InputError, match="--descriptors: the kitti data source takes no descriptor files"):
        build_benchmark(tmp_path, data="kitti", descriptor_dir=tmp_path)
    with pytest.raises(InputError, match="no manifest"):
        build_mod.load_manifest(tmp_path / "nothing")


DATA = data_root() or Path("no-shared-data")


@pytest.mark.skipif(not (DATA / "kitti_odometry_poses" / "poses").is_dir(), reason="shared KITTI poses absent")
def test_kitti_benchmark_pairs_passes_of_one_drive(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(build_mod, "simulated_appearance", lambda seed: grid_appearance(seed=seed))
    manifest = build_benchmark(tmp_path, data="kitti", params=BuildParams(pairs=2), seed=0,
                               data_dir=DATA / "kitti_odometry_poses")
    tasks = manifest["tasks"]
    assert {t["query_session"] for t in tasks} <= {"kitti00", "kitti02", "kitti05", "kitti06", "kitti09"}
    assert all(t["query_session"] == t["reference_session"] for t in tasks)
    # different passes: the two index ranges are disjoint (travel gap > loop_travel_m)
    assert all(t["query_range"][1] <= t["reference_range"][0] or t["reference_range"][1] <= t["query_range"][0]
               for t in tasks)
    assert all(t["view_overlap_m"] > 0 for t in tasks)
    query = read_map(tmp_path / tasks[0]["query"])
    reference = read_map(tmp_path / tasks[0]["reference"])
    assert query.metadata["season"] != reference.metadata["season"]


@pytest.mark.skipif(not (DATA / "nclt_gps_2012-01-08" / "gps.csv").is_file(), reason="shared NCLT GPS log absent")
def test_nclt_gps_benchmark_pairs_time_windows(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(build_mod, "simulated_appearance", lambda seed: grid_appearance(seed=seed))
    manifest = build_benchmark(tmp_path, data="nclt-gps", params=BuildParams(pairs=1), seed=0,
                               data_dir=DATA / "nclt_gps_2012-01-08")
    assert [s["name"] for s in manifest["sessions"]] == ["w0", "w1", "w2", "w3"]
    assert manifest["source"]["gps"]["dropped"]["jump"] > 0
    tasks = manifest["tasks"]
    assert len(tasks) >= 8 and all(t["query_session"] != t["reference_session"] for t in tasks)


def test_cli_bench_usage_errors(tmp_path: Path) -> None:
    from deformap.cli.app import main

    with pytest.raises(SystemExit) as info:
        main(["bench"])
    assert info.value.code == 2
    with pytest.raises(SystemExit) as info:
        main(["bench", "--build", str(tmp_path / "b"), "--data", "kitti", "--data-dir", str(tmp_path / "none")])
    assert info.value.code == 2


def test_data_folder_from_the_option_the_environment_or_the_checkout(tmp_path: Path,
                                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    from deformap.experiment import sources

    kitti = sources.get_data_source("kitti")
    assert sources.source_folder(kitti, tmp_path / "mine") == tmp_path / "mine"
    assert sources.source_folder(sources.get_data_source("synthetic")) is None
    monkeypatch.setenv(sources.DATA_DIR_ENV, str(tmp_path / "data"))
    assert sources.source_folder(kitti) == tmp_path / "data" / "kitti_odometry_poses"
    monkeypatch.delenv(sources.DATA_DIR_ENV)
    monkeypatch.setattr(sources, "checkout_data_dir", lambda: tmp_path / "shared")
    assert sources.source_folder(kitti) == tmp_path / "shared" / "kitti_odometry_poses"
    monkeypatch.setattr(sources, "checkout_data_dir", lambda: None)
    with pytest.raises(InputError, match="--data-dir DIR .*DEFORMAP_DATA_DIR"):
        sources.source_folder(kitti)
