"""Executors for independent jobs: a local process pool or a Dask cluster, behind one function.

``open_executor(scheduler, workers)`` yields a :class:`concurrent.futures.Executor`:

- ``"processes"``: a :class:`~concurrent.futures.ProcessPoolExecutor` of ``workers`` processes;
- ``"local"``: a ``dask.distributed.LocalCluster`` of ``workers`` single-threaded worker
  processes on this machine, and its client's executor (``Client.get_executor()``);
- anything else is the address of a running Dask scheduler (``tcp://host:8786``), whose workers
  must be able to import deformap and read the job's files.

Dask is the optional ``dask`` extra. Without it ``"local"`` falls back to the process pool and
says so through ``on_note``; an address without Dask is bad input. Jobs must be picklable
functions of picklable arguments that write their own results (the callers' jobs do).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterator
from concurrent.futures import Executor, ProcessPoolExecutor

from deformap.errors import InputError
from deformap.threads import threads_per_worker, worker_initializer

PROCESSES = "processes"
LOCAL = "local"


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
                  on_note: Callable[[str], None] | None = None) -> Iterator[Executor]:
    """An executor for ``scheduler`` (module docstring), shut down on exit.

    Args:
        workers: worker processes for ``processes`` and ``local`` (default: the machine's cores);
            ignored for an address (the cluster has its own workers).
        on_note: called with a one-line message about a fallback.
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
        # Each worker's BLAS pool gets its share of the cores, as in the benchmark's default pool.
        with ProcessPoolExecutor(max_workers=workers, initializer=worker_initializer,
                                 initargs=(threads_per_worker(workers),)) as pool:
            yield pool
        return
    from distributed import Client, LocalCluster

    if scheduler == LOCAL:
        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
                Client(cluster) as client:
            yield client.get_executor()
        return
    try:
        client = Client(scheduler, timeout="10s")
    except (OSError, TimeoutError) as exc:
        raise InputError(f"--scheduler {scheduler}: cannot connect to a Dask scheduler ({exc})") from None
    with client:
        yield client.get_executor()
