"""Small maps for tests.

``straight_road_map`` drives a straight road along world +x at 1 m spacing; its descriptors are a
smooth function of position (a fixed random field sampled along x), so two passes over the same
metres have near-identical descriptors.
"""

from __future__ import annotations

import numpy as np

from deformap.maps import Map
from deformap.odometry import OdometryNoise, exact_odometry, simulate_odometry


def straight_road_map(
    name: str = "road",
    length: int = 50,
    start_x_m: float = 0.0,
    y_m: float = 0.0,
    descriptor_dim: int = 16,
    noise: OdometryNoise | None = None,
    seed: int = 0,
) -> Map:
    """A pass of ``length`` poses along world +x from ``(start_x_m, y_m)``, 1 m apart.

    Ground truth is the straight line; odometry is exact when ``noise`` is None, else simulated
    with ``noise`` from ``seed``. Descriptors: place codes from a field seeded independently of
    ``seed`` (so different passes share their look), plus small per-image noise from ``seed``.
    """
    gt = np.column_stack(
        [start_x_m + np.arange(length, dtype=float), np.full(length, y_m), np.zeros(length)]
    )
    rng = np.random.default_rng(seed)
    if noise is None:
        odo, cov = exact_odometry(gt)
    else:
        odo, cov = simulate_odometry(gt, noise, rng)
    field = np.random.default_rng(12345).standard_normal((2000, descriptor_dim)).astype(np.float32)
    cells = np.clip(np.round(gt[:, 0]).astype(int) + 1000, 0, 1999)
    desc = field[cells] + 0.01 * rng.standard_normal((length, descriptor_dim)).astype(np.float32)
    return Map.from_odometry(name, odo, cov, desc, ground_truth=gt, timestamps=np.arange(length, dtype=float))
