"""Tests of the retrieval statistics that calibrate the appearance simulation."""

from __future__ import annotations

import numpy as np

from deformap.maps import Map
from deformap.odometry import exact_odometry
from deformap.experiment.calibration import calibration_report, nearest_references, retrieval_statistics


def _map(name: str, gt: np.ndarray, desc: np.ndarray) -> Map:
    odo, cov = exact_odometry(gt)
    return Map.from_odometry(name, odo, cov, desc, ground_truth=gt)


def _line(n: int, y: float = 0.0) -> np.ndarray:
    return np.column_stack([np.arange(n, dtype=float), np.full(n, y), np.zeros(n)])


def test_nearest_references_match_a_naive_search():
    rng = np.random.default_rng(0)
    q, r = rng.random((30, 8)).astype(np.float32), rng.random((50, 8)).astype(np.float32)
    idx, dist = nearest_references(q, r, 5)
    full = np.linalg.norm(q[:, None, :].astype(np.float64) - r[None, :, :], axis=2)
    np.testing.assert_array_equal(idx, np.argsort(full, axis=1)[:, :5])
    np.testing.assert_allclose(dist, np.sort(full, axis=1)[:, :5], rtol=1e-4, atol=1e-5)


def test_perfect_descriptors_give_full_precision_and_recall():
    rng = np.random.default_rng(1)
    desc = rng.random((100, 16)).astype(np.float32)
    stats = retrieval_statistics(_map("q", _line(100), desc), _map("r", _line(100), desc))
    assert stats.seed_precision == 1.0
    assert stats.recall_at_1 == 1.0
    assert stats.queries_with_counterpart == 100


def test_swapped_places_give_zero_precision_and_recall():
    # The reference images of the first and second half are swapped: every best match is 50 m off.
    rng = np.random.default_rng(2)
    desc = rng.random((100, 16)).astype(np.float32)
    swapped = np.concatenate([desc[50:], desc[:50]])
    stats = retrieval_statistics(_map("q", _line(100), desc), _map("r", _line(100), swapped))
    assert stats.seed_precision == 0.0
    assert stats.recall_at_1 == 0.0


def test_recall_counts_only_queries_with_a_counterpart():
    rng = np.random.default_rng(3)
    desc = rng.random((40, 16)).astype(np.float32)
    far = _map("q", _line(40, y=500.0), desc)
    stats = retrieval_statistics(far, _map("r", _line(40), desc))
    assert stats.queries_with_counterpart == 0
    assert stats.recall_at_1 is None
    assert stats.seed_precision == 0.0


def test_report_covers_every_ordered_pair():
    rng = np.random.default_rng(4)
    desc = rng.random((400, 8)).astype(np.float32)
    sessions = {n: _map(n, _line(400), desc + 0.01 * k) for k, n in enumerate(("a", "b", "c"))}
    rep = calibration_report(sessions, window_m=100.0, stride_m=100.0)
    assert sorted(rep["full"]) == ["a->b", "a->c", "b->a", "b->c", "c->a", "c->b"]
    assert rep["windows"]["a->b"]["windows"] == 4  # windows of 100 poses starting at 0, 100, 200, 300
    assert rep["summary"]["window_seed_precision"] == 1.0
    assert rep["summary"]["full_recall_at_1"] == 1.0


def _sessions(desc_a: np.ndarray, desc_b: np.ndarray) -> list:
    from deformap.experiment.sessions import Session

    gt = _line(desc_a.shape[0])
    return [Session(name="a", ground_truth=gt, season=0, descriptors=desc_a),
            Session(name="b", ground_truth=gt.copy(), season=1, descriptors=desc_b)]


def test_benchmark_task_report_on_identical_and_swapped_looks():
    from deformap.experiment.calibration import benchmark_task_report

    rng = np.random.default_rng(5)
    desc = rng.random((300, 160)).astype(np.float32)
    same = benchmark_task_report(_sessions(desc, desc.copy()))
    assert same["tasks"] == same["pairs_planned"] >= 2  # a->b and b->a at least
    assert same["hash_seed_precision"] == 1.0
    assert same["brute_force_seed_precision"] == 1.0
    assert same["recall_at_1"] == 1.0
    # Reference looks of the two halves swapped: every best match is 150 m off.
    swapped = benchmark_task_report(_sessions(desc, np.concatenate([desc[150:], desc[:150]])))
    assert swapped["hash_seed_precision"] == 0.0
    assert swapped["brute_force_seed_precision"] == 0.0
    assert swapped["recall_at_1"] == 0.0
    assert benchmark_task_report(_sessions(desc, desc.copy()), every=2)["tasks"] == (same["tasks"] + 1) // 2
