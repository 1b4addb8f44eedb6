"""BLAS threads per worker process."""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor

from threadpoolctl import threadpool_info

from deformap.threads import threads_per_worker, worker_initializer


def _blas_threads() -> list[int]:
    import numpy  # noqa: F401  (loads the BLAS pool)

    return [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]


def test_share_of_the_cores() -> None:
    assert threads_per_worker(2, cores=2) == 1
    assert threads_per_worker(1, cores=2) == 2
    assert threads_per_worker(3, cores=8) == 2
    assert threads_per_worker(16, cores=2) == 1  # never zero
    assert threads_per_worker(0, cores=4) == 4


def test_worker_pool_is_limited() -> None:
    with ProcessPoolExecutor(max_workers=1, initializer=worker_initializer, initargs=(1,)) as pool:
        threads = pool.submit(_blas_threads).result()
    assert threads and all(t == 1 for t in threads)
