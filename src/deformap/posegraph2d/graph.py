"""A 2-D pose graph split the way ``deformap solve`` reads it: one odometry chain, trusted, and
candidate loops, to be judged.

Vertices are indexed ``0..N-1`` in the order of their ids (``ids[k]`` is the file's id of index
``k``); the ids must be consecutive integers, and every consecutive pair ``(k, k+1)`` needs at
least one edge: the odometry. Every edge between non-consecutive ids is a candidate loop. An edge
measures pose ``j`` in the frame of pose ``i`` (metres, radians), ``z = x_i⁻¹ ⊕ x_j`` up to noise
``Exp(η)`` on the right, ``η ~ N(0, information⁻¹)`` (gtsam's ``BetweenFactorPose2``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from deformap.geometry import lie2, se2
from deformap.consistency import ChainCovariance, chain_from_odometry

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]


@dataclass(frozen=True, eq=False)
class Edges:
    """Relative-pose measurements between vertex indices (not file ids).

    Attributes:
        i, j: (M,) vertex indices; the measurement is pose ``j`` in the frame of pose ``i``.
        measurement: (M, 3) ``(dx m, dy m, dtheta rad)``.
        information: (M, 3, 3) symmetric positive-definite information matrices, order (x, y, theta).
        lines: (M,) 1-based line of each edge in its file (0 for edges made in memory).
    """

    i: IntArray
    j: IntArray
    measurement: FloatArray
    information: FloatArray
    lines: IntArray

    def __len__(self) -> int:
        return int(self.i.shape[0])

    def take(self, index: IntArray) -> Edges:
        """The edges at ``index`` (an index array or boolean mask), in that order."""
        return Edges(self.i[index], self.j[index], self.measurement[index], self.information[index], self.lines[index])

    def forward(self) -> Edges:
        """The same measurements, each written from its lower index (``i < j``): an edge with
        ``i > j`` becomes ``z⁻¹`` with information ``Ad(z)⁻ᵀ Λ Ad(z)⁻¹`` (its noise, ``-Ad(z) η``
        on the right of ``z⁻¹``, has covariance ``Ad(z) Λ⁻¹ Ad(z)ᵀ``)."""
        flip = self.i > self.j
        if not flip.any():
            return self
        meas, info = self.measurement.copy(), self.information.copy()
        meas[flip] = se2.inverse(self.measurement[flip])
        inv_ad = np.linalg.inv(se2.adjoint(self.measurement[flip]))
        info[flip] = np.swapaxes(inv_ad, -1, -2) @ self.information[flip] @ inv_ad
        return Edges(np.where(flip, self.j, self.i), np.where(flip, self.i, self.j), meas, info, self.lines)

    @staticmethod
    def concatenate(parts: list[Edges]) -> Edges:
        """One edge set of several, in order."""
        return Edges(*(np.concatenate([getattr(p, name) for p in parts])
                       for name in ("i", "j", "measurement", "information", "lines")))


@dataclass(frozen=True, eq=False)
class PoseGraph2D:
    """A pose graph of N vertices: odometry (every edge between consecutive indices) and candidate loops.

    Attributes:
        ids: (N,) the file's vertex ids, ascending and consecutive.
        initial: (N, 3) initial poses (metres, radians) in the graph's frame: the file's
            ``VERTEX_SE2`` values, or the dead reckoning of the odometry when the file has none.
        odometry: every odometry edge (``j = i + 1`` after :meth:`Edges.forward`), in file order.
        loops: every candidate loop, in file order (their order in every output).
        fixed: indices named by ``FIX`` lines (the first pose is held fixed in any case).
        path: the file read ("" when built in memory).
    """

    ids: IntArray
    initial: FloatArray
    odometry: Edges
    loops: Edges
    fixed: tuple[int, ...] = ()
    path: str = ""

    def __len__(self) -> int:
        return int(self.ids.shape[0])

    def chain_steps(self) -> tuple[FloatArray, FloatArray]:
        """The odometry chain: (N-1, 3) step ``k`` (pose ``k+1`` in the frame of pose ``k``) and its
        (N-1, 3, 3) covariance. Where one step is measured more than once, the measurements are
        fused (information-weighted mean of their tangent offsets from the first)."""
        odo = self.odometry.forward()
        n = len(self) - 1
        first = np.full(n, -1, dtype=np.int64)
        order = np.arange(len(odo))[::-1]
        first[odo.i[order]] = order  # the last write wins: the first edge of each step
        steps = odo.measurement[first].copy()
        info = odo.information[first].copy()
        extra = np.setdiff1d(np.arange(len(odo)), first)
        if extra.size:
            k = odo.i[extra]
            offset = se2.logmap(se2.between(steps[k], odo.measurement[extra]))
            weighted = np.zeros((n, 3))
            np.add.at(weighted, k, np.einsum("nij,nj->ni", odo.information[extra], offset))
            np.add.at(info, k, odo.information[extra])
            touched = np.unique(k)
            delta = np.linalg.solve(info[touched], weighted[touched][..., None])[..., 0]
            steps[touched] = se2.compose(steps[touched], lie2.exp(delta))
        return steps, np.linalg.inv(info)

    def chain(self) -> ChainCovariance:
        """The odometry's dead reckoning and covariance prefix sums (:mod:`deformap.consistency`)."""
        return chain_from_odometry(*self.chain_steps())

    def with_loops(self, loops: Edges) -> PoseGraph2D:
        """The same odometry with another set of candidate loops."""
        return PoseGraph2D(self.ids, self.initial, self.odometry, loops, self.fixed, self.path)

