"""Pairwise consistency of two correspondences (the PCM test of Mangelson et al., ICRA 2018).

Two correspondences ``(q1, r1)`` and ``(q2, r2)`` (query index, reference index) each claim that a
query pose and a reference pose were taken from the same place: a loop whose measured relative
pose is the identity. If both claims hold, the cycle

    q1 --(query odometry)--> q2 --(loop)--> r2 --(reference odometry)--> r1 --(loop)--> q1

composes to the identity. Its error is ``e = Log(T_q1q2 ⊕ T_r2r1)`` (the loops' measured value is
the identity), a tangent vector ``(x m, y m, theta rad)`` in the frame of the cycle's start pose
``q1``, and the pair is consistent when the squared Mahalanobis norm ``eᵀ Σ⁻¹ e`` is below
``chi2.ppf(config.pcm.probability, 3)``.

Noise model (first order, the one the merged pose graph uses, :mod:`deformap.posegraph`): odometry
step ``i`` is ``between(x_i, x_{i+1}) = u_i ⊕ Exp(ε_i)``, ``ε_i ~ N(0, odometry_cov[i])`` in the
frame of pose ``i+1``; a loop ``(q, r)`` is ``between(x_q, x_r) = Exp(l)``, ``l ~ N(0, L)``,
``L = diag(σ_xy², σ_xy², σ_θ²)``, the config's loop model (:class:`deformap.loopmodel.LoopModel`).
Moving every perturbation to the left of the chain with the SE(2) adjoint,
``T_ab = Exp(Σ_i Ad(P_a⁻¹ P_{i+1}) ε_i) ⊕ T̄_ab`` for a chain of map-frame poses ``P``, so its
covariance in the frame of its start is ``Ad(P_a⁻¹) M_ab Ad(P_a⁻¹)ᵀ`` with
``M_ab = Σ_{i=a}^{b-1} Ad(P_{i+1}) Σ_i Ad(P_{i+1})ᵀ``: a difference of prefix sums in the map frame.
The same ``M`` serves the chain walked backwards (from ``b`` to ``a``, in the frame of ``b``:
``Ad(P_b⁻¹) M_ab Ad(P_b⁻¹)ᵀ``), so each pair costs O(1) after an O(N) pass over each map
(:func:`chain_covariance`). The cycle's covariance in the frame of ``q1`` is then

    Σ = Σ_A + Ad(Ā) (L + Σ_B) Ad(Ā)ᵀ + Ad(C̄) L Ad(C̄)ᵀ

with ``A = T_q1q2`` (query), ``B = T_r2r1`` (reference, in the frame of ``r2``) and ``C = A ⊕ B``.

The chains are the dead reckoning of each map's odometry (not its ``poses`` field), so the test
measures exactly what the merged graph's odometry factors say. Everything is vectorised over
pairs; nothing here reads files or knows of hypotheses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from deformap.geometry import se2
from deformap.config import Config
from deformap.loopmodel import chi2_bound
from deformap.maps import Map

CYCLE_DOF = 3
"""Degrees of freedom of an SE(2) cycle error (x, y, theta)."""
BLOCK_PAIRS = 100_000
"""Pairs per vectorised block in :func:`consistency_matrix` (small enough for the CPU cache's
benefit, large enough to amortise numpy's per-call cost; about 30 MB of temporaries)."""


@dataclass(frozen=True, eq=False)
class ChainCovariance:
    """The prefix structure of one map's odometry chain.

    Attributes:
        poses: (N, 3) dead reckoning of the odometry (metres, radians) in a frame of the chain's
            own (the map's frame up to a rigid motion).
        prefix: (N, 3, 3) ``prefix[k] = Σ_{i<k} Ad(P_{i+1}) Σ_i Ad(P_{i+1})ᵀ``: the covariance of
            the first ``k`` steps carried into the map frame (m², m·rad, rad²); ``prefix[0] = 0``.
    """

    poses: NDArray[np.float64]
    prefix: NDArray[np.float64]

    def __len__(self) -> int:
        return int(self.poses.shape[0])

    def relative(self, start: NDArray[np.int64], end: NDArray[np.int64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The chain from pose ``start`` to pose ``end`` (either order), for (m,) index arrays.

        Returns ``(T, cov)``: (m, 3) relative poses ``T = P_start⁻¹ ⊕ P_end`` and their (m, 3, 3)
        covariances, left perturbations in the frame of pose ``start``.
        """
        lo, hi = np.minimum(start, end), np.maximum(start, end)
        m_frame = self.prefix[hi] - self.prefix[lo]
        to_start = se2.adjoint(se2.inverse(self.poses[start]))
        cov = to_start @ m_frame @ np.swapaxes(to_start, -1, -2)
        return se2.between(self.poses[start], self.poses[end]), cov


def chain_covariance(m: Map) -> ChainCovariance:
    """The prefix sums of ``m``'s odometry covariances carried into its map frame (O(N)).

    The chain starts at the origin and is then translated so its mean position is the origin:
    any frame gives the same test, and short lever arms keep the prefix sums' rounding small.
    """
    return chain_from_odometry(m.odometry, m.odometry_cov)


def chain_from_odometry(odometry: NDArray[np.float64], odometry_cov: NDArray[np.float64]) -> ChainCovariance:
    """:func:`chain_covariance` of a bare chain: (N-1, 3) steps (pose ``i+1`` in the frame of pose
    ``i``, metres, radians) and their (N-1, 3, 3) covariances (right perturbations, frame of ``i+1``)."""
    poses = se2.integrate(odometry)
    poses[:, :2] -= poses[:, :2].mean(axis=0)
    if poses.shape[0] == 1:
        return ChainCovariance(poses=poses, prefix=np.zeros((1, 3, 3)))
    ad = se2.adjoint(poses[1:])
    steps = ad @ odometry_cov @ np.swapaxes(ad, -1, -2)
    prefix = np.concatenate([np.zeros((1, 3, 3)), np.cumsum(steps, axis=0)])
    return ChainCovariance(poses=poses, prefix=prefix)


def loop_covariance(config: Config) -> NDArray[np.float64]:
    """(3, 3) covariance of one loop constraint (m², rad²), as in the merged pose graph."""
    return config.loops.covariance()


def threshold(config: Config) -> float:
    """The chi-square bound (3 dof) on the squared Mahalanobis norm at ``config.pcm.probability``."""
    return chi2_bound(config.pcm.probability, CYCLE_DOF)


def _pairs(name: str, pairs: ArrayLike, query_size: int, reference_size: int) -> NDArray[np.int64]:
    p = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    if p.size and (p.min() < 0 or p[:, 0].max() >= query_size or p[:, 1].max() >= reference_size):
        raise ValueError(f"{name}: index out of range for maps of {query_size} query and "
                         f"{reference_size} reference poses")
    return p


def _chains_and_pairs(query: Map | ChainCovariance, reference: Map | ChainCovariance, a_pairs: ArrayLike,
                      b_pairs: ArrayLike) -> tuple[ChainCovariance, ChainCovariance, NDArray[np.int64], NDArray[np.int64]]:
    """Both maps' chain covariances and the two (m, 2) pair arrays, checked to match."""
    qc = query if isinstance(query, ChainCovariance) else chain_covariance(query)
    rc = reference if isinstance(reference, ChainCovariance) else chain_covariance(reference)
    a = _pairs("a_pairs", a_pairs, len(qc), len(rc))
    b = _pairs("b_pairs", b_pairs, len(qc), len(rc))
    if a.shape != b.shape:
        raise ValueError(f"a_pairs and b_pairs: shapes differ, {a.shape} and {b.shape}")
    return qc, rc, a, b


def cycle_errors(
    query: Map | ChainCovariance,
    reference: Map | ChainCovariance,
    a_pairs: ArrayLike,
    b_pairs: ArrayLike,
    config: Config,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Cycle error and its covariance for each pair of correspondences ``a_pairs[k]``, ``b_pairs[k]``.

    Args:
        query, reference: the maps, or their :func:`chain_covariance` (to reuse it across calls).
        a_pairs, b_pairs: (m, 2) correspondences (query index, reference index): ``(q1, r1)`` and
            ``(q2, r2)``.
        config: the loop sigmas.

    Returns:
        ``(errors, covariances)``: (m, 3) ``Log(T_q1q2 ⊕ T_r2r1)`` (x m, y m, theta rad, in the
        frame of query pose ``q1``) and (m, 3, 3) their covariances in the same frame.
    """
    qc, rc, a, b = _chains_and_pairs(query, reference, a_pairs, b_pairs)
    t_a, cov_a = qc.relative(a[:, 0], b[:, 0])  # q1 -> q2, frame of q1
    t_b, cov_b = rc.relative(b[:, 1], a[:, 1])  # r2 -> r1, frame of r2 (= q2 through the loop)
    cycle = se2.compose(t_a, t_b)
    loop = loop_covariance(config)
    ad_a, ad_c = se2.adjoint(t_a), se2.adjoint(cycle)
    cov = (cov_a + ad_a @ (loop + cov_b) @ np.swapaxes(ad_a, -1, -2)
           + ad_c @ loop @ np.swapaxes(ad_c, -1, -2))
    return se2.logmap(cycle), cov


def _sym(m: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
    """The six distinct entries (xx, xy, xθ, yy, yθ, θθ) of (..., 3, 3) symmetric matrices."""
    return m[..., 0, 0], m[..., 0, 1], m[..., 0, 2], m[..., 1, 1], m[..., 1, 2], m[..., 2, 2]


@dataclass(frozen=True, eq=False)
class _PerCorrespondence:
    """What the pairwise test needs of each correspondence (q, r), gathered once (n entries each).

    Frames: ``W`` is the query chain's frame, ``V`` the reference chain's (see
    :class:`ChainCovariance`). ``align`` is ``G = P_q ⊕ P_r⁻¹`` (V -> W, the rigid alignment the
    correspondence claims); ``sq``/``sr`` the prefix sums at q and r; ``lq`` a loop's covariance
    carried from pose q into W, ``lr`` from pose r into V.
    """

    q: NDArray[np.int64]
    r: NDArray[np.int64]
    pq: NDArray[np.float64]
    pr: NDArray[np.float64]
    align: NDArray[np.float64]
    sq: tuple[NDArray[np.float64], ...]
    sr: tuple[NDArray[np.float64], ...]
    lq: tuple[NDArray[np.float64], ...]
    lr: tuple[NDArray[np.float64], ...]

    @classmethod
    def gather(cls, qc: ChainCovariance, rc: ChainCovariance, p: NDArray[np.int64], loop: NDArray[np.float64]) -> _PerCorrespondence:
        pq, pr = qc.poses[p[:, 0]], rc.poses[p[:, 1]]
        adq, adr = se2.adjoint(pq), se2.adjoint(pr)
        return cls(
            q=p[:, 0], r=p[:, 1], pq=pq, pr=pr, align=se2.compose(pq, se2.inverse(pr)),
            sq=_sym(qc.prefix[p[:, 0]]), sr=_sym(rc.prefix[p[:, 1]]),
            lq=_sym(adq @ loop @ np.swapaxes(adq, -1, -2)), lr=_sym(adr @ loop @ np.swapaxes(adr, -1, -2)),
        )


def _mahalanobis_sq_indexed(c: _PerCorrespondence, i: NDArray[np.int64], j: NDArray[np.int64]) -> NDArray[np.float64]:
    """Squared norms for correspondence pairs (i as (q1, r1), j as (q2, r2)), in the frame W.

    The covariance of :func:`cycle_errors` carried into W by ``Ad(P_q1)`` is
    ``X + Ad(G_j) Y Ad(G_j)ᵀ`` with ``X = M_Q + Ad(P_q2) L Ad(P_q2)ᵀ`` and
    ``Y = M_R + Ad(P_r1) L Ad(P_r1)ᵀ`` (``P_q1 ⊕ C̄ = G_j ⊕ P_r1``), and the error is
    ``Ad(P_q1) Log(C̄)``; the norm is frame-invariant. Written out entry by entry on flat arrays
    (six entries of a symmetric 3×3, the adjugate for its inverse): several times faster than
    batched 3×3 products, which matters at millions of pairs.
    """
    s_q = np.sign(c.q[j] - c.q[i]).astype(np.float64)  # M = |S[q2] - S[q1]|, S grows along the chain
    s_r = np.sign(c.r[j] - c.r[i]).astype(np.float64)
    x = [s_q * (a[j] - a[i]) + lq[j] for a, lq in zip(c.sq, c.lq)]
    pxx, pxy, bx, pyy, by, cc = (s_r * (a[j] - a[i]) + lr[i] for a, lr in zip(c.sr, c.lr))
    g = c.align[j]
    cos, sin, tx, ty = np.cos(g[:, 2]), np.sin(g[:, 2]), g[:, 1], -g[:, 0]  # Ad(G) = [[R, t], [0, 1]]
    rb_x, rb_y = cos * bx - sin * by, sin * bx + cos * by
    rp00, rp01 = cos * pxx - sin * pxy, cos * pxy - sin * pyy
    rp10, rp11 = sin * pxx + cos * pxy, sin * pxy + cos * pyy
    a = x[0] + rp00 * cos - rp01 * sin + 2.0 * rb_x * tx + cc * tx * tx
    b = x[1] + rp00 * sin + rp01 * cos + rb_x * ty + tx * rb_y + cc * tx * ty
    d = x[3] + rp10 * sin + rp11 * cos + 2.0 * rb_y * ty + cc * ty * ty
    e02 = x[2] + rb_x + cc * tx
    e12 = x[4] + rb_y + cc * ty
    f = x[5] + cc
    # Error: C̄ = P_q1⁻¹ ⊕ G_j ⊕ P_r1, its Log carried into W by Ad(P_q1).
    log = se2.logmap(se2.between(c.pq[i], se2.compose(g, c.pr[i])))
    p1 = c.pq[i]
    c1, s1 = np.cos(p1[:, 2]), np.sin(p1[:, 2])
    ex = c1 * log[:, 0] - s1 * log[:, 1] + p1[:, 1] * log[:, 2]
    ey = s1 * log[:, 0] + c1 * log[:, 1] - p1[:, 0] * log[:, 2]
    ez = log[:, 2]
    a00, a01, a02 = d * f - e12 * e12, e02 * e12 - b * f, b * e12 - e02 * d
    a11, a12, a22 = a * f - e02 * e02, b * e02 - a * e12, a * d - b * b
    det = a * a00 + b * a01 + e02 * a02
    quad = a00 * ex * ex + a11 * ey * ey + a22 * ez * ez + 2.0 * (a01 * ex * ey + a02 * ex * ez + a12 * ey * ez)
    return quad / det


def pairwise_mahalanobis_sq(
    query: Map | ChainCovariance,
    reference: Map | ChainCovariance,
    a_pairs: ArrayLike,
    b_pairs: ArrayLike,
    config: Config,
) -> NDArray[np.float64]:
    """(m,) squared Mahalanobis norm (dimensionless) of each pair's cycle error ``Log(T_q1q2 ⊕ T_r2r1)``
    under its covariance (see the module docstring; arguments as :func:`cycle_errors`, which
    computes the same quantities matrix by matrix)."""
    qc, rc, a, b = _chains_and_pairs(query, reference, a_pairs, b_pairs)
    per = _PerCorrespondence.gather(qc, rc, np.vstack([a, b]), loop_covariance(config))
    k = np.arange(a.shape[0])
    return _mahalanobis_sq_indexed(per, k, k + a.shape[0])


def consistency_matrix(query: Map, reference: Map, pairs: ArrayLike, config: Config) -> NDArray[np.bool_]:
    """(n, n) symmetric boolean matrix: ``out[i, j]`` iff correspondences ``pairs[i]`` and
    ``pairs[j]`` pass the pairwise test (squared Mahalanobis norm at most :func:`threshold`).

    The diagonal is True (a correspondence is consistent with itself). The test is computed once
    per unordered pair, for ``i < j`` with ``pairs[i]`` as ``(q1, r1)``; it is symmetric up to
    first order. Cost: O(n²) small 3×3 products, in blocks of :data:`BLOCK_PAIRS` pairs.
    """
    qc, rc = chain_covariance(query), chain_covariance(reference)
    p = _pairs("pairs", pairs, len(qc), len(rc))
    n = p.shape[0]
    out = np.eye(n, dtype=bool)
    if n < 2:
        return out
    bound = threshold(config)
    per = _PerCorrespondence.gather(qc, rc, p, loop_covariance(config))
    rows, cols = np.triu_indices(n, k=1)
    for start in range(0, rows.size, BLOCK_PAIRS):
        i, j = rows[start : start + BLOCK_PAIRS], cols[start : start + BLOCK_PAIRS]
        ok = _mahalanobis_sq_indexed(per, i, j) <= bound
        out[i[ok], j[ok]] = True
        out[j[ok], i[ok]] = True
    return out


class PairTests:
    """The pairwise test on index pairs of one fixed correspondence set, for callers that test
    many overlapping subsets of it (the per-correspondence quantities are gathered once).

    ``mahalanobis_sq(i, j)`` equals :func:`pairwise_mahalanobis_sq` of ``pairs[i]`` against
    ``pairs[j]``, and for ``i < j`` the entry :func:`consistency_matrix` tests.
    """

    def __init__(self, query: ChainCovariance, reference: ChainCovariance, pairs: ArrayLike, config: Config) -> None:
        self.pairs = _pairs("pairs", pairs, len(query), len(reference))
        self._per = _PerCorrespondence.gather(query, reference, self.pairs, loop_covariance(config))

    def mahalanobis_sq(self, i: ArrayLike, j: ArrayLike) -> NDArray[np.float64]:
        """(m,) squared norms of the cycles of ``pairs[i]`` (as (q1, r1)) with ``pairs[j]``."""
        return _mahalanobis_sq_indexed(self._per, np.asarray(i, dtype=np.int64), np.asarray(j, dtype=np.int64))
