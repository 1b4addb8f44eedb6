"""Small query/reference map pairs on one road, for tests and examples of the re-ranking.

Both maps drive the same road (straight, or L-shaped with one 90° left turn) at one pose per
``spacing_m`` metres; the query covers a sub-range of the reference's stretch. Odometry comes from
:func:`deformap.odometry.simulate_odometry` (or is exact when the noise is ``None``), and the pose
estimates are its dead reckoning, each map in its own frame. Ground truth is the true road in one
world frame.

Appearance: every reference pose index is a *place* with a random unit descriptor; a query pose
takes the descriptor of the place nearest to it in ground truth plus isotropic Gaussian noise of
``descriptor_noise`` per dimension. With small noise a query's nearest reference descriptor is its
true counterpart, so the true pairs are the nearest ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from deformap.geometry import se2
from deformap.maps import Map
from deformap.odometry import OdometryNoise, exact_odometry, simulate_odometry


@dataclass(frozen=True)
class RoadPair:
    """A query and a reference map of one road (both with ground truth in the world frame)."""

    query: Map
    reference: Map


def road_poses(length_m: float, spacing_m: float = 1.0, shape: str = "straight") -> NDArray[np.float64]:
    """True poses (world frame) every ``spacing_m`` metres along a road of ``length_m`` metres.

    ``shape`` is ``"straight"`` (along +x) or ``"l"`` (along +x for half the length, then a 90°
    left turn and along +y).
    """
    return _along_road(np.arange(0.0, length_m + 1e-9, spacing_m), length_m, shape)


def _map_from_truth(
    name: str, truth: NDArray[np.float64], noise: OdometryNoise | None, rng: np.random.Generator,
    descriptors: NDArray[np.float32],
) -> Map:
    odometry, cov = exact_odometry(truth) if noise is None else simulate_odometry(truth, noise, rng)
    return Map.from_odometry(name, odometry, cov, descriptors, ground_truth=truth)


def road_pair(
    length_m: float = 200.0,
    *,
    shape: str = "straight",
    spacing_m: float = 1.0,
    query_range: tuple[float, float] = (0.0, 1.0),
    query_shift_m: float = 0.0,
    query_noise: OdometryNoise | None = OdometryNoise(),
    reference_noise: OdometryNoise | None = OdometryNoise(),
    descriptor_dim: int = 32,
    descriptor_noise: float = 0.02,
    seed: int = 0,
) -> RoadPair:
    """Two passes over one road: the reference drives all of it, the query a sub-range.

    Args:
        length_m: road length (metres).
        shape: ``"straight"`` or ``"l"`` (see :func:`road_poses`).
        spacing_m: distance between consecutive poses (metres).
        query_range: the query's stretch as fractions of the road (start, stop).
        query_shift_m: the query's poses sit this far further along the road than the
            reference's (so the poses of the two maps do not coincide exactly).
        query_noise, reference_noise: odometry noise per map; ``None`` for exact odometry.
        descriptor_dim: descriptor dimension.
        descriptor_noise: standard deviation of the query's descriptor noise per dimension.
        seed: seeds every random draw.
    """
    rng = np.random.default_rng(seed)
    ref_truth = road_poses(length_m, spacing_m, shape)
    n = ref_truth.shape[0]
    start, stop = int(round(query_range[0] * (n - 1))), int(round(query_range[1] * (n - 1))) + 1
    if stop - start < 2:
        raise ValueError(f"query_range {query_range}: fewer than two query poses")
    # The query follows the same road, shifted along it by query_shift_m (within the road).
    along = np.clip(np.arange(start, stop) * spacing_m + query_shift_m, 0.0, length_m)
    query_truth = _along_road(along, length_m, shape)

    places = rng.standard_normal((n, descriptor_dim))
    places /= np.linalg.norm(places, axis=1, keepdims=True)
    nearest_place = np.clip(np.rint(along / spacing_m).astype(np.int64), 0, n - 1)
    query_desc = places[nearest_place] + descriptor_noise * rng.standard_normal((along.size, descriptor_dim))

    reference = _map_from_truth("reference", ref_truth, reference_noise, rng, places.astype(np.float32))
    query = _map_from_truth("query", query_truth, query_noise, rng, query_desc.astype(np.float32))
    return RoadPair(query=query, reference=reference)


def _along_road(s: NDArray[np.float64], length_m: float, shape: str) -> NDArray[np.float64]:
    """True poses at arc lengths ``s`` (metres) along the road."""
    if shape not in ("straight", "l"):
        raise ValueError(f"shape: expected 'straight' or 'l', got {shape!r}")
    if shape == "straight":
        return np.column_stack([s, np.zeros_like(s), np.zeros_like(s)])
    corner = length_m / 2.0
    first = s <= corner
    return np.column_stack([np.where(first, s, corner), np.where(first, 0.0, s - corner),
                            np.where(first, 0.0, np.pi / 2.0)])


def scaled_copy(truth: NDArray[np.float64], scale: float, sigma_xy_m: float, sigma_theta_rad: float,
                name: str, descriptors: NDArray[np.float32]) -> Map:
    """A map whose odometry is the true motion times ``scale`` (a pure scale error, no noise).

    Each step's covariance is ``diag(sigma_xy_m², sigma_xy_m², sigma_theta_rad²)``. On a straight
    road this makes the pose graph linear along the road, so its solution can be derived by hand.
    """
    motion = se2.relative_motions(truth)
    odometry = motion * np.array([scale, scale, 1.0])
    cov = np.tile(np.diag([sigma_xy_m**2, sigma_xy_m**2, sigma_theta_rad**2]), (motion.shape[0], 1, 1))
    return Map.from_odometry(name, odometry, cov, descriptors, ground_truth=truth)
