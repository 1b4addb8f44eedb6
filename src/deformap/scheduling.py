"""The one executor factory for independent jobs (the benchmark's tasks, the merge's pairs): this
process, a local process pool or a Dask cluster, and the life of the pool's workers.

``open_executor(scheduler, workers, jobs)`` yields a :class:`concurrent.futures.Executor`
(:func:`process_executor` makes the first two for a caller that owns the pool's lifetime):

- ``"processes"``: :class:`InlineExecutor` (this process, in order) for one worker or one job,
  else a :class:`~concurrent.futures.ProcessPoolExecutor` of ``min(workers, jobs)`` processes,
  each with its share of the BLAS threads (:func:`init_worker`);
- ``"local"``: a ``dask.distributed.LocalCluster`` of ``workers`` single-threaded worker
  processes on this machine, and its client's executor (``Client.get_executor()``);
- anything else is the address of a running Dask scheduler (``tcp://host:8786``), whose workers
  must be able to import deformap and read the job's files.

Dask is the optional ``dask`` extra. Without it ``"local"`` falls back to the process pool and
says so through ``on_note``; an address without Dask is bad input. Jobs must be picklable
functions of picklable arguments that write their own results (the callers' jobs do).

Life of the pool's worker processes:

- Ctrl-C is the parent's to handle: a worker ignores SIGINT, so an interrupt never starts the
  worker's next queued task or races the parent's shutdown (the parent cancels the queue and
  stops the running workers itself, :func:`stop_workers`).
- A worker exits when its parent dies (SIGKILL of the main process included): a daemon thread
  watches the parent pid and ends the process when it changes (the orphan is re-parented).
- The parent never blocks on its futures without a deadline (:func:`wait_first`): Ctrl-C is a
  process-wide signal that the kernel may hand to any of the parent's threads (a Dask client's
  event loop, a progress bar's refresh), and then Python raises it in the main thread only when
  that thread next runs, so a wait with no deadline for a job that never finishes (its worker
  killed) would never see it.
- An exception raised in a worker reaches the parent as itself: deformap errors pickle with
  their class and message (:class:`deformap.errors.DeformapError`); any other exception that
  cannot be pickled is replaced by a ``RuntimeError`` naming its class and message
  (:func:`call_reporting_errors`), never a ``BrokenProcessPool`` naming nothing.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import signal
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Executor, Future, ProcessPoolExecutor, wait
from typing import Any

from deformap.errors import InputError
from deformap.threads import threads_per_worker, worker_initializer

PROCESSES = "processes"
LOCAL = "local"

PARENT_POLL_S = 0.5
"""Seconds between two checks of the parent pid in a worker."""

INTERRUPT_POLL_S = 0.5
"""Longest a wait for futures blocks the main thread before it runs again (and raises a Ctrl-C
that another thread received): :func:`wait_first`."""


def wait_first(pending: set[Future[Any]], poll_s: float = INTERRUPT_POLL_S) -> tuple[set[Future[Any]], set[Future[Any]]]:
    """``concurrent.futures.wait(pending, return_when=FIRST_COMPLETED)`` -- (done, not done), at
    least one done -- in waits of at most ``poll_s`` seconds, so that a Ctrl-C that reached another
    thread is raised here within ``poll_s`` (module docstring). ``pending`` must not be empty."""
    if not pending:
        raise ValueError("wait_first: no futures to wait for")
    while True:
        done, not_done = wait(pending, timeout=poll_s, return_when=FIRST_COMPLETED)
        if done:
            return done, not_done


def _watch_parent(parent: int) -> None:
    while True:
        time.sleep(PARENT_POLL_S)
        if os.getppid() != parent:
            os._exit(1)  # the parent is gone: nobody will read this worker's results


def init_worker(threads: int, parent: int) -> None:
    """Process-pool initializer: BLAS threads (``deformap.threads``), SIGINT ignored, parent watch."""
    worker_initializer(threads)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if os.getppid() != parent:  # the parent died before this worker started
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent,), name="deformap-parent-watch", daemon=True).start()


def call_reporting_errors(fn: Callable[[Any], Any], arg: Any) -> Any:
    """``fn(arg)``; an exception that would not survive pickling is re-raised as a picklable
    ``RuntimeError`` with the original class name and message."""
    try:
        return fn(arg)
    except Exception as exc:
        try:
            pickle.loads(pickle.dumps(exc))
        except Exception:
            message = f"{type(exc).__name__}: {exc}"
        else:
            raise
    # Raised outside the handler so that it carries no __context__: once dask.distributed is
    # imported, tblib's pickling support pickles an exception's context too, and the
    # unpicklable original would break the worker's reply again.
    raise RuntimeError(message)


def stop_workers(executor: Executor) -> None:
    """Cancel every queued task and stop the running ones (a process pool's workers are
    terminated; another executor only has its queue cancelled). Finished results are the caller's."""
    processes = dict(getattr(executor, "_processes", None) or {}) if isinstance(executor, ProcessPoolExecutor) else {}
    executor.shutdown(wait=False, cancel_futures=True)
    for process in processes.values():
        if process.is_alive():
            process.terminate()
    for process in processes.values():
        process.join(timeout=5)


class InlineExecutor(Executor):
    """An executor that runs each call in this process, at submission (one job, in order)."""

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future[Any]:
        future: Future[Any] = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # handed to the caller through the future, as a pool would
            future.set_exception(exc)
        return future


def process_executor(workers: int | None, jobs: int | None = None, beside: bool = False) -> Executor:
    """A process pool of ``workers`` processes (default: the machine's cores), at most one per
    job, each with its share of the BLAS threads and the worker life above (:func:`init_worker`);
    an :class:`InlineExecutor` for one worker or one job. The caller owns its lifetime.
    ``beside``: the caller works on its own while the jobs run (``merge``'s joint solve beside the
    ceiling's), so one job still gets a worker process when ``workers`` is two or more."""
    workers = workers or os.cpu_count() or 1
    if workers < 1:
        raise InputError(f"--workers / --jobs: must be at least 1, got {workers}")
    alone = workers <= 1
    if jobs is not None:
        workers = min(workers, jobs)
    if alone or (workers <= 1 and not beside):
        return InlineExecutor()
    # Each worker's BLAS pool gets its share of the cores (1 thread each on a 2-core machine under
    # 2 workers): otherwise every worker starts one thread per core and they oversubscribe.
    return ProcessPoolExecutor(max_workers=workers, initializer=init_worker,
                               initargs=(threads_per_worker(workers), os.getpid()))


def dask_available() -> bool:
    """Whether ``dask.distributed`` can be imported."""
    try:
        import distributed  # noqa: F401
    except ImportError:
        return False
    return True


def check_scheduler(scheduler: str) -> str:
    """``scheduler`` if it is ``processes``, ``local`` or a Dask address; else an InputError."""
    if scheduler in (PROCESSES, LOCAL):
        return scheduler
    if "://" in scheduler or ":" in scheduler:
        return scheduler
    raise InputError(f"--scheduler: expected 'processes', 'local' or a Dask scheduler address "
                     f"(e.g. tcp://host:8786), got {scheduler!r}")


def check_reachable(scheduler: str, timeout_s: float = 3.0) -> None:
    """For a Dask scheduler address (``processes`` and ``local`` pass), an :class:`InputError` in
    one line unless something accepts TCP connections at it (``tcp://host:port``, ``tls://host:port`` or ``host:port``): asked
    before any work, instead of the Dask client's 10 s wait and its own lines. Addresses of other
    transports (``inproc://``, ``ucx://``) are left to Dask."""
    import socket
    from urllib.parse import urlsplit

    address = check_scheduler(scheduler)
    if address in (PROCESSES, LOCAL):
        return
    scheme = address.split("://", 1)[0] if "://" in address else "tcp"
    if scheme not in ("tcp", "tls"):
        return
    try:
        parts = urlsplit(address if "://" in address else f"tcp://{address}")
        host, port = parts.hostname, parts.port
    except ValueError as exc:
        raise InputError(f"--scheduler {address}: not a host:port address ({exc})") from None
    if not host or port is None:
        raise InputError(f"--scheduler {address}: expected an address with a host and a port, e.g. tcp://host:8786")
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except OSError as exc:
        why = exc.strerror or type(exc).__name__
        raise InputError(f"--scheduler {address}: no Dask scheduler answers at {host}:{port} ({why}); "
                         "start one (dask scheduler) or use --scheduler local") from None


@contextlib.contextmanager
def open_executor(scheduler: str = PROCESSES, workers: int | None = None,
                  on_note: Callable[[str], None] | None = None, jobs: int | None = None,
                  beside: bool = False) -> Iterator[Executor]:
    """An executor for ``scheduler`` (module docstring), shut down on exit (a process pool's
    queue cancelled and its workers stopped when the block ends by Ctrl-C).

    Args:
        workers: worker processes for ``processes`` and ``local`` (default: the machine's cores);
            ignored for an address (the cluster has its own workers).
        on_note: called with a one-line message about a fallback.
        jobs: how many jobs will be submitted, when known (``processes`` starts no more workers).
        beside: this process works while the jobs run (:func:`process_executor`).
    """
    scheduler = check_scheduler(scheduler)
    workers = workers or os.cpu_count() or 1
    if workers < 1:
        raise InputError(f"--workers: must be at least 1, got {workers}")
    if scheduler != PROCESSES and not dask_available():
        if scheduler != LOCAL:
            raise InputError(f"--scheduler {scheduler}: connecting to a Dask scheduler needs the dask extra "
                             "(pip install \"deformap[dask]\")")
        if on_note is not None:
            on_note("dask is not installed (pip install \"deformap[dask]\"): --scheduler local falls back to the process pool")
        scheduler = PROCESSES
    if scheduler == PROCESSES:
        pool = process_executor(workers, jobs, beside)
        try:
            yield pool
        except KeyboardInterrupt:
            stop_workers(pool)
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)
        return
    from distributed import Client, LocalCluster

    if scheduler == LOCAL:
        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
                quiet_close_on_interrupt(Client(cluster)) as client:
            yield client.get_executor()
        return
    try:
        client = Client(scheduler, timeout="10s")
    except (OSError, TimeoutError) as exc:
        raise InputError(f"--scheduler {scheduler}: cannot connect to a Dask scheduler ({exc})") from None
    with quiet_close_on_interrupt(client):
        yield client.get_executor()


CLUSTER_LOGGERS = ("distributed", "tornado", "asyncio")
"""The loggers a Dask client's event loop writes to: ``distributed``'s own, and the callback
errors (``tornado.application``) and unretrieved task exceptions (``asyncio``) of its loop."""


@contextlib.contextmanager
def quiet_close_on_interrupt(client: Any) -> Iterator[Any]:
    """``with client`` (a Dask client, or any context manager), except that on Ctrl-C inside the
    block :data:`CLUSTER_LOGGERS` are silenced while the client closes: the futures it cancels
    then fail in its loop's callbacks (``FutureCancelledError`` tracebacks through tornado's
    logger), which is the interrupt the caller reports in one line, not an error. Their levels
    are restored once it has closed."""
    import logging

    saved: dict[str, int] = {}
    try:
        with client:
            try:
                yield client
            except KeyboardInterrupt:
                # The loggers under them too: Dask's logging config gives some their own level
                # (tornado.application: error), which a parent's level does not override.
                names = [n for n in list(logging.root.manager.loggerDict)
                         if any(n == top or n.startswith(top + ".") for top in CLUSTER_LOGGERS)]
                for name in {*CLUSTER_LOGGERS, *names}:
                    saved[name] = logging.getLogger(name).level
                    logging.getLogger(name).setLevel(logging.CRITICAL + 1)
                raise
    finally:
        for name, level in saved.items():
            logging.getLogger(name).setLevel(level)
