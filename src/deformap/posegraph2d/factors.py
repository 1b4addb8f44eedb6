"""The gtsam factor graph of a :class:`~deformap.posegraph2d.graph.PoseGraph2D`, built in one place.

Keys are vertex indices ``0..N-1``. Factors, in this order: a tight prior on pose 0 at its initial
value (the gauge; a known inlier), every odometry edge (known inliers), then the chosen loops, each
``BetweenFactorPose2(i, j, z)`` with its own information matrix, optionally wrapped in a robust
kernel. Nothing here reads files.
"""

from __future__ import annotations

from collections.abc import Callable

import gtsam
import numpy as np
from numpy.typing import NDArray

from deformap.geometry import se2
from deformap.posegraph import PRIOR_SIGMA_THETA_RAD, PRIOR_SIGMA_XY_M
from deformap.posegraph2d.graph import Edges, PoseGraph2D

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
Kernel = Callable[[], gtsam.noiseModel.mEstimator.Base] | None
"""A robust kernel factory for loop factors (None: plain Gaussian)."""


def _add_edges(graph: gtsam.NonlinearFactorGraph, edges: Edges, kernel: Kernel = None) -> None:
    between, pose2 = gtsam.BetweenFactorPose2, gtsam.Pose2
    for a, b, (dx, dy, dth), info in zip(edges.i.tolist(), edges.j.tolist(), edges.measurement.tolist(),
                                         edges.information):
        model = gtsam.noiseModel.Gaussian.Information(info)
        if kernel is not None:
            model = gtsam.noiseModel.Robust.Create(kernel(), model)
        graph.add(between(a, b, pose2(dx, dy, dth), model))


class FactorGraph:
    """The shared factors (prior, odometry) of one pose graph, and solves over loop subsets."""

    def __init__(self, graph: PoseGraph2D) -> None:
        self.graph = graph
        base = gtsam.NonlinearFactorGraph()
        x, y, th = graph.initial[0]
        base.add(gtsam.PriorFactorPose2(0, gtsam.Pose2(x, y, th), gtsam.noiseModel.Diagonal.Sigmas(
            np.array([PRIOR_SIGMA_XY_M, PRIOR_SIGMA_XY_M, PRIOR_SIGMA_THETA_RAD]))))
        _add_edges(base, graph.odometry)
        self.base = base
        self.known = base.size()
        """Factors before the loops (the known inliers)."""

    def with_loops(self, chosen: IntArray, kernel: Kernel = None) -> gtsam.NonlinearFactorGraph:
        """The shared factors plus the loops at ``chosen`` (indices into ``graph.loops``)."""
        out = gtsam.NonlinearFactorGraph()
        out.push_back(self.base)
        _add_edges(out, self.graph.loops.take(np.asarray(chosen, dtype=np.int64)), kernel)
        return out

    def values(self, poses: FloatArray) -> gtsam.Values:
        """gtsam Values of (N, 3) poses."""
        values, pose2 = gtsam.Values(), gtsam.Pose2
        for k, (x, y, th) in enumerate(np.asarray(poses, dtype=np.float64).tolist()):
            values.insert(k, pose2(x, y, th))
        return values

    def least_squares(self, chosen: IntArray, start: FloatArray, max_iterations: int) -> FloatArray:
        """(N, 3) Levenberg-Marquardt optimum of the odometry, the prior and the loops ``chosen``,
        from ``start`` (gtsam's default tolerances)."""
        params = gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(max_iterations)
        result = gtsam.LevenbergMarquardtOptimizer(self.with_loops(chosen), self.values(start), params).optimize()
        return poses_of(result)


def poses_of(values: gtsam.Values) -> FloatArray:
    """(N, 3) poses of Values keyed ``0..N-1`` (key order)."""
    return np.asarray(gtsam.utilities.extractPose2(values), dtype=np.float64)


def loop_chi2(loops: Edges, poses: FloatArray) -> FloatArray:
    """(L,) squared whitened residual ``eᵀ Λ e``, ``e = Log(z⁻¹ ⊕ x_i⁻¹ ⊕ x_j)``, of each loop at ``poses``
    (twice gtsam's factor error)."""
    e = se2.logmap(se2.between(loops.measurement, se2.between(poses[loops.i], poses[loops.j])))
    return np.einsum("ni,nij,nj->n", e, loops.information, e)
