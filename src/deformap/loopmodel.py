"""The loop model: what a loop constraint (q, r) between two images of one place says, in one object.

A loop states that query pose ``x_q`` and reference pose ``x_r`` (both (x m, y m, θ rad) in the
merged map's frame, the reference frame) are the same pose: its measurement is the identity, its
covariance ``diag(σ_xy², σ_xy², σ_θ²)`` (m², m², rad²). Every part that builds, solves, tests or
writes loops reads this one model (docs/design.md, "The loop model"):

- the merged pose graph's loop factors (:mod:`deformap.posegraph`, the chain solver, gtsam);
- PCM's cycle test and the robust method's support (:mod:`deformap.consistency`);
- the robust method's residual gate (:mod:`deformap.methods.robust.loops`);
- the merge's joint graph and its never-worse check (:mod:`deformap.multisession`);
- the g2o files of ``deformap export`` and ``deformap merge``.

The residual of a loop is ``Log(x_q⁻¹ x_r)`` (the SE(2) logmap, as gtsam's ``BetweenFactorPose2``
whitens it), its squared whitened norm is compared with the chi-square bound of 3 degrees of
freedom. Nothing here reads files.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

from deformap.geometry import se2

LOOP_DOF = 3
"""Degrees of freedom of an SE(2) loop residual."""
INLIER_WEIGHT = 0.5
"""A loop whose final graduated-non-convexity weight exceeds this is an inlier (truncated least
squares weights end at 0 or 1): the ``gnc`` method and the merge's joint graph."""


def chi2_bound(probability: float, dof: int = LOOP_DOF) -> float:
    """The chi-square quantile at ``probability`` (0 < p < 1) with ``dof`` degrees of freedom: the
    bound on a squared Mahalanobis norm (dimensionless) that an inlier passes with that probability."""
    return float(chi2.ppf(probability, dof))


@dataclass(frozen=True)
class LoopModel:
    """The noise of an identity loop constraint between a query and a reference pose.

    Attributes:
        sigma_xy_m: standard deviation (metres) of each translation component.
        sigma_theta_rad: standard deviation (radians) of the heading.

    >>> m = LoopModel(sigma_xy_m=2.0, sigma_theta_rad=0.5)
    >>> m.covariance().diagonal().tolist(), m.information().diagonal().tolist()
    ([4.0, 4.0, 0.25], [0.25, 0.25, 4.0])
    >>> import numpy as np
    >>> poses = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    >>> float(m.whitened_sq(poses, poses, np.array([[0, 1]]))[0])  # 2 m apart: one sigma
    1.0
    """

    sigma_xy_m: float = 5.0
    sigma_theta_rad: float = 0.5

    def sigmas(self) -> NDArray[np.float64]:
        """(3,) standard deviations ``(σ_xy m, σ_xy m, σ_θ rad)``."""
        return np.array([self.sigma_xy_m, self.sigma_xy_m, self.sigma_theta_rad])

    def covariance(self) -> NDArray[np.float64]:
        """(3, 3) covariance of one loop (m², m², rad²)."""
        return np.diag([self.sigma_xy_m**2, self.sigma_xy_m**2, self.sigma_theta_rad**2])

    def information(self) -> NDArray[np.float64]:
        """(3, 3) information (inverse covariance) of one loop."""
        return np.diag([self.sigma_xy_m**-2, self.sigma_xy_m**-2, self.sigma_theta_rad**-2])

    def residuals(self, merged_query: NDArray[np.float64], merged_reference: NDArray[np.float64],
                  loops: NDArray[np.int64]) -> NDArray[np.float64]:
        """(k, 3) residual ``Log(x_q⁻¹ x_r)`` (m, m, rad) of each loop (q, r) at the given poses."""
        loops = np.asarray(loops, dtype=np.int64).reshape(-1, 2)
        return se2.logmap(se2.between(merged_query[loops[:, 0]], merged_reference[loops[:, 1]]))

    def whitened_sq(self, merged_query: NDArray[np.float64], merged_reference: NDArray[np.float64],
                    loops: NDArray[np.int64]) -> NDArray[np.float64]:
        """(k,) squared whitened residual (squared Mahalanobis norm, dimensionless) of each loop."""
        loops = np.asarray(loops, dtype=np.int64).reshape(-1, 2)
        if loops.shape[0] == 0:
            return np.zeros(0)
        w = self.residuals(merged_query, merged_reference, loops) / self.sigmas()
        return np.einsum("ij,ij->i", w, w)
