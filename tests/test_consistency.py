"""The PCM pairwise test: hand-checked cycles on a straight road, the covariance against brute-force
Jacobian compounding with gtsam, and the consistency matrix."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from scipy.stats import chi2

from deformap import consistency
from deformap.geometry import se2
from deformap.config import Config
from deformap.errors import ConfigError
from deformap.maps import Map

SIGMA_X = 0.01  # m per 1 m step


def _road(n: int, sigma_theta: float = 0.01) -> Map:
    """n poses 1 m apart along +x, odometry exact, covariance diag(σx², σx², σθ²) per step."""
    odo = np.tile([1.0, 0.0, 0.0], (n - 1, 1))
    cov = np.tile(np.diag([SIGMA_X**2, SIGMA_X**2, sigma_theta**2]), (n - 1, 1, 1))
    return Map.from_odometry("road", odo, cov, np.zeros((n, 4), dtype=np.float32))


def test_consistent_pairs_on_one_road_pass() -> None:
    road = _road(100)
    config = Config()
    d2 = consistency.pairwise_mahalanobis_sq(road, road, [[10, 10], [5, 7]], [[50, 50], [80, 82]], config)
    np.testing.assert_allclose(d2, 0.0, atol=1e-12)  # both cycles close exactly
    assert consistency.consistency_matrix(road, road, [[10, 10], [50, 50]], config).all()


def test_shifted_pair_fails_with_the_hand_computed_norm() -> None:
    # (10, 10) and (50, 60): query 10 -> 50 is +40 m, reference 60 -> 10 is -50 m, so the cycle is
    # a pure -10 m along x. Along a straight road x decouples from (y, θ) (the adjoint of a pure
    # x-translation only mixes θ into y), so var(x) = 2 loops · 1 m² + (40 + 50) steps · σx².
    road = _road(100)
    config = Config().replace(loop_sigma_xy_m=1.0)  # the hand sum below takes 1 m loops
    errors, cov = consistency.cycle_errors(road, road, [[10, 10]], [[50, 60]], config)
    np.testing.assert_allclose(errors[0], [-10.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(cov[0, 0, 0], 2.0 + 90 * SIGMA_X**2)
    np.testing.assert_allclose(cov[0, 0, 1:], 0.0, atol=1e-12)
    d2 = consistency.pairwise_mahalanobis_sq(road, road, [[10, 10]], [[50, 60]], config)
    np.testing.assert_allclose(d2, [100.0 / (2.0 + 90 * SIGMA_X**2)])
    assert d2[0] > consistency.threshold(config)
    matrix = consistency.consistency_matrix(road, road, [[10, 10], [50, 60]], config)
    np.testing.assert_array_equal(matrix, [[True, False], [False, True]])


def test_lateral_variance_grows_with_heading_noise_along_the_chain() -> None:
    # Straight road; query chain 0 -> n, reference chain of length 0, so the cycle ends n metres
    # ahead of q1. Lateral (y) variance in the frame of q1: n σy² from the steps, σθ² k² for the
    # heading noise at pose k seen k metres away (k = 1..n), and each loop's σ_xy² plus its heading
    # seen n metres away (both loops sit at the cycle's far end): 2 (σ_xy,loop² + n² σθ,loop²).
    n, s_th = 20, 0.01
    road = _road(40, sigma_theta=s_th)
    config = Config().replace(loop_sigma_xy_m=1.0, loop_sigma_theta_rad=0.5)
    errors, cov = consistency.cycle_errors(road, road, [[0, 30]], [[n, 30]], config)
    np.testing.assert_allclose(errors[0], [n, 0.0, 0.0], atol=1e-12)
    expected = n * SIGMA_X**2 + s_th**2 * sum(k**2 for k in range(1, n + 1)) + 2 * (1.0 + n**2 * 0.5**2)
    np.testing.assert_allclose(cov[0, 1, 1], expected)


def _curvy_map(rng: np.random.Generator, n: int) -> Map:
    odo = np.column_stack([rng.uniform(0.5, 2.0, n - 1), rng.normal(0, 0.2, n - 1), rng.normal(0, 0.3, n - 1)])
    factors = rng.normal(0, 0.05, (n - 1, 3, 3))
    cov = factors @ np.swapaxes(factors, 1, 2) + np.diag([1e-4, 1e-4, 1e-5])  # full, positive definite
    return Map.from_odometry("curvy", odo, cov, np.zeros((n, 4), dtype=np.float32))


def _brute_force_cycle_covariance(query: Map, reference: Map, a: tuple[int, int], b: tuple[int, int],
                                  config: Config) -> tuple[np.ndarray, np.ndarray]:
    """Compound the cycle with gtsam from every step's perturbation and take numerical Jacobians.

    Perturbation convention: step i measured as ``u_i ⊕ Exp(ε_i)``, loops as ``Exp(l)``; the cycle
    error is the left perturbation ``Log(C(ε) ⊕ C̄⁻¹)`` in the frame of q1.
    """
    (q1, r1), (q2, r2) = a, b
    loop = consistency.loop_covariance(config)
    blocks: list[tuple[str, int, np.ndarray]] = [("q", i, query.odometry_cov[i]) for i in range(len(query) - 1)]
    blocks += [("r", i, reference.odometry_cov[i]) for i in range(len(reference) - 1)]
    blocks += [("l2", 0, loop), ("l1", 0, loop)]

    def chain(m: Map, which: str, start: int, end: int, eps: dict) -> gtsam.Pose2:
        pose = gtsam.Pose2()
        lo, hi = min(start, end), max(start, end)
        for i in range(lo, hi):
            step = gtsam.Pose2(*m.odometry[i]).compose(gtsam.Pose2.Expmap(eps.get((which, i), np.zeros(3))))
            pose = pose.compose(step)
        return pose if start <= end else pose.inverse()

    def cycle(eps: dict) -> gtsam.Pose2:
        a_chain = chain(query, "q", q1, q2, eps)
        b_chain = chain(reference, "r", r2, r1, eps)
        l2 = gtsam.Pose2.Expmap(eps.get(("l2", 0), np.zeros(3)))
        l1 = gtsam.Pose2.Expmap(eps.get(("l1", 0), np.zeros(3)))
        return a_chain.compose(l2).compose(b_chain).compose(l1)

    nominal = cycle({})
    h = 1e-6
    jac, cov_blocks = [], []
    for which, i, c in blocks:
        cols = []
        for k in range(3):
            d = np.zeros(3)
            d[k] = h
            plus = gtsam.Pose2.Logmap(cycle({(which, i): d}).compose(nominal.inverse()))
            minus = gtsam.Pose2.Logmap(cycle({(which, i): -d}).compose(nominal.inverse()))
            cols.append((plus - minus) / (2 * h))
        jac.append(np.column_stack(cols))
        cov_blocks.append(c)
    j = np.hstack(jac)
    big = np.zeros((j.shape[1], j.shape[1]))
    for k, c in enumerate(cov_blocks):
        big[3 * k : 3 * k + 3, 3 * k : 3 * k + 3] = c
    return gtsam.Pose2.Logmap(nominal), j @ big @ j.T


@pytest.mark.parametrize("a,b", [((1, 6), (7, 2)), ((8, 3), (2, 7)), ((4, 4), (4, 9)), ((0, 0), (9, 8))])
def test_covariance_matches_brute_force_jacobian_compounding(a: tuple[int, int], b: tuple[int, int]) -> None:
    rng = np.random.default_rng(3)
    query, reference = _curvy_map(rng, 10), _curvy_map(rng, 11)
    config = Config().replace(loop_sigma_xy_m=0.7, loop_sigma_theta_rad=0.2)
    want_error, want_cov = _brute_force_cycle_covariance(query, reference, a, b, config)
    errors, cov = consistency.cycle_errors(query, reference, [a], [b], config)
    np.testing.assert_allclose(errors[0], want_error, atol=1e-9)
    np.testing.assert_allclose(cov[0], want_cov, rtol=1e-5, atol=1e-8)
    d2 = consistency.pairwise_mahalanobis_sq(query, reference, [a], [b], config)
    np.testing.assert_allclose(d2[0], want_error @ np.linalg.solve(want_cov, want_error), rtol=1e-5)


def test_matrix_is_symmetric_and_agrees_with_the_pairwise_norm() -> None:
    rng = np.random.default_rng(5)
    query, reference = _curvy_map(rng, 30), _curvy_map(rng, 30)
    pairs = rng.integers(0, 30, (12, 2))
    config = Config().replace(loop_sigma_xy_m=3.0)
    matrix = consistency.consistency_matrix(query, reference, pairs, config)
    assert matrix.shape == (12, 12)
    assert (matrix == matrix.T).all() and matrix.diagonal().all()
    i, j = np.triu_indices(12, k=1)
    d2 = consistency.pairwise_mahalanobis_sq(query, reference, pairs[i], pairs[j], config)
    np.testing.assert_array_equal(matrix[i, j], d2 <= chi2.ppf(0.99, 3))
    assert 0 < matrix[i, j].sum() < i.size  # the case exercises both outcomes


def test_block_boundaries_do_not_change_the_matrix(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(6)
    query, reference = _curvy_map(rng, 20), _curvy_map(rng, 20)
    pairs = rng.integers(0, 20, (15, 2))
    config = Config().replace(loop_sigma_xy_m=3.0)
    whole = consistency.consistency_matrix(query, reference, pairs, config)
    monkeypatch.setattr(consistency, "BLOCK_PAIRS", 7)
    np.testing.assert_array_equal(consistency.consistency_matrix(query, reference, pairs, config), whole)


def test_chain_uses_the_odometry_not_the_pose_field() -> None:
    road = _road(20)
    moved = road.replace(poses=se2.compose([5.0, -3.0, 1.0], road.poses))  # another frame, same odometry
    config = Config()
    a, b = [[2, 3], [4, 4]], [[15, 17], [9, 1]]
    np.testing.assert_allclose(consistency.pairwise_mahalanobis_sq(moved, road, a, b, config),
                               consistency.pairwise_mahalanobis_sq(road, road, a, b, config))


def test_threshold_and_bad_arguments() -> None:
    assert consistency.threshold(Config()) == pytest.approx(11.3449, abs=1e-4)
    assert consistency.threshold(Config().replace(pcm_probability=0.95)) == pytest.approx(7.8147, abs=1e-4)
    with pytest.raises(ConfigError, match="pcm.probability"):
        Config().replace(pcm_probability=1.0)
    road = _road(10)
    with pytest.raises(ValueError, match="out of range"):
        consistency.pairwise_mahalanobis_sq(road, road, [[0, 10]], [[1, 1]], Config())
    with pytest.raises(ValueError, match="shapes differ"):
        consistency.pairwise_mahalanobis_sq(road, road, [[0, 1], [1, 1]], [[1, 1]], Config())
    assert consistency.consistency_matrix(road, road, np.zeros((0, 2)), Config()).shape == (0, 0)
    assert consistency.pairwise_mahalanobis_sq(road, road, np.zeros((0, 2)), np.zeros((0, 2)), Config()).shape == (0,)


def test_flat_formulas_agree_with_the_matrix_products_on_long_maps() -> None:
    # Lever arms of kilometres: the entry-by-entry path (pairwise_mahalanobis_sq) and the matrix
    # path (cycle_errors, frame of q1) must give the same norms.
    rng = np.random.default_rng(8)
    query, reference = _curvy_map(rng, 1500), _curvy_map(rng, 1500)
    a, b = rng.integers(0, 1500, (200, 2)), rng.integers(0, 1500, (200, 2))
    config = Config()
    errors, cov = consistency.cycle_errors(query, reference, a, b, config)
    want = np.einsum("ij,ij->i", errors, np.linalg.solve(cov, errors[..., None])[..., 0])
    np.testing.assert_allclose(consistency.pairwise_mahalanobis_sq(query, reference, a, b, config), want, rtol=1e-6)
