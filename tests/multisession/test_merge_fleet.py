"""Tests of the merge at fleet scale: the fleet index's pair selection, the never-worse link
check, the like-for-like ATE, Ctrl-C, and (slow) a merge on a real Dask cluster of separate
``dask scheduler`` / ``dask worker`` processes with the worker killed mid-run and a resume."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from deformap.geometry import se2
from deformap.errors import InputError
from deformap.io.map import read_map
from deformap.multisession import fleet_index
from deformap.config import Config
from deformap.maps import Map
from deformap.multisession.ate import ATE_KEYS, ground_truth_loops, like_for_like_ate, shared_street_m, street_links
from deformap.multisession.fleet_index import FleetIndexParams, choose_pairs, nearest_places, offset_score, select_pairs
from deformap.testing.signals import interruptible
from deformap.multisession.joint import Link, solve_joint
from deformap.multisession.never_worse import NeverWorseParams, solve_never_worse
from deformap.multisession.pairjob import compute_pair
from deformap.multisession.plan import PairJob, Session, file_digest
from deformap.multisession.run import MergeInterrupted, default_method, merge
from deformap.testing.sessions import merge_test_config, write_small_world

CONFIG = merge_test_config()


@pytest.fixture(scope="module")
def world_files(tmp_path_factory):
    return write_small_world(tmp_path_factory.mktemp("world"), sessions=3, seed=0)


@pytest.fixture(scope="module")
def finished_merge(world_files, tmp_path_factory) -> Path:
    """The folder of one finished merge of ``world_files`` (one worker, no figures), made once
    for the tests that start from a finished run; each copies it (:func:`_copy_of`)."""
    out = tmp_path_factory.mktemp("finished") / "m"
    merge(world_files, out, config=CONFIG, workers=1, plots=False)
    return out


def _copy_of(finished: Path, tmp_path: Path) -> Path:
    out = tmp_path / "m"
    shutil.copytree(finished, out)
    return out


@pytest.fixture(scope="module")
def maps(world_files):
    return [read_map(p) for p in world_files]


def _session(path: Path) -> Session:
    m = read_map(path)
    return Session(name=m.name, path=str(path), digest=file_digest(path), poses=len(m))


def test_the_index_selects_the_pair_that_shares_a_street_with_either_backend(maps):
    # Ground truth: t1 and t2 share about 515 m of street, t0 shares none with either.
    assert shared_street_m(maps[1], maps[2], 10.0) > 400 and shared_street_m(maps[0], maps[1], 10.0) == 0.0
    with_numpy = select_pairs(maps, backend="numpy")
    assert with_numpy.selected == [("t1", "t2")]
    assert with_numpy.score("t1", "t2") > 1.5 * max(with_numpy.score("t0", "t1"), with_numpy.score("t0", "t2"))
    pytest.importorskip("faiss")
    with_faiss = select_pairs(maps, backend="faiss")
    assert with_faiss.backend == "faiss" and with_numpy.backend == "numpy"
    assert np.array_equal(with_faiss.votes, with_numpy.votes)  # the same exact search
    record = with_faiss.to_dict()
    assert record["pairs"] == [["t1", "t2"]] and record["params"] == FleetIndexParams().to_dict()


def test_the_index_without_faiss_falls_back_to_numpy_or_says_how_to_install_it(maps, monkeypatch):
    monkeypatch.setattr(fleet_index, "_faiss", lambda: None)
    q = np.random.default_rng(0).standard_normal((5, 4)).astype(np.float32)
    idx, used = nearest_places(q, q, 1)
    assert used == "numpy" and idx[:, 0].tolist() == [0, 1, 2, 3, 4]
    with pytest.raises(InputError, match="faiss.*'ann' extra"):
        nearest_places(q, q, 1, backend="faiss")
    with pytest.raises(InputError, match="stride_m"):
        FleetIndexParams(stride_m=0.0)


def test_offset_votes_count_a_street_once_and_chance_matches_spread():
    t = np.arange(0.0, 1000.0, 5.0)
    street = np.column_stack([t + 250.0, t + 251.0, t + 252.0])   # three matches per place, one offset
    assert offset_score(t, street, 200.0) == 40                     # 200 m of places, each voting once
    rng = np.random.default_rng(1)
    chance = rng.uniform(0.0, 1000.0, size=(t.size, 3))
    assert offset_score(t, chance, 200.0) < 12


def test_each_session_keeps_at_most_its_partners_above_the_floor():
    votes = np.array([[0, 60, 10, 30], [60, 0, 0, 0], [10, 0, 0, 45], [30, 0, 45, 0]])
    params = FleetIndexParams(min_score=50, extra_partners=0)
    # scores (both directions): 0-1 120, 2-3 90, 0-3 60, 0-2 20
    assert choose_pairs(votes, params) == [(0, 1), (0, 3), (2, 3)]
    assert choose_pairs(votes, FleetIndexParams(min_score=100, extra_partners=0)) == [(0, 1)]


def _good_and_contradicted_links(world_files, maps, tmp_path):
    """t1 -> t2 as the pair job finds it, and t2 -> t1 with a third of its loops tied 150 m off."""
    pair = [m for m in maps[1:]]
    good = compute_pair(PairJob(_session(world_files[1]), _session(world_files[2]), default_method(), CONFIG.to_dict(),
                                str(tmp_path / "p.json")))
    loops = np.asarray(good["loops"], dtype=np.int64)
    link = Link("t1", "t2", loops, np.asarray(good["transform"]))
    half = loops[: len(loops) // 2][:, ::-1].copy()
    bad = half.copy()
    bad[: len(bad) // 3, 1] = np.minimum(bad[: len(bad) // 3, 1] + 150, len(pair[0]) - 1)
    wrong = Link("t2", "t1", bad, se2.inverse(np.asarray(good["transform"])))
    return pair, link, wrong, len(bad) // 3


def test_never_worse_drops_a_stretch_the_core_map_contradicts(world_files, maps, tmp_path):
    pair, link, wrong, shifted = _good_and_contradicted_links(world_files, maps, tmp_path)
    solved = solve_never_worse(pair, [link, wrong], CONFIG)
    # The shifted loops are a stretch of their own; tested as one measurement against the map of
    # each link's main stretch, it fails the chi-square bound and goes; the link stays.
    dropped = [c for c in solved.stretches if not c.kept]
    assert solved.triggered and not solved.dropped
    assert [(c.query, c.reference, c.loops) for c in dropped] == [("t2", "t1", shifted)]
    assert dropped[0].chi2 > 11.34 and dropped[0].gap_m > 100.0
    assert all(c.chi2 <= 11.34 for c in solved.stretches if c.kept)
    kept = {(x.query, x.reference): x.loops for x in solved.links}
    assert np.array_equal(kept[("t2", "t1")], wrong.loops[shifted:])
    assert solved.rounds[0]["core"] is True
    clean = solve_joint(pair, [link, Link("t2", "t1", wrong.loops[shifted:], wrong.transform)], CONFIG)
    for m in pair:
        assert np.abs(solved.joint.poses[m.name][:, :2] - clean.poses[m.name][:, :2]).max() < 0.05


def test_never_worse_drops_a_link_the_others_contradict(world_files, maps, tmp_path):
    pair, link, wrong, _ = _good_and_contradicted_links(world_files, maps, tmp_path)
    # Without the stretch test, GNC drops the shifted loops and the link check drops the link.
    solved = solve_never_worse(pair, [link, wrong], CONFIG, NeverWorseParams(max_rejected=0.15, stretches=False))
    assert solved.triggered and [(d["query"], d["reference"]) for d in solved.dropped] == [("t2", "t1")]
    assert solved.dropped[0]["reason"].startswith("consistency")
    assert [(x.query, x.reference) for x in solved.links] == [("t1", "t2")]
    clean = solve_joint(pair, [link], CONFIG)
    for m in pair:
        assert np.abs(solved.joint.poses[m.name][:, :2] - clean.poses[m.name][:, :2]).max() < 1e-6
    off = solve_never_worse(pair, [link, wrong], CONFIG, NeverWorseParams(max_rejected=1.0, stretches=False))
    assert not off.triggered and len(off.links) == 2
    with pytest.raises(InputError, match="stretches"):
        NeverWorseParams(stretches=1)


def test_like_for_like_ate_of_an_unmerged_map_is_its_dead_reckoning(maps):
    joint = solve_joint(maps, [], CONFIG)
    ate, _seconds = like_for_like_ate(maps, joint, CONFIG)
    assert set(ate) == {"t0", "t1", "t2"}
    for m in maps:
        assert set(ate[m.name]) == set(ATE_KEYS)
        # Each session alone in its component: aligned alone and per component are one fit.
        assert ate[m.name]["after"] == pytest.approx(ate[m.name]["dead_reckoning"], abs=1e-3)
        assert ate[m.name]["after_component"] == pytest.approx(ate[m.name]["after"], abs=1e-3)
    # Ground-truth loops join true neighbours, and a session's own only across its revisits.
    own = ground_truth_loops(maps[1], maps[1], CONFIG.loop_travel_m)
    if len(own):
        assert (np.abs(own[:, 0] - own[:, 1]) > 50).all()
    cross = ground_truth_loops(maps[1], maps[2], CONFIG.loop_travel_m)
    assert len(cross) > 20
    d = np.linalg.norm(maps[1].ground_truth[cross[:, 0], :2] - maps[2].ground_truth[cross[:, 1], :2], axis=1)
    assert d.max() <= 5.0


def _street(name: str, poses: int) -> Map:
    """A map driving a straight street east at 1 m per pose, its ground truth its own poses."""
    step = np.tile([1.0, 0.0, 0.0], (poses - 1, 1))
    cov = np.tile(np.diag([0.01, 0.01, 1e-4]), (poses - 1, 1, 1))
    return Map.from_odometry(name, step, cov, np.zeros((poses, 4), dtype=np.float32), ground_truth=se2.integrate(step))


def test_the_street_ceiling_keeps_only_stretches_a_verdict_can_stand_on():
    # By hand, travel = pose index (1 m steps), gaps of at most 20 m join, 100 m decide:
    # a -> b: loops every 5 m over query 0-150 m (150 m: kept) and over 300-360 m (60 m: dropped);
    # a with itself: a revisit over 120 m of one pass and 40 m of the other (dropped: both
    # passes must reach 100 m), and one over 110 m of both (kept).
    a, b = _street("a", 400), _street("b", 400)
    config = Config()
    long_q = np.arange(0, 151, 5)
    short_q = np.arange(300, 361, 5)
    cross = Link("a", "b", np.column_stack([np.r_[long_q, short_q], np.r_[long_q, short_q - 200]]), np.zeros(3))
    lopsided = np.column_stack([np.arange(0, 121, 5), 200 + np.arange(0, 121, 5) // 3])
    even = np.column_stack([np.arange(0, 111, 5), 250 + np.arange(0, 111, 5)])
    kept = street_links([cross, Link("a", "a", lopsided, np.zeros(3)), Link("a", "a", even, np.zeros(3))],
                        [a, b], config)
    assert [(k.query, k.reference) for k in kept] == [("a", "b"), ("a", "a")]
    assert kept[0].loops[:, 0].tolist() == long_q.tolist()
    assert np.array_equal(kept[1].loops, even)


def test_ctrl_c_keeps_the_finished_pairs_and_names_resume(world_files, tmp_path):
    out = tmp_path / "m"

    def stop(_result: dict) -> None:
        raise KeyboardInterrupt

    with pytest.raises(MergeInterrupted) as info:
        merge(world_files, out, config=CONFIG, workers=1, on_done=stop, plots=False)
    message = str(info.value)
    assert "1 finished pair file(s) kept" in message and "--resume" in message and str(out) in message
    assert len(list((out / "pairs").glob("*.json"))) == 1


def _stop_at_the_joint_solve(line: str) -> None:
    """An ``on_note`` that raises Ctrl-C where the joint solve reports its first stage."""
    if line.startswith("joint solve") or line.startswith("never worse"):
        raise KeyboardInterrupt


def test_ctrl_c_in_the_joint_solve_keeps_every_pair_and_resumes_without_recomputing(world_files, tmp_path):
    # Ctrl-C once every pair job is done (raised where the joint solve reports its first stage):
    # the same one line as during the pairs, naming the stage, every pair file kept, and a resumed
    # merge computes no pair and finishes.
    out = tmp_path / "m"

    with pytest.raises(MergeInterrupted) as info:
        merge(world_files, out, config=CONFIG, workers=1, on_note=_stop_at_the_joint_solve, plots=False)
    jobs = len(list((out / "pairs").glob("*.json")))
    assert info.value.stage is not None and info.value.kept == jobs == info.value.computed
    message = str(info.value)
    assert message.startswith("during the joint solve") and f"{jobs} finished pair file(s) kept" in message
    assert message.endswith("--resume`") and not (out / "merge.json").exists()
    again = merge(world_files, out, config=CONFIG, workers=1, resume=True, plots=False)
    assert again.computed == [] and len(again.kept) == jobs
    assert (out / "merge.json").exists()


def test_an_interrupted_merge_leaves_no_merge_json_of_an_earlier_run_beside_its_files(world_files, finished_merge,
                                                                                       tmp_path):
    # A finished merge, then a second one into the same folder stopped after it wrote the merged
    # map, before its figures and merge.json: the first run's merge.json is gone (it vouched for
    # files this run has replaced), and a resumed merge writes it again.
    out = _copy_of(finished_merge, tmp_path)
    assert (out / "merge.json").exists()

    def stop_after_the_map(line: str) -> None:
        if line.startswith("drawing"):
            raise KeyboardInterrupt

    with pytest.raises(MergeInterrupted):
        merge(world_files, out, config=CONFIG, workers=1, resume=True, on_note=stop_after_the_map, plots=True)
    assert (out / "merged.npz").exists() and not (out / "merge.json").exists()
    assert merge(world_files, out, config=CONFIG, workers=1, resume=True, plots=False).computed == []
    assert (out / "merge.json").exists()


def test_the_ceiling_solved_on_a_worker_beside_the_joint_solve_is_the_one_solved_after_it(world_files, finished_merge,
                                                                                         tmp_path, monkeypatch):
    # One worker (no pool): the finished merge solved the ceiling after the joint solve, in its
    # own process. Resumed on two workers, the ceiling's solve goes to the pool while this process
    # solves the joint graph: the same numbers. When the joint solve ends with other components
    # than the ones the ceiling was submitted for, it is solved again for them: here the
    # submitted ones are made wrong.
    import deformap.multisession.run as run

    out = _copy_of(finished_merge, tmp_path)
    after = json.loads((out / "merge.json").read_text())
    notes: list[str] = []
    beside = merge(world_files, out, config=CONFIG, workers=2, resume=True, plots=False, on_note=notes.append).payload
    assert any("on a worker beside" in n for n in notes)
    assert after["joint"]["components"] == beside["joint"]["components"] != [[n] for n in ("t0", "t1", "t2")]
    assert after["ate_m"] == beside["ate_m"]
    notes.clear()
    monkeypatch.setattr(run, "linked_components", lambda names, links: [[n] for n in names])
    other = merge(world_files, out, config=CONFIG, workers=2, resume=True, plots=False, on_note=notes.append)
    assert any("changed the components" in n for n in notes)
    assert other.payload["ate_m"] == beside["ate_m"]


def test_a_ceiling_whose_worker_fails_is_solved_in_the_merges_process(world_files, finished_merge, tmp_path,
                                                                      monkeypatch):
    # The pool's worker cannot read the map files (a process forked from this one, so it has the
    # patched reader; the pair files are kept, so the ceiling is its only job): the merge says so
    # and solves the ceiling itself, with the same numbers.
    import multiprocessing

    import deformap.io.map as io_map

    out = _copy_of(finished_merge, tmp_path)
    first = json.loads((out / "merge.json").read_text())
    real = io_map.read_map

    def fails_in_a_worker(path, *args, **kwargs):
        if multiprocessing.parent_process() is not None:
            raise RuntimeError("this worker cannot read map files")
        return real(path, *args, **kwargs)

    monkeypatch.setattr(io_map, "read_map", fails_in_a_worker)
    notes: list[str] = []
    again = merge(world_files, out, config=CONFIG, workers=2, resume=True, plots=False, on_note=notes.append)
    assert any("its worker failed" in n and "cannot read map files" in n for n in notes)
    assert again.computed == [] and again.payload["ate_m"] == first["ate_m"]


def test_ctrl_c_in_the_joint_solve_stops_the_ceiling_on_its_worker(world_files, finished_merge, tmp_path):
    # The pair files kept: the pool's one job is the ceiling, submitted before the joint solve.
    out = _copy_of(finished_merge, tmp_path)

    with pytest.raises(MergeInterrupted) as info:
        merge(world_files, out, config=CONFIG, workers=2, resume=True, on_note=_stop_at_the_joint_solve, plots=False)
    assert str(info.value).startswith("during the joint solve") and not (out / "merge.json").exists()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _stop(process: subprocess.Popen) -> None:
    """End one process this test started and its own process group (it runs in a session of its
    own, so the group is only what it started): SIGTERM, then SIGKILL after 10 s; reaped."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(process.pid, sig)
        except ProcessLookupError:
            pass
        try:
            process.wait(timeout=10)
            break
        except subprocess.TimeoutExpired:
            continue


def _wait_for(predicate, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return
        time.sleep(0.2)
    raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}")


@pytest.mark.slow
def test_merge_on_a_real_cluster_survives_a_killed_worker_and_resumes(world_files, tmp_path):
    pytest.importorskip("distributed")
    dask = shutil.which("dask", path=str(Path(sys.executable).parent)) or shutil.which("dask")
    if dask is None:
        pytest.skip("the dask command is not installed")
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ, DASK_LOGGING__DISTRIBUTED="error", OPENBLAS_NUM_THREADS="1", PYTHONFAULTHANDLER="1")
    quiet = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, start_new_session=True)
    started: list[subprocess.Popen] = []

    def worker() -> subprocess.Popen:
        p = subprocess.Popen([dask, "worker", address, "--nworkers", "1", "--nthreads", "1", "--no-dashboard",
                              "--host", "127.0.0.1", "--death-timeout", "60"], **quiet)
        started.append(p)
        return p

    def workers_seen() -> int:
        from distributed import Client

        with Client(address, timeout="5s") as client:
            return len(client.scheduler_info()["workers"])

    out = tmp_path / "merged"
    cmd = [sys.executable, "-m", "deformap", "merge", *map(str, world_files), "-o", str(out),
           "--scheduler", address, "--no-plots"]
    try:
        started.append(subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                                         "--no-dashboard"], **quiet))
        first = worker()
        _wait_for(lambda: workers_seen() == 1, 60, "the worker to join the scheduler")
        run = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                               start_new_session=True, preexec_fn=interruptible)
        started.append(run)
        pairs = out / "pairs"
        _wait_for(lambda: pairs.is_dir() and any(pairs.glob("*.json")), 240, "the first pair file")
        # Kill the worker this test started: its process group (the nanny and the worker it spawned).
        os.killpg(first.pid, signal.SIGKILL)
        first.wait(timeout=10)
        on_disk = {p.name: p.read_bytes() for p in pairs.glob("*.json")}
        run.send_signal(signal.SIGINT)
        try:
            # It stops within seconds; 180 s for a loaded machine. It hung in some full suites, most
            # likely as scheduling.wait_first describes: the Ctrl-C went to another thread while the
            # main one slept in a wait with no deadline. What the merge printed, if it does not stop.
            _out, err = run.communicate(timeout=float(os.environ.get("CTRLC_WAIT_S", "180")))
        except subprocess.TimeoutExpired:
            run.send_signal(signal.SIGABRT)  # PYTHONFAULTHANDLER: every thread's stack to stderr
            try:
                run.wait(timeout=10)
            except subprocess.TimeoutExpired:
                pass
            _stop(run)
            _out, err = run.communicate()
            pytest.fail(f"the merge did not stop within 180 s of Ctrl-C; its stderr ends:\n{err[-30000:]}")
        assert run.returncode == 130, err
        # The progress lines, then one line about the interrupt; no traceback, no Dask logging.
        errors = [line for line in err.splitlines() if line.startswith("deformap: error")]
        assert len(errors) == 1 and "interrupted" in errors[0] and "kept" in errors[0], err
        assert errors[0].rstrip().endswith("--resume`"), err
        assert "Traceback" not in err and "distributed." not in err and "WARNING" not in err, err

        worker()
        _wait_for(lambda: workers_seen() == 1, 60, "a new worker")
        again = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, env=env, timeout=400)
        assert again.returncode == 0, again.stderr[-2000:]
        assert "setMaxIterations" not in again.stdout + again.stderr
    finally:
        for p in reversed(started):
            _stop(p)
    payload = json.loads((out / "merge.json").read_text())
    assert payload["workers"] == 1 and payload["pairs_selected"]["pairs"] == [["t1", "t2"]]
    assert payload["pairs_kept"] == len(on_disk) and payload["pairs_computed"] == 5 - len(on_disk)
    for name, data in on_disk.items():
        assert (out / "pairs" / name).read_bytes() == data  # kept, not recomputed
    assert ["t1", "t2"] in payload["accepted_pairs"]
    assert set(payload["ate_m"]["t1"]) == set(ATE_KEYS)
    decisions = payload["joint"]["loop_decisions"]
    assert len(decisions["rows"]) == payload["joint"]["loops"]
    assert sum(row[4] for row in decisions["rows"]) == payload["joint"]["inliers"]
