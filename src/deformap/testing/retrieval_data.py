"""Random maps with planted near-duplicate images, for retrieval tests and examples.

The reference descriptors are Gaussian with a decaying spectrum (a few strong directions, like
real global descriptors, so the PCA has structure to find). Query image ``i`` is a copy of
reference image ``planted[i]`` plus isotropic Gaussian noise of standard deviation ``noise`` per
dimension, so it is that image's near-duplicate. Both maps drive straight along x at 1 m spacing;
ground truth puts each query pose 1 m beside its planted reference pose (within any sensible
match radius) and the reference at x = index.
"""

from __future__ import annotations

import numpy as np

from deformap.maps import Map


def _straight_map(name: str, descriptors: np.ndarray, ground_truth: np.ndarray) -> Map:
    n = descriptors.shape[0]
    odometry = np.tile([1.0, 0.0, 0.0], (max(n - 1, 0), 1))
    cov = np.tile(np.diag([1e-4, 1e-4, 1e-6]), (max(n - 1, 0), 1, 1))
    return Map.from_odometry(name, odometry, cov, descriptors, ground_truth=ground_truth)


def random_descriptors(n: int, dim: int, rng: np.random.Generator) -> np.ndarray:
    """(n, dim) float32 Gaussian descriptors whose per-direction scale decays as 1/sqrt(1 + j)."""
    scale = 1.0 / np.sqrt(1.0 + np.arange(dim))
    basis, _ = np.linalg.qr(rng.standard_normal((dim, dim)))
    return ((rng.standard_normal((n, dim)) * scale) @ basis.T).astype(np.float32)


def planted_maps(n_query: int = 50, n_reference: int = 400, dim: int = 256, noise: float = 0.01,
                 seed: int = 0) -> tuple[Map, Map, np.ndarray]:
    """A query map whose every image is a noisy copy of a distinct reference image.

    Returns (query, reference, planted) with ``planted[i]`` the reference index copied by query i.
    Requires ``n_query <= n_reference``.
    """
    if n_query > n_reference:
        raise ValueError(f"n_query={n_query} > n_reference={n_reference}: planted images must be distinct")
    rng = np.random.default_rng(seed)
    reference_desc = random_descriptors(n_reference, dim, rng)
    planted = rng.choice(n_reference, size=n_query, replace=False).astype(np.int64)
    query_desc = reference_desc[planted] + noise * rng.standard_normal((n_query, dim)).astype(np.float32)
    reference_gt = np.column_stack([np.arange(n_reference, dtype=float), np.zeros(n_reference), np.zeros(n_reference)])
    query_gt = reference_gt[planted] + np.array([0.0, 1.0, 0.0])
    reference = _straight_map("reference", reference_desc, reference_gt)
    query = _straight_map("query", query_desc, query_gt)
    return query, reference, planted
