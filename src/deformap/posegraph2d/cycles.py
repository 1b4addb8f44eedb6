"""Cycle tests of candidate loops against one trusted odometry chain (PCM's pairwise test,
Mangelson et al., ICRA 2018, for loops that carry their own measurement and information).

Frames: ``W`` is the frame of the odometry's dead reckoning ``P`` (:class:`ChainCovariance`). A
loop ``a = (i, j, z)`` with ``i < j`` claims ``P_j`` sits at ``G_a ⊕ P_j`` with

    G_a = P_i ⊕ z ⊕ P_j⁻¹,

the rigid motion of ``W`` (metres, radians) that the loop says the odometry drifted by between
``i`` and ``j``. A true loop has ``G_a`` near the identity up to the odometry's noise from ``i``
to ``j``; two true loops agree on the drift between them. Noise model (first order, left
perturbations in ``W``): odometry step ``k`` contributes ``±Ad(P_{k+1}) ε_k`` (sign: the direction
it is walked), summed into the prefix ``M`` of :mod:`deformap.consistency`; a loop's noise ``η``
contributes ``Ad(P_j) η`` before the motion ``G``, covariance ``L_a = Ad(P_j) Λ_a⁻¹ Ad(P_j)ᵀ``.

- **Odometry cycle** (one loop, ``i → j`` by the loop, back by odometry): error ``ξ = Log(G_a)``,
  covariance ``M[i, j) + L_a`` (``Ad(G)`` leaves ``Log(G)`` unchanged, so the frame drops out).
- **Pair cycle** (``i1 → j1`` by loop a, ``j1 → j2`` by odometry, ``j2 → i2`` by loop b reversed,
  ``i2 → i1`` by odometry), carried into the frame after loop a: error ``Log(G_b⁻¹ ⊕ G_a)``,
  covariance ``L_a + L_b + M(J∖I) + A M(I∖J) Aᵀ + C M(I∩J) Cᵀ`` with ``A = Ad(G_b⁻¹)``,
  ``I = [i1, i2)``, ``J = [j1, j2)`` (as intervals of steps, either order), ``C = σ_J 1 + σ_I A``
  and ``σ`` the direction each interval is walked: steps walked twice cancel where the two loops
  agree on the drift, exactly as the cycle composes.

A cycle passes when its squared Mahalanobis norm (dimensionless) is at most
``chi2.ppf(probability, 3)``. Everything is vectorised over loops or pairs; nothing here solves a
graph or reads a file.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

from deformap.geometry import se2
from deformap.consistency import ChainCovariance
from deformap.posegraph2d.graph import Edges

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
CYCLE_DOF = 3
"""Degrees of freedom of an SE(2) cycle error (x, y, theta)."""
BLOCK_PAIRS = 200_000
"""Pairs per vectorised block (bounds the temporaries to about 100 MB)."""


def bound(probability: float, dof: int = CYCLE_DOF) -> float:
    """The chi-square quantile (dimensionless) a squared Mahalanobis norm must not exceed."""
    return float(chi2.ppf(probability, dof))


def _interval(prefix: FloatArray, lo: IntArray, hi: IntArray) -> FloatArray:
    """(m, 3, 3) ``M[lo, hi)``: summed map-frame covariance of steps lo..hi-1 (0 where hi <= lo)."""
    out = prefix[np.maximum(hi, lo)] - prefix[lo]
    return out


class CycleTests:
    """The odometry-cycle and pair-cycle tests of one loop set against one chain.

    Args:
        chain: the odometry chain (dead reckoning and covariance prefix sums).
        loops: candidate loops; turned to ``i < j`` (:meth:`Edges.forward`) internally.
    """

    def __init__(self, chain: ChainCovariance, loops: Edges) -> None:
        fwd = loops.forward()
        self.i, self.j = fwd.i, fwd.j
        p_i, p_j = chain.poses[self.i], chain.poses[self.j]
        self.drift = se2.compose(se2.compose(p_i, fwd.measurement), se2.inverse(p_j))  # G_a
        ad_j = se2.adjoint(p_j)
        self.loop_cov = ad_j @ np.linalg.inv(fwd.information) @ np.swapaxes(ad_j, -1, -2)  # L_a
        self.prefix = chain.prefix

    def __len__(self) -> int:
        return int(self.i.shape[0])

    def odometry_chi2(self) -> FloatArray:
        """(L,) squared norm of each loop's odometry cycle."""
        cov = _interval(self.prefix, self.i, self.j) + self.loop_cov
        xi = se2.logmap(self.drift)
        return np.einsum("ni,ni->n", xi, np.linalg.solve(cov, xi[..., None])[..., 0])

    def pair_chi2(self, a: IntArray, b: IntArray) -> FloatArray:
        """(m,) squared norms of the pair cycles of loops ``a[k]`` and ``b[k]`` (indices into the loops)."""
        a, b = np.asarray(a, dtype=np.int64), np.asarray(b, dtype=np.int64)
        out = np.empty(a.shape[0])
        for s in range(0, a.shape[0], BLOCK_PAIRS):
            out[s:s + BLOCK_PAIRS] = self._pair_block(a[s:s + BLOCK_PAIRS], b[s:s + BLOCK_PAIRS])
        return out

    def _pair_block(self, a: IntArray, b: IntArray) -> FloatArray:
        i1, j1, i2, j2 = self.i[a], self.j[a], self.i[b], self.j[b]
        lo_i, hi_i = np.minimum(i1, i2), np.maximum(i1, i2)
        lo_j, hi_j = np.minimum(j1, j2), np.maximum(j1, j2)
        lo_o, hi_o = np.maximum(lo_i, lo_j), np.minimum(hi_i, hi_j)
        m_i, m_j = _interval(self.prefix, lo_i, hi_i), _interval(self.prefix, lo_j, hi_j)
        m_o = _interval(self.prefix, lo_o, hi_o)
        g_b_inv = se2.inverse(self.drift[b])
        ad = se2.adjoint(g_b_inv)
        ad_t = np.swapaxes(ad, -1, -2)
        c = np.sign(j2 - j1)[:, None, None] * np.eye(3) + np.sign(i1 - i2)[:, None, None] * ad
        cov = (self.loop_cov[a] + self.loop_cov[b] + (m_j - m_o) + ad @ (m_i - m_o) @ ad_t
               + c @ m_o @ np.swapaxes(c, -1, -2))
        xi = se2.logmap(se2.compose(g_b_inv, self.drift[a]))
        return np.einsum("ni,ni->n", xi, np.linalg.solve(cov, xi[..., None])[..., 0])

    def window_pairs(self, window: int, among: IntArray | None = None) -> tuple[IntArray, IntArray]:
        """Every unordered pair ``(a, b)`` of loops (of ``among``, default all) whose first ends
        and whose second ends are each at most ``window`` poses apart: the short cycles, where the
        odometry between the loops is precise enough for the test to say something
        (:func:`window_pairs`)."""
        return window_pairs(self.i, self.j, window, among)


def window_pairs(first: IntArray, second: IntArray, window: int,
                 among: IntArray | None = None) -> tuple[IntArray, IntArray]:
    """Every unordered pair ``(a, b)`` of loops (indices into ``first``/``second``, of ``among``,
    default all) with ``|first[a] - first[b]| <= window`` and ``|second[a] - second[b]| <= window``
    (pose indices along each end's chain), ``a`` before ``b`` in the order of (first, second)."""
    first, second = np.asarray(first, dtype=np.int64), np.asarray(second, dtype=np.int64)
    idx = np.arange(first.shape[0]) if among is None else np.asarray(among, dtype=np.int64)
    order = idx[np.lexsort((second[idx], first[idx]))]
    lead = first[order]
    hi = np.searchsorted(lead, lead + window, side="right")
    count = hi - np.arange(order.size) - 1
    a_pos = np.repeat(np.arange(order.size), count)
    starts = np.cumsum(count) - count
    b_pos = a_pos + 1 + (np.arange(a_pos.size) - np.repeat(starts, count))
    a, b = order[a_pos], order[b_pos]
    near = np.abs(second[a] - second[b]) <= window
    return a[near], b[near]
