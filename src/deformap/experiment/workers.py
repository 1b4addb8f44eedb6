"""Life of the runner's worker processes: what they ignore, when they exit, how they are stopped.

- Ctrl-C is the parent's to handle: a worker ignores SIGINT, so an interrupt never starts the
  worker's next queued task or races the parent's shutdown (the parent cancels the queue and
  stops the running workers itself, :func:`stop_workers`).
- A worker exits when its parent dies (SIGKILL of the main process included): a daemon thread
  watches the parent pid and ends the process when it changes (the orphan is re-parented).
- An exception raised in a worker reaches the parent as itself: deformap errors pickle with
  their class and message (:class:`deformap.errors.DeformapError`); any other exception that
  cannot be pickled is replaced by a ``RuntimeError`` naming its class and message
  (:func:`call_reporting_errors`), never a ``BrokenProcessPool`` naming nothing.
"""

from __future__ import annotations

import os
import pickle
import signal
import threading
import time
from collections.abc import Callable
from concurrent.futures import Executor, ProcessPoolExecutor
from typing import Any

PARENT_POLL_S = 0.5
"""Seconds between two checks of the parent pid in a worker."""


def _watch_parent(parent: int) -> None:
    while True:
        time.sleep(PARENT_POLL_S)
        if os.getppid() != parent:
            os._exit(1)  # the parent is gone: nobody will read this worker's results


def init_worker(threads: int, parent: int) -> None:
    """Process-pool initializer: BLAS threads (``deformap.threads``), SIGINT ignored, parent watch."""
    from deformap.threads import worker_initializer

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
            raise RuntimeError(f"{type(exc).__name__}: {exc}") from None
        raise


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
