"""Small trajectories and a simple appearance for benchmark tests.

``circuit_poses`` drives laps of a closed polygon at a fixed spacing, heading along the direction of
travel; ``grid_appearance`` gives each (2 m cell, heading quadrant) a fixed random descriptor, plus
a small season offset and per-image noise, so co-visible poses look alike across sessions.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from deformap.geometry import se2
from deformap.config import Config

CIRCUIT_CONFIG = Config().replace(pca_dim=16, code_bits=8, seeds=3, keep=2, iterations=2, pcm_cliques=3, pcm_clique_budget=500,
                        gnc_max_candidates=200)
"""A small, fast config for benchmark tests on circuits: few PCA dimensions, seeds and rounds."""


def circuit_poses(corners: ArrayLike, laps: float = 1.0, spacing_m: float = 1.0, start_m: float = 0.0,
                  reverse: bool = False) -> NDArray[np.float64]:
    """Poses every ``spacing_m`` along a closed polygon, ``laps`` times round from ``start_m``.

    Each pose faces the direction of its polygon side (corners take the heading of the side they
    start). ``reverse`` drives the polygon the other way round.
    """
    pts = np.asarray(corners, dtype=np.float64)
    if reverse:
        pts = pts[::-1]
    closed = np.vstack([pts, pts[:1]])
    side = np.linalg.norm(np.diff(closed, axis=0), axis=1)
    perimeter = float(side.sum())
    cum = np.concatenate([[0.0], np.cumsum(side)])
    s = (start_m + np.arange(0.0, laps * perimeter, spacing_m)) % perimeter
    k = np.clip(np.searchsorted(cum, s, side="right") - 1, 0, len(side) - 1)
    frac = (s - cum[k]) / side[k]
    xy = closed[k] + frac[:, None] * (closed[k + 1] - closed[k])
    d = closed[k + 1] - closed[k]
    return np.column_stack([xy, se2.wrap_angle(np.arctan2(d[:, 1], d[:, 0]))])


def grid_appearance(dim: int = 32, cell_m: float = 2.0, seed: int = 7, noise: float = 0.05):  # noqa: ANN201
    """A ``Describe`` function: (poses (N, 3), season, rng) -> (N, dim) float32 descriptors."""
    table = np.random.default_rng(seed).standard_normal((4099, dim)).astype(np.float32)
    seasons = 0.1 * np.random.default_rng(seed + 1).standard_normal((16, dim)).astype(np.float32)

    def describe(poses: NDArray[np.float64], season: int, rng: np.random.Generator) -> NDArray[np.float32]:
        p = np.asarray(poses, dtype=np.float64)
        ix = np.floor(p[:, 0] / cell_m).astype(np.int64)
        iy = np.floor(p[:, 1] / cell_m).astype(np.int64)
        quadrant = np.floor((se2.wrap_angle(p[:, 2]) + np.pi) / (np.pi / 2)).astype(np.int64) % 4
        key = (ix * 73856093) ^ (iy * 19349663) ^ (quadrant * 83492791)
        desc = table[np.mod(key, table.shape[0])] + seasons[season % 16]
        return (desc + noise * rng.standard_normal(desc.shape)).astype(np.float32)

    return describe
