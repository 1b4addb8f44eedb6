"""BLAS threads per process, so parallel runs never oversubscribe the cores.

OpenBLAS starts one thread per core in every process. Under ``bench --jobs N`` (or beside other
busy processes) N workers x all cores threads fight for the same cores, and BLAS calls of the
size deformap makes (PCA, descriptor distances, small Cholesky factors) get slower, not faster,
with more threads than cores (docs/rerank.md, "Threads"). Each worker therefore limits its BLAS
pool to its share of the cores with threadpoolctl.
"""

from __future__ import annotations

import os

from threadpoolctl import threadpool_limits


def threads_per_worker(workers: int, cores: int | None = None) -> int:
    """The BLAS threads each of ``workers`` processes may use: its share of the cores, at least 1."""
    cores = cores or os.cpu_count() or 1
    return max(1, cores // max(1, workers))


def limit_blas_threads(threads: int) -> None:
    """Limit this process's BLAS thread pools (OpenBLAS, MKL, BLIS) to ``threads`` from now on."""
    threadpool_limits(limits=max(1, int(threads)), user_api="blas")


def worker_initializer(threads: int) -> None:
    """``ProcessPoolExecutor`` initializer: a worker's BLAS pool gets ``threads`` threads."""
    limit_blas_threads(threads)
