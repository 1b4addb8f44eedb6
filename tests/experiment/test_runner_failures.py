"""Issue 16, findings 2-4: the parallel runner names failures, moves its progress, stops on
Ctrl-C with exit 130 keeping every finished file, leaves no orphan workers, and resumes by content.

The interrupt and parent-death tests run ``deformap bench --run`` in a child process on the small
circuit benchmark with a test method that is instant for the first task and sleeps for the others,
so "the first task file exists" is the moment to signal, whatever the machine's speed."""

from __future__ import annotations

import json
import os
import pickle
import shutil
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from pathlib import Path

import pytest

from deformap.cli.app import main
from deformap.errors import ConfigError, InputError, MapFileError, MapValidationError, TrajectoryFileError
from deformap.experiment.run import run_benchmark, task_file
from deformap.experiment.runner import run_tasks
from deformap.testing.bench import CIRCUIT_CONFIG
from deformap.testing.failing import raise_map_error, raise_unpicklable

FAST = ("naive",)


def _copy(built: Path, tmp_path: Path) -> Path:
    target = tmp_path / "bench"
    shutil.copytree(built, target)
    return target


def _tasks(bench: Path) -> list[dict]:
    return json.loads((bench / "manifest.json").read_text())["tasks"]


def _run(argv: list[object], capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    capsys.readouterr()
    with pytest.raises(SystemExit) as info:
        main([str(a) for a in argv])
    return int(info.value.code), capsys.readouterr().err


# --- finding 2: worker errors reach the parent as themselves -------------------------------------

@pytest.mark.parametrize("error", [
    MapFileError("maps/a.npz", "poses", "row 3 is not finite"),
    TrajectoryFileError("poses.txt", 7, "qw", "not a number"),
    MapValidationError("odometry", "shape (3,) expected"),
    ConfigError("config field 'seeds': must be an integer"),
])
def test_deformap_errors_pickle_as_themselves(error: Exception) -> None:
    back = pickle.loads(pickle.dumps(error))
    assert type(back) is type(error) and str(back) == str(error) and back.__dict__ == error.__dict__


def test_a_worker_error_reaches_the_parent_with_class_and_message() -> None:
    with ProcessPoolExecutor(max_workers=1) as pool:
        with pytest.raises(MapFileError) as info:
            list(run_tasks(["t1"], pool, judge_fn=raise_map_error))
        assert str(info.value) == "maps/t1.npz: field 'descriptors': truncated archive"
        with pytest.raises(RuntimeError, match="Local: task t2 went wrong"):
            list(run_tasks(["t2"], pool, judge_fn=raise_unpicklable))


def test_a_corrupt_task_map_with_two_jobs_is_bad_input_naming_the_file(circuit_bench, tmp_path, capsys) -> None:
    bench = _copy(circuit_bench, tmp_path)
    bad = bench / _tasks(bench)[0]["query"]
    bad.write_bytes(bad.read_bytes()[:200])  # truncated
    code, err = _run(["bench", "--run", bench, "--jobs", "2"], capsys)
    line = err.strip().splitlines()[-1]
    assert code == 2, err
    assert str(bad) in line and "BrokenProcessPool" not in err and "Traceback" not in err


def test_report_over_a_truncated_task_file_names_it(circuit_bench, tmp_path, capsys) -> None:
    bench = _copy(circuit_bench, tmp_path)
    first = task_file(bench, _tasks(bench)[0]["id"])
    first.parent.mkdir(parents=True, exist_ok=True)
    first.write_text('{"id": "q", "methods": {')
    code, err = _run(["bench", "--report", bench], capsys)
    line = err.strip().splitlines()[-1]
    assert code == 2 and str(first) in line and "--resume" in line


# --- finding 3: progress, Ctrl-C, orphans -------------------------------------------------------

def test_results_are_handed_over_while_other_tasks_still_run() -> None:
    """Task 'b' finishes only after the consumer has received task 'a': a runner that waits for
    all tasks before handing results over would never finish 'b'."""
    got_a = threading.Event()

    def judge(task: str) -> dict:
        if task == "b" and not got_a.wait(timeout=30):
            raise AssertionError("no result was handed over while 'b' was running")
        return {"id": task}

    seen = []
    with ThreadPoolExecutor(max_workers=2) as pool:
        for result in run_tasks(["a", "b"], pool, in_flight=4, judge_fn=judge):
            seen.append(result["id"])
            got_a.set()
    assert seen == ["a", "b"]


CHILD = r'''
import os, signal, sys, time
# Ctrl-C as a terminal delivers it: a shell that starts jobs in the background (and so this
# test's own runner) may hand SIGINT down ignored, which Python then leaves ignored.
signal.signal(signal.SIGINT, signal.default_int_handler)
import deformap.methods as methods
from deformap.methods import get_method, register_method

first = os.environ["FIRST_REFERENCE"]

@register_method("sleepy", "naive, after a long sleep for every task but the first (test only)")
def sleepy(query, reference, retrieval, config):
    if reference.name != first:
        time.sleep(600)
    return get_method("naive").function(query, reference, retrieval, config)

methods.method_names = lambda: ("sleepy",)
from deformap.cli.app import main
main(["bench", "--run", sys.argv[1], "--jobs", "2"])
'''


def _start_child(bench: Path, tmp_path: Path) -> subprocess.Popen:
    script = tmp_path / "child.py"
    script.write_text(CHILD)
    first_reference = Path(_tasks(bench)[0]["reference"]).stem
    env = {**os.environ, "FIRST_REFERENCE": first_reference, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    return subprocess.Popen([sys.executable, str(script), str(bench)], env=env, stderr=subprocess.PIPE, text=True)


def _wait_for_first_file(bench: Path, child: subprocess.Popen, limit_s: float = 600.0) -> None:
    deadline = time.monotonic() + limit_s
    while not list((bench / "tasks").glob("*.json")):
        assert child.poll() is None, child.stderr.read() if child.stderr else ""
        assert time.monotonic() < deadline, "the first task never finished"
        time.sleep(0.2)


def _children(pid: int) -> list[int]:
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        pytest.skip("needs /proc children lists (Linux)")
    return [int(p) for p in text.split()]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie has exited; only its parent's wait is missing
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1][0] != "Z"
    except OSError:
        return False


def _reap(pids: list[int]) -> None:
    """Kill test workers still alive (only when the behaviour under test failed)."""
    for p in pids:
        if _alive(p):
            os.kill(p, signal.SIGKILL)


def _wait_gone(pids: list[int], limit_s: float = 60.0) -> list[int]:
    deadline = time.monotonic() + limit_s
    while time.monotonic() < deadline:
        left = [p for p in pids if _alive(p)]
        if not left:
            return []
        time.sleep(0.2)
    return [p for p in pids if _alive(p)]


@pytest.mark.slow
def test_ctrl_c_stops_queued_and_running_tasks_keeps_finished_files_and_exits_130(circuit_bench, tmp_path) -> None:
    bench = _copy(circuit_bench, tmp_path)
    child = _start_child(bench, tmp_path)
    workers: list[int] = []
    try:
        _wait_for_first_file(bench, child)
        workers = _children(child.pid)
        child.send_signal(signal.SIGINT)
        # the others sleep 600 s: an exit long before that means they were stopped, not awaited
        _, err = child.communicate(timeout=300)
    finally:
        if child.poll() is None:
            child.kill()
        left = _wait_gone(workers, limit_s=30)
        _reap(left)
    assert child.returncode == 130, err
    last = err.strip().splitlines()[-1]
    assert last.startswith("deformap: error: interrupted") and f"deformap bench --run {bench} --resume" in last
    files = sorted((bench / "tasks").glob("*.json"))
    assert [f.stem for f in files] == [_tasks(bench)[0]["id"]]  # the finished task kept, nothing else started
    assert json.loads(files[0].read_text())["methods"]["sleepy"]
    assert not [p.name for p in (bench / "tasks").iterdir() if p.name.endswith(".tmp")]
    assert left == [], "workers outlived the interrupted run"


@pytest.mark.slow
def test_workers_exit_when_their_parent_is_killed(circuit_bench, tmp_path) -> None:
    bench = _copy(circuit_bench, tmp_path)
    child = _start_child(bench, tmp_path)
    workers: list[int] = []
    try:
        _wait_for_first_file(bench, child)
        workers = [p for p in _children(child.pid) if _alive(p)]
        assert workers, "expected worker processes"
        child.kill()
        child.wait(timeout=30)
        left = _wait_gone(workers)
        assert left == [], "workers outlived their parent"
    finally:
        if child.poll() is None:
            child.kill()
        _reap(workers)


# --- finding 4: resume is keyed on content ------------------------------------------------------

def _build(out: Path, seed: int) -> None:
    from deformap.experiment import build as build_mod
    from deformap.experiment.build import BuildParams, build_benchmark
    from deformap.experiment.sessions import Session
    from deformap.experiment.sources import LoadedSessions, register_data_source, unregister_data_source
    from deformap.testing.bench import circuit_poses, grid_appearance

    rect = [(0, 0), (100, 0), (100, 50), (0, 50)]
    sessions = [Session("a", circuit_poses(rect, laps=1.5), season=0),
                Session("b", circuit_poses(rect, laps=1.2, start_m=50.0), season=1)]
    mp = pytest.MonkeyPatch()
    mp.setattr(build_mod, "simulated_appearance", lambda s: grid_appearance(seed=s))
    register_data_source("circuit-seeded", "two sessions round a rectangle (test only)")(
        lambda request: LoadedSessions(sessions))
    try:
        build_benchmark(out, data="circuit-seeded", config=CIRCUIT_CONFIG,
                        params=BuildParams(pairs=1, stride_m=50.0, min_length_m=100.0, max_length_m=200.0), seed=seed)
    finally:
        mp.undo()
        unregister_data_source("circuit-seeded")


def test_a_rebuild_with_another_seed_recomputes_every_task(tmp_path) -> None:
    bench = tmp_path / "bench"
    _build(bench, seed=1)
    ids = [t["id"] for t in _tasks(bench)]
    assert all(len(t["query_sha256"]) == 64 and len(t["reference_sha256"]) == 64 for t in _tasks(bench))
    assert sorted(run_benchmark(bench, jobs=1, methods=FAST).computed) == sorted(ids)
    assert run_benchmark(bench, jobs=1, resume=True, methods=FAST).computed == []  # unchanged: all kept
    _build(bench, seed=2)  # same folder, same task ids, other maps
    assert [t["id"] for t in _tasks(bench)] == ids
    again = run_benchmark(bench, jobs=1, resume=True, methods=FAST)
    assert sorted(again.computed) == sorted(ids) and again.skipped == []
    assert {json.loads(task_file(bench, i).read_text())["seed"] for i in ids} == {2}


def test_a_map_replaced_after_the_build_is_named(circuit_bench, tmp_path, capsys) -> None:
    from deformap.io.map import read_map, write_map

    bench = _copy(circuit_bench, tmp_path)
    task = _tasks(bench)[0]
    m = read_map(bench / task["reference"])
    write_map(bench / task["reference"], m.replace(descriptors=m.descriptors[::-1].copy()))
    with pytest.raises(InputError, match="reference_sha256"):
        run_benchmark(bench, jobs=1, methods=FAST)
    code, err = _run(["bench", "--run", bench, "--jobs", "1"], capsys)
    assert code == 2 and str(bench / task["reference"]) in err.strip().splitlines()[-1]
