"""Executors behind --scheduler: the process pool, a Dask LocalCluster, the fallback without Dask,
and ``bench --run --scheduler local`` through the runner's executor seam."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from deformap.cli.app import main
from deformap import scheduling
from deformap.errors import InputError
from deformap.experiment.run import run_benchmark, task_file
from deformap.scheduling import check_scheduler, open_executor


def test_scheduler_names_and_bad_input():
    assert check_scheduler("processes") == "processes"
    assert check_scheduler("local") == "local"
    assert check_scheduler("tcp://10.0.0.2:8786") == "tcp://10.0.0.2:8786"
    with pytest.raises(InputError, match="--scheduler"):
        check_scheduler("cluster")
    with pytest.raises(InputError, match="--workers"):
        with open_executor("processes", -1):
            pass


def test_process_pool_runs_jobs():
    with open_executor("processes", 2) as executor:
        assert sorted(executor.map(abs, [-2, 1, -3])) == [1, 2, 3]


def test_one_job_beside_the_callers_own_work_gets_a_worker_process():
    # One job: this process runs it, unless the caller works on its own meanwhile (merge's joint
    # solve beside the ceiling's) and may use two or more workers; one worker is always inline.
    from concurrent.futures import ProcessPoolExecutor

    assert isinstance(scheduling.process_executor(2, 1), scheduling.InlineExecutor)
    assert isinstance(scheduling.process_executor(1, 3, beside=True), scheduling.InlineExecutor)
    pool = scheduling.process_executor(2, 1, beside=True)
    try:
        assert isinstance(pool, ProcessPoolExecutor)
        assert pool.submit(abs, -3).result() == 3
    finally:
        pool.shutdown()


def test_local_falls_back_to_processes_without_dask(monkeypatch):
    import deformap.scheduling as scheduling

    monkeypatch.setattr(scheduling, "dask_available", lambda: False)
    notes: list[str] = []
    with scheduling.open_executor("local", 1, notes.append) as executor:
        assert executor.submit(abs, -3).result() == 3
    assert notes and "falls back to the process pool" in notes[0]
    with pytest.raises(InputError, match="dask extra"):
        with scheduling.open_executor("tcp://127.0.0.1:1", 1):
            pass


@pytest.mark.slow
def test_bench_run_on_a_dask_local_cluster_matches_the_inline_run(circuit_bench: Path, tmp_path: Path):
    pytest.importorskip("distributed")
    inline, dask = tmp_path / "inline", tmp_path / "dask"
    shutil.copytree(circuit_bench, inline)
    shutil.copytree(circuit_bench, dask)
    run_benchmark(inline, jobs=1)
    with pytest.raises(SystemExit) as info:
        main(["bench", "--run", str(dask), "--scheduler", "local", "--jobs", "2"])
    assert info.value.code == 0
    ids = [t["id"] for t in json.loads((dask / "manifest.json").read_text())["tasks"]]
    for task_id in ids:
        a = json.loads(task_file(dask, task_id).read_text())["methods"]
        b = json.loads(task_file(inline, task_id).read_text())["methods"]
        assert {m: e["f_measure"] for m, e in a.items()} == {m: e["f_measure"] for m, e in b.items()}


class _ClosingClient:
    """Stands in for a Dask client: closing it logs through tornado's logger what a real client's
    loop logs when the futures it cancels fail in their callbacks."""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        import logging

        logging.getLogger("tornado.application").error("Exception in callback: FutureCancelledError")
        return False


def test_an_interrupt_closes_the_client_quietly_and_restores_the_loggers(capsys):
    import logging

    handler = logging.StreamHandler()  # writes to stderr, as logging's last resort does
    tornado = logging.getLogger("tornado.application")
    tornado.addHandler(handler)
    own_level = tornado.level
    tornado.setLevel(logging.ERROR)  # as Dask's logging config sets it: a parent's level does not override it
    levels = {name: logging.getLogger(name).level for name in (*scheduling.CLUSTER_LOGGERS, "tornado.application")}
    try:
        with scheduling.quiet_close_on_interrupt(_ClosingClient()):
            pass
        assert "FutureCancelledError" in capsys.readouterr().err  # no interrupt: nothing silenced
        with pytest.raises(KeyboardInterrupt):
            with scheduling.quiet_close_on_interrupt(_ClosingClient()):
                raise KeyboardInterrupt
        assert "FutureCancelledError" not in capsys.readouterr().err
        # Once the client has closed, the loggers are as they were.
        assert {name: logging.getLogger(name).level for name in levels} == levels
        tornado.error("Exception in callback: after the interrupt")
        assert "after the interrupt" in capsys.readouterr().err
    finally:
        tornado.removeHandler(handler)
        tornado.setLevel(own_level)


_CTRL_C_TO_ANOTHER_THREAD = """
import signal, sys, threading, time
from concurrent.futures import Future
from deformap.scheduling import wait_first

never = Future()  # a job whose worker was killed: it never finishes
idle = threading.Event()
other = threading.Thread(target=idle.wait, daemon=True)  # a client's event loop, say
other.start()
# Ctrl-C as the kernel may deliver it: to a thread that is not the main one.
for delay, action, args in ((0.3, signal.pthread_kill, (other.ident, signal.SIGINT)),
                            (10.0, never.set_result, (None,))):  # the test's own deadline
    timer = threading.Timer(delay, action, args)
    timer.daemon = True  # the process exits when the main thread does
    timer.start()
start = time.monotonic()
try:
    wait_first({never}, poll_s=0.1)
except KeyboardInterrupt:
    print(f"interrupted after {time.monotonic() - start:.1f} s")
    sys.exit(130)
print("not interrupted: the wait ended only when the future did")
sys.exit(1)
"""


def test_ctrl_c_that_reaches_another_thread_ends_a_wait_for_a_job_that_never_finishes():
    """The merge's real-cluster hang: with its only worker killed, a wait with no deadline kept
    the main thread asleep, and a Ctrl-C that the kernel gave another thread was never raised."""
    import subprocess
    import sys

    from deformap.testing.signals import interruptible

    run = subprocess.run([sys.executable, "-c", _CTRL_C_TO_ANOTHER_THREAD], capture_output=True, text=True,
                         timeout=60, preexec_fn=interruptible)
    assert run.returncode == 130, run.stdout + run.stderr
    assert float(run.stdout.split()[2]) < 5.0, run.stdout


def test_wait_first_returns_what_is_done_and_refuses_nothing_to_wait_for():
    from concurrent.futures import Future

    from deformap.scheduling import wait_first

    done, slow = Future(), Future()
    done.set_result(1)
    assert wait_first({done, slow}, poll_s=0.01) == ({done}, {slow})
    with pytest.raises(ValueError, match="no futures"):
        wait_first(set())
