"""PCA and binary codes of the retrieval front-end."""

from __future__ import annotations

import numpy as np
import pytest

from deformap.retrieval.codes import fit_binary_projection, hamming, popcount
from deformap.retrieval.pca import fit_pca


def _anisotropic(n: int, d: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Data with standard deviations 10, 5, 2, then 0.1 along the columns of a random rotation."""
    rng = np.random.default_rng(seed)
    rotation, _ = np.linalg.qr(rng.standard_normal((d, d)))
    scales = np.full(d, 0.1)
    scales[:3] = [10.0, 5.0, 2.0]
    x = (rng.standard_normal((n, d)) * scales) @ rotation.T + 3.0
    return x.astype(np.float32), rotation, scales


@pytest.mark.parametrize("n, d", [(60, 200), (400, 30)])  # dual (N <= D) and primal paths
def test_pca_finds_the_planted_axes(n: int, d: int) -> None:
    x, rotation, _ = _anisotropic(n, d, seed=3)
    pca = fit_pca(x, 5)
    assert pca.components.shape == (d, 5)
    np.testing.assert_allclose(pca.components.T @ pca.components, np.eye(5), atol=1e-4)
    # The three strong directions are recovered up to sign (their variances are far apart).
    for j in range(3):
        assert abs(float(pca.components[:, j] @ rotation[:, j])) > 0.99
    # Variances equal the sample variances along the found directions, decreasing.
    z = pca.transform(x).astype(np.float64)
    np.testing.assert_allclose(z.var(axis=0, ddof=1), pca.variances, rtol=1e-3)
    assert np.all(np.diff(pca.variances) <= 0)
    np.testing.assert_allclose(z.mean(axis=0), 0.0, atol=1e-3)


def test_pca_matches_svd_and_signs_are_fixed() -> None:
    x, _, _ = _anisotropic(80, 40, seed=5)
    pca = fit_pca(x, 4)
    centred = x.astype(np.float64) - x.astype(np.float64).mean(axis=0)
    _, s, vt = np.linalg.svd(centred, full_matrices=False)
    # float32 fit: errors are relative to the largest variance
    np.testing.assert_allclose(pca.variances, s[:4] ** 2 / 79, rtol=1e-4, atol=1e-6 * s[0] ** 2 / 79)
    for j in range(4):
        assert abs(abs(float(pca.components[:, j] @ vt[j])) - 1.0) < 1e-4
        assert pca.components[np.abs(pca.components[:, j]).argmax(), j] > 0
    again = fit_pca(x.copy(), 4)
    np.testing.assert_array_equal(again.components, pca.components)


def test_pca_of_too_few_samples_is_rank_deficient_not_nan() -> None:
    x, _, _ = _anisotropic(8, 50, seed=1)
    pca = fit_pca(x, 8)  # 8 centred samples span at most 7 directions
    assert np.isfinite(pca.components).all()
    assert pca.variances[-1] == 0.0
    assert not pca.components[:, -1].any()


def test_codes_are_balanced_on_the_reference() -> None:
    x, _, _ = _anisotropic(500, 64, seed=7)
    pca = fit_pca(x, 32)
    z = pca.transform(x)
    projection = fit_binary_projection(pca, z, 20)
    codes = projection.encode_projected(z)
    bits = (codes[:, None] >> np.arange(20)) & 1
    np.testing.assert_array_equal(bits.sum(axis=0), np.full(20, 250))  # exactly half of 500 per bit
    np.testing.assert_array_equal(projection.encode(x), codes)
    assert codes.min() >= 0 and codes.max() < 2**20


def test_code_bit_order_by_hand() -> None:
    x, _, _ = _anisotropic(100, 10, seed=2)
    pca = fit_pca(x, 3)
    projection = fit_binary_projection(pca, pca.transform(x), 3)
    z = np.array([[1.0, -1.0, 1.0], [-1.0, 1.0, 1.0]], dtype=np.float32) * 100 + projection.thresholds
    # bit j has value 2**j: (1, 0, 1) -> 5, (0, 1, 1) -> 6
    np.testing.assert_array_equal(projection.encode_projected(z), [5, 6])


def test_popcount_and_hamming_by_hand() -> None:
    np.testing.assert_array_equal(popcount([0, 1, 0b1011, 2**40 + 3]), [0, 1, 3, 3])
    np.testing.assert_array_equal(hamming([0b1011, 7], [0b0001, 0]), [2, 3])


def test_median_split_by_hand() -> None:
    from deformap.retrieval.codes import median_split

    values = np.array([[4.0, 1.0, 7.0], [1.0, 2.0, 7.0], [2.0, 3.0, 7.0], [2.0, 4.0, 7.0],
                       [2.0, 5.0, 7.0], [3.0, 6.0, 7.0]])
    # column 0 sorted 1,2,2,2,3,4: ties at the middle, nearest gap is between 2 and 3 -> 2.5
    # column 1 sorted 1..6: between the third and fourth value -> 3.5; column 2 constant: no gap,
    # so a threshold just above 7 (every bit 0, with a margin of a few float32 steps)
    t = median_split(values)
    np.testing.assert_allclose(t[:2], [2.5, 3.5])
    assert 7.0 < t[2] < 7.0 + 1e-5


@pytest.mark.parametrize("n, d, dim", [(600, 900, 20), (600, 900, 80), (700, 300, 20), (150, 400, 20)])
def test_projections_match_a_reference_eigensolver_up_to_sign(n: int, d: int, dim: int) -> None:
    """Lanczos (few directions of a large matrix) and the dense path both reproduce the float64
    LAPACK eigenvectors of the covariance: projections equal up to each direction's sign."""
    rng = np.random.default_rng(n + d + dim)
    strengths = np.geomspace(30.0, 1.0, 40)  # distinct variances: well-defined leading directions
    basis, _ = np.linalg.qr(rng.standard_normal((d, 40)))
    x = (rng.standard_normal((n, 40)) * strengths) @ basis.T + 0.05 * rng.standard_normal((n, d)) + 2.0
    x = x.astype(np.float32)
    pca = fit_pca(x, dim)
    centred = x.astype(np.float64) - x.astype(np.float64).mean(axis=0)
    eigval, eigvec = np.linalg.eigh(centred.T @ centred)  # the reference eigensolver, float64
    reference = centred @ eigvec[:, ::-1][:, :dim]
    ours = pca.transform(x).astype(np.float64)
    scale = np.abs(reference).max(axis=0)
    signs = np.sign((ours * reference).sum(axis=0))
    strong = eigval[::-1][:dim] > 4 * eigval[::-1][min(dim, 40)]  # directions above the noise floor
    np.testing.assert_allclose((ours * signs)[:, strong] / scale[strong], reference[:, strong] / scale[strong],
                               atol=2e-4)
    np.testing.assert_allclose(pca.variances, eigval[::-1][:dim] / (n - 1), rtol=1e-3, atol=1e-4 * eigval[-1] / n + 1e-6)
