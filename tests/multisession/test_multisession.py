"""Tests of the multi-session merge: pair planning, the pair job (the matcher and its verdict),
the joint graph, and whole merges through a Dask LocalCluster (with a worker killed mid-run and a
resume)."""

from __future__ import annotations

import json
import os
import signal
import threading
from pathlib import Path

import click
import gtsam
import numpy as np
import pytest

from deformap.geometry import se2
from deformap.cli.app import main
from deformap.config import Config
from deformap.io.map import read_map as load_map
from deformap.multisession.align import ate_m, merged_ate_m
from deformap.trajectory_error import align_se2
from deformap.multisession.joint import Link, solve_joint
from deformap.multisession.pairjob import compute_pair, read_pair_file
from deformap.retrieval.revisits import revisit_retrieval
from deformap.multisession.plan import PairJob, Session, file_digest, plan_pairs
from deformap.multisession.run import default_method, merge
from deformap.testing.sessions import merge_test_config, write_small_world

CONFIG = merge_test_config()


@pytest.fixture(scope="module")
def world_files(tmp_path_factory):
    return write_small_world(tmp_path_factory.mktemp("world"), sessions=3, seed=0)


def _session(path: Path) -> Session:
    m = load_map(path)
    return Session(name=m.name, path=str(path), digest=file_digest(path), poses=len(m))


def test_plan_every_ordered_pair_then_each_session_with_itself(tmp_path):
    sessions = [Session(n, f"/x/{n}.npz", n * 8, 10) for n in ("a", "b", "c")]
    jobs = plan_pairs(sessions, "naive", Config().to_dict(), tmp_path)
    assert [j.label for j in jobs] == ["a->b", "a->c", "b->a", "b->c", "c->a", "c->b", "a->a", "b->b", "c->c"]
    assert [j.is_self for j in jobs] == [False] * 6 + [True] * 3
    assert Path(jobs[0].out_file) == tmp_path.resolve() / "pairs" / "a__b.json"
    # The key follows content, method and config, not paths.
    moved = plan_pairs([Session(s.name, "/elsewhere", s.digest, 10) for s in sessions], "naive",
                       Config().to_dict(), tmp_path)
    assert [j.key for j in moved] == [j.key for j in jobs]
    other_config = plan_pairs(sessions, "naive", Config().replace(match_radius_m=5.0).to_dict(), tmp_path)
    other_map = plan_pairs([Session("a", "/x", "changed", 10), *sessions[1:]], "naive", Config().to_dict(), tmp_path)
    assert other_config[0].key != jobs[0].key
    assert other_map[0].key != jobs[0].key and other_map[3].key == jobs[3].key  # b->c does not read a


def test_ate_is_zero_for_a_rigid_motion_and_one_fit_moves_all_sessions():
    rng = np.random.default_rng(3)
    truth = np.column_stack([rng.uniform(-50, 50, (40, 2)), rng.uniform(-3, 3, 40)])
    motion = np.array([12.0, -7.5, 0.8])
    moved = se2.compose(motion, truth)
    np.testing.assert_allclose(align_se2(truth, moved), motion, atol=1e-9)
    assert ate_m(moved, truth) < 1e-9
    # Hand-checked: one session 1 m off on a straight line, fitted together with an exact one.
    line = np.column_stack([np.arange(10.0), np.zeros(10), np.zeros(10)])
    out = merged_ate_m({"a": line, "b": line + [0.0, 2.0, 0.0]}, {"a": line, "b": line})
    np.testing.assert_allclose([out["a"], out["b"]], [1.0, 1.0], atol=1e-9)


def test_revisit_retrieval_never_pairs_neighbours(world_files):
    m = load_map(world_files[0])
    result = revisit_retrieval(m, CONFIG)
    travel = se2.travel_distance(m.poses)
    assert result.pairs.shape[0] > 0
    assert (np.abs(travel[result.pairs[:, 0]] - travel[result.pairs[:, 1]]) > CONFIG.loop_travel_m).all()
    assert np.all(np.diff(result.distances) >= 0)
    np.testing.assert_array_equal(result.seeds, result.pairs[: CONFIG.retrieval.seeds])
    # The whole grid of L2 distances rides along (robust's guided augmentation reads it): every
    # neighbour infinite, every other pair its descriptor distance, C's pairs among them.
    near = np.abs(travel[:, None] - travel[None, :]) <= CONFIG.loop_travel_m
    grid = result.l2_grid
    assert grid is not None and np.isinf(grid[near]).all() and np.isfinite(grid[~near]).all()
    q, r = result.pairs[:, 0], result.pairs[:, 1]
    np.testing.assert_allclose(grid[q, r], result.distances, rtol=1e-4)
    np.testing.assert_allclose(grid[q, r], np.linalg.norm(m.descriptors[q] - m.descriptors[r], axis=1), rtol=1e-4)


def _pair(world_files, a: int, b: int, tmp_path: Path) -> dict:
    job = PairJob(_session(world_files[a]), _session(world_files[b]), default_method(), CONFIG.to_dict(),
                  str(tmp_path / "p.json"))
    return compute_pair(job)


def test_a_shared_street_is_accepted_and_a_look_alike_rejected(world_files, tmp_path):
    shared = _pair(world_files, 1, 2, tmp_path)   # t1 and t2 share 520 m of street (ground truth)
    assert shared["accepted"], shared["reason"]
    assert shared["reason"].startswith("match") and 0.5 <= shared["confidence"] <= 1.0
    assert shared["ground_truth"]["overlap_m"] > 300
    assert shared["overlap_m"][0] >= CONFIG.whole_session.min_overlap_m
    assert 0 < len(shared["loops"]) <= min(shared["consistent_loops"], CONFIG.merge.max_loops)
    # At least 95% of the loops lie within D in ground truth.
    assert shared["ground_truth"]["true_loops"] >= 0.95 * len(shared["loops"])
    # The transform places the query's own frame in the reference's: the loops' two poses, each in
    # its own dead reckoning, land within D of each other on this 500 m campus.
    q, r = load_map(world_files[1]), load_map(world_files[2])
    loops = np.asarray(shared["loops"], dtype=np.int64)
    placed = se2.compose(np.asarray(shared["transform"]), q.poses[loops[:, 0]])
    assert np.median(np.linalg.norm(placed[:, :2] - r.poses[loops[:, 1], :2], axis=1)) < CONFIG.match_radius_m
    apart = _pair(world_files, 0, 2, tmp_path)    # t0 and t2: 9 m in common, a crossing
    assert apart["ground_truth"]["overlap_m"] < 20
    assert not apart["accepted"] and apart["reason"].startswith("no match") and apart["loops"] == []


def test_the_pair_job_is_the_matcher_and_its_verdict(world_files, tmp_path):
    # Accepted exactly when match() says "match"; the loops are the rank-1 hypothesis's that its
    # merged map satisfies (the verdict's support field): pairs of C, within D and facing the same
    # way, its evidence and the loops grown along the aligned streets alike.
    from deformap.matching import match
    from deformap.methods.robust.verdict import facing_same_way, loop_heading_tolerance
    from deformap.hypotheses import pair_codes

    q, r = load_map(world_files[1]), load_map(world_files[2])
    outcome = match(q, r, default_method(), CONFIG)
    result = _pair(world_files, 1, 2, tmp_path)
    assert result["accepted"] == outcome.verdict.matched and result["reason"] == outcome.verdict.reason
    assert result["confidence"] == outcome.verdict.confidence
    assert result["consistent_loops"] == outcome.verdict.support.shape[0] >= outcome.verdict.evidence["support"]
    best = outcome.ranked[0]
    loops = np.asarray(result["loops"], dtype=np.int64)
    assert np.isin(pair_codes(loops, len(r)), pair_codes(best.constraints, len(r))).all()
    assert np.isin(pair_codes(loops, len(r)), pair_codes(outcome.retrieval.pairs, len(r))).all()
    gap = np.linalg.norm(best.merged_query[loops[:, 0], :2] - best.merged_reference[loops[:, 1], :2], axis=1)
    assert (gap <= CONFIG.match_radius_m).all()
    assert facing_same_way(best.merged_query, best.merged_reference, loops, loop_heading_tolerance(q, r, CONFIG)).all()
    assert result["retrieval"]["front_end"] == outcome.front_end == "sequence"


def test_a_merge_of_two_sessions_sharing_no_street_links_none(world_files, tmp_path):
    # t0 and t1 share no street (ground truth: no stretch within D facing the same way).
    payload = merge(world_files[:2], tmp_path / "m", config=CONFIG, workers=1, plots=False, all_pairs=True).payload
    cross = [p for p in payload["pairs"] if p["query"] != p["reference"]]
    assert len(cross) == 2 and all(p["ground_truth"]["shared_m"] == [0.0, 0.0] for p in cross)
    assert not any(p["accepted"] for p in cross)
    assert all(q == r for q, r in payload["accepted_pairs"])
    assert payload["joint"]["components"] == [["t0"], ["t1"]]
    assert payload["method"] == default_method()


def test_the_merge_runs_the_matchers_default_method_and_config():
    from deformap.cli.match import register as register_match
    from deformap.multisession.run import default_config

    group = click.Group()
    register_match(group)
    option = next(p for p in group.commands["match"].params if p.name == "method")
    assert default_method() == option.default == "robust"
    assert default_config() == Config()


@pytest.mark.parametrize("solver", ["gnc", "cycle-gate"])
def test_joint_graph_drops_the_loops_of_a_wrong_pair(world_files, tmp_path, solver):
    maps = [load_map(p) for p in world_files[1:]]
    good = _pair(world_files, 1, 2, tmp_path)
    loops = np.asarray(good["loops"], dtype=np.int64)
    link = Link(maps[0].name, maps[1].name, loops, np.asarray(good["transform"]))
    config = CONFIG.replace(merge={"joint_solver": solver})
    clean = solve_joint(maps, [link], config)
    # A wrong pair: the same query poses tied to reference poses 150 m further along.
    wrong_loops = loops[loops[:, 1] + 150 < len(maps[1])][:60].copy()
    wrong_loops[:, 1] += 150
    wrong = Link(maps[0].name, maps[1].name, wrong_loops, np.asarray(good["transform"]))
    robust = solve_joint(maps, [link, wrong], config)
    assert robust.details["solver"] == solver
    assert not robust.inlier[len(loops):].any()
    assert robust.inlier[: len(loops)].mean() > 0.9
    for m in maps:
        assert np.abs(robust.poses[m.name][:, :2] - clean.poses[m.name][:, :2]).max() < 0.5


def test_merge_cli_bad_input_exits_2(world_files, tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        main(["merge", str(world_files[0]), "-o", str(tmp_path / "m")])
    assert info.value.code == 2
    assert "at least two map files" in capsys.readouterr().err
    with pytest.raises(SystemExit) as info:
        main(["merge", *map(str, world_files), "-o", str(tmp_path / "m"), "--scheduler", "nowhere"])
    assert info.value.code == 2
    with pytest.raises(SystemExit) as info:
        main(["merge", *map(str, world_files), "-o", str(tmp_path / "m"), "--method", "nope"])
    assert info.value.code == 2


@pytest.mark.slow
def test_merge_on_a_local_cluster_survives_a_killed_worker_and_resumes(world_files, tmp_path):
    distributed = pytest.importorskip("distributed")
    out = tmp_path / "merged"
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, distributed.Client(cluster) as client:
        pids = client.run(os.getpid)
        finished: list[str] = []

        class Stop(Exception):
            pass

        def on_done(result: dict) -> None:
            finished.append(f"{result['query']}->{result['reference']}")
            # Kill one worker process mid-run, then stop the run as a user would.
            os.kill(next(iter(pids.values())), signal.SIGKILL)
            raise Stop

        with pytest.raises(Stop):
            merge(world_files, out, config=CONFIG, scheduler=cluster.scheduler_address, on_done=on_done, plots=False,
                  all_pairs=True)
        jobs = plan_pairs([_session(p) for p in world_files], default_method(), CONFIG.to_dict(), out)
        on_disk = {j.label: Path(j.out_file).read_bytes() for j in jobs if read_pair_file(j.out_file, j.key)}
        assert finished[0] in on_disk  # the pair that finished before the kill is on disk, complete

        summary = merge(world_files, out, config=CONFIG, scheduler=cluster.scheduler_address, resume=True,
                        all_pairs=True)
    assert sorted(summary.kept) == sorted(on_disk)
    assert sorted(summary.computed) == sorted(j.label for j in jobs if j.label not in on_disk)
    for j in jobs:
        if j.label in on_disk:
            assert Path(j.out_file).read_bytes() == on_disk[j.label]  # kept, not recomputed

    payload = json.loads((out / "merge.json").read_text())
    assert [s["name"] for s in payload["sessions"]] == ["t0", "t1", "t2"]
    assert len(payload["pairs"]) == 9 and {"query", "reference", "accepted", "score", "seconds"} <= set(payload["pairs"][0])
    assert ["t1", "t2"] in payload["accepted_pairs"] and ["t2", "t1"] in payload["accepted_pairs"]
    assert set(payload["ate_m"]) == {"t0", "t1", "t2"} and payload["config"] == CONFIG.to_dict()
    assert payload["all_pairs"] and payload["pairs_selected"] is None and payload["workers"] == 2
    for name in ("merged.npz", "merged.g2o", "merged.png", "session_graph.png", "trajectories/t0.tum"):
        assert (out / name).is_file()

    # The g2o graph re-optimises (the first vertex of each component fixed) to the merged poses
    # within 0.01 m.
    merged = np.load(out / "merged.npz")
    graph, initial = gtsam.readG2o(str(out / "merged.g2o"), False)
    names = merged["names"].tolist()
    for component in payload["joint"]["components"]:
        first = int(merged["offsets"][names.index(component[0])])
        graph.add(gtsam.PriorFactorPose2(first, initial.atPose2(first), gtsam.noiseModel.Isotropic.Sigma(3, 1e-6)))
    noisy = gtsam.Values()
    for key in initial.keys():
        p = initial.atPose2(key)
        noisy.insert(key, gtsam.Pose2(p.x() + 0.3, p.y() - 0.2, p.theta()))
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(500)
    params.setRelativeErrorTol(1e-12)
    params.setAbsoluteErrorTol(1e-12)
    solved = gtsam.LevenbergMarquardtOptimizer(graph, noisy, params).optimize()
    again = np.asarray(gtsam.utilities.extractPose2(solved))
    assert np.abs(again[:, :2] - merged["poses"][:, :2]).max() < 0.01
