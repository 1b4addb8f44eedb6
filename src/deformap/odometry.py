"""The odometry noise model (docs/design.md, "Benchmark"), shared by the synthetic world and the benchmark.

For a true step ``(dx, dy, dθ)`` of length ``l = hypot(dx, dy)`` metres, the measured step adds
independent zero-mean Gaussian noise with standard deviations
``σ_x = σ_y = translation_noise · l`` and ``σ_θ = rotation_noise_per_m · l + rotation_noise_fraction · |dθ|``.
Straight driving has no rotation to scale, hence the per-metre heading term. Each measurement's
covariance is the diagonal of those variances, floored so it stays positive definite on
zero-length steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from deformap.geometry import se2

MIN_SIGMA_XY_M = 1e-3
MIN_SIGMA_THETA_RAD = 1e-4


@dataclass(frozen=True)
class OdometryNoise:
    """Parameters of the noise model (fractions and rad/m; see the module docstring)."""

    translation_noise: float = 0.01
    rotation_noise_per_m: float = 0.01
    rotation_noise_fraction: float = 0.01

    def sigmas(self, motions: NDArray[np.float64]) -> NDArray[np.float64]:
        """(N, 3) standard deviations (m, m, rad) for (N, 3) true relative motions."""
        length = np.hypot(motions[:, 0], motions[:, 1])
        s_xy = np.maximum(self.translation_noise * length, MIN_SIGMA_XY_M)
        s_th = np.maximum(
            self.rotation_noise_per_m * length + self.rotation_noise_fraction * np.abs(motions[:, 2]),
            MIN_SIGMA_THETA_RAD,
        )
        return np.column_stack([s_xy, s_xy, s_th])


def covariances(sigmas: NDArray[np.float64]) -> NDArray[np.float64]:
    """(N, 3, 3) diagonal covariances from (N, 3) standard deviations."""
    cov = np.zeros((sigmas.shape[0], 3, 3))
    idx = np.arange(3)
    cov[:, idx, idx] = sigmas**2
    return cov


def simulate_odometry(
    true_poses: NDArray[np.float64], noise: OdometryNoise, rng: np.random.Generator
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Noisy odometry for a true trajectory.

    Args:
        true_poses: (N, 3) true poses (any frame), metres and radians.
        noise: the noise model.
        rng: the random generator (seeded by the caller).

    Returns:
        ``(measured, covariance)``: (N-1, 3) measured relative motions, each in the frame of the
        pose it starts from, and their (N-1, 3, 3) covariances.
    """
    true_motion = se2.relative_motions(true_poses)
    sig = noise.sigmas(true_motion)
    measured = true_motion + rng.standard_normal(true_motion.shape) * sig
    measured[:, 2] = se2.wrap_angle(measured[:, 2])
    return measured, covariances(sig)


def exact_odometry(true_poses: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Noise-free odometry (the "precise map" scenario) with the floor covariance.

    The covariance is the floor of the noise model, so a pose graph treats a precise map as
    nearly rigid.
    """
    motion = se2.relative_motions(true_poses)
    sig = np.tile([MIN_SIGMA_XY_M, MIN_SIGMA_XY_M, MIN_SIGMA_THETA_RAD], (motion.shape[0], 1))
    return motion, covariances(sig)
