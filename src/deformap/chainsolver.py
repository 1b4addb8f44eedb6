"""An exact Gauss-Newton solver for the merged pose graph that exploits its shape: two odometry
chains joined by a few loop factors (docs/rerank.md, "The chain solver").

It minimises the same cost as the gtsam graph of :mod:`deformap.posegraph` (gtsam's
``BetweenFactorPose2`` and ``PriorFactorPose2`` errors, ``Log(z⁻¹ ⊕ x_i⁻¹ ⊕ x_j)`` whitened by each
factor's covariance) with the same iteration and stopping rules, but solves each Gauss-Newton
step in time linear in the poses and cubic only in the number of loop endpoints:

1. **Free ends are exact.** Poses of a chain before its first or after its last loop endpoint (and
   the reference poses before its first endpoint, held only by the gauge prior) are touched by
   odometry alone, so at the optimum their odometry residuals are zero: they are the dead
   reckoning of their chain from the nearest endpoint. Only the *core* between a chain's first and
   last endpoint is iterated; the ends are recomposed once at the end, and a final rigid motion
   puts reference pose 0 on its prior (the cost is invariant under rigid motions, so the prior's
   residual is zero at the optimum).
2. **Segments are eliminated exactly in each linearised step.** Between two consecutive endpoints
   of a chain the linearised odometry residuals ``r_k = J_r(e_k)⁻¹ (δ_{k+1} - Ad(h_k⁻¹) δ_k) + e_k``
   chain the increments: ``δ_m = Ad(x_m⁻¹ x_a) δ_a + Σ_{k<m} Ad(x_m⁻¹ x_{k+1}) J_r(e_k) (r_k - e_k)``.
   Minimising the segment's cost for given end increments ``δ_a, δ_b`` is a least-norm problem
   with one 3-vector constraint; it leaves one effective factor on ``(δ_a, δ_b)``: residual
   ``δ_b - Ad(x_b⁻¹ x_a) δ_a + Σ G_k e_k`` with covariance ``Σ G_k Σ_k G_kᵀ``,
   ``G_k = Ad(x_b⁻¹ x_{k+1}) J_r(e_k)``. Every sum is a vectorised reduction over the steps.
3. The endpoint increments come from one Cholesky of ``3·(endpoints - 1)`` unknowns (the
   first reference endpoint is held fixed: the gauge): dense for small systems, banded for large
   ones (their endpoint blocks ordered along the overlap by reverse Cuthill-McKee, so each couples
   only to near neighbours; sparse LU when the band is too wide), the segment interiors from the
   same formula (a cumulative sum), and each pose is retracted by ``x ⊕ Exp(δ)`` as gtsam does.

Nothing is approximated: each step is the Gauss-Newton step of the full graph. The solver reports
a numerical failure (a non-positive-definite reduced system, a non-finite value) instead of
raising, so :class:`deformap.posegraph.MergedPoseGraph` can hand the solve to gtsam.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.lapack import dpbtrf, dpbtrs, dpotrf, dpotrs
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import reverse_cuthill_mckee

from deformap import lie2, se2

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class ChainValues:
    """Merged poses as arrays: the chain solver's counterpart of gtsam ``Values``.

    Attributes:
        query: (Q, 3) merged query poses in the reference frame (metres, radians).
        reference: (R, 3) merged reference poses in the reference frame.
        cost_prefix: cumulative odometry cost of each chain (``prefix[k]`` = cost of steps
            0..k-1), filled by the solver on first use: a parent's children then price the factors
            outside their cores without re-evaluating them.
    """

    query: FloatArray
    reference: FloatArray
    cost_prefix: tuple[FloatArray, FloatArray] | None = field(default=None, repr=False)


@dataclass(frozen=True)
class ChainOutcome:
    """One chain solve: the poses (None if failed), why it failed, iterations and errors.

    ``kind`` is ``"ok"``, ``"indeterminate"``, ``"non-finite"``, ``"diverged"`` or
    ``"max-iterations"``; ``failed`` is the message (None when ok). ``last`` holds the last
    iterate of a solve stopped by the iteration cap (None otherwise), for callers that judge it
    themselves (``robust_accept_capped``).
    """

    values: ChainValues | None
    kind: str
    failed: str | None
    iterations: int
    initial_error: float
    final_error: float
    last: ChainValues | None = None


class _Chain:
    """One map's odometry: measurements, covariances, information and dead reckoning."""

    def __init__(self, odometry: FloatArray, cov: FloatArray) -> None:
        self.z = np.asarray(odometry, dtype=np.float64).reshape(-1, 3)
        self.cov = np.asarray(cov, dtype=np.float64).reshape(-1, 3, 3)
        self.info = np.linalg.inv(self.cov) if self.cov.size else np.zeros((0, 3, 3))
        # Diagonal covariances (the usual case) take a cheaper path through each step.
        self.diagonal = bool(np.all(self.cov * (1.0 - np.eye(3)) == 0.0))
        self.cov_diag = np.ascontiguousarray(np.diagonal(self.cov, axis1=1, axis2=2))
        self.info_diag = np.ascontiguousarray(np.diagonal(self.info, axis1=1, axis2=2))
        self.z_cos, self.z_sin = np.cos(self.z[:, 2]), np.sin(self.z[:, 2])
        self.dead_reckoning = se2.integrate(self.z) if self.z.size else np.zeros((1, 3))
        self.size = self.z.shape[0] + 1

    def error(self, poses: FloatArray, lo: int, hi: int) -> float:
        """Half the squared whitened odometry residuals of steps lo..hi-1."""
        if hi <= lo:
            return 0.0
        e = lie2.log(lie2.between(self.z[lo:hi], lie2.between(poses[lo:hi], poses[lo + 1 : hi + 1])))
        return 0.5 * float(np.einsum("ni,nij,nj->", e, self.info[lo:hi], e))

    def step_costs(self, poses: FloatArray) -> FloatArray:
        """Half the squared whitened odometry residual of every step (n-1,)."""
        if self.size < 2:
            return np.zeros(0)
        e = lie2.log(lie2.between(self.z, lie2.between(poses[:-1], poses[1:])))
        if self.diagonal:
            return 0.5 * np.einsum("ni,ni->n", e * e, self.info_diag)
        return 0.5 * np.einsum("ni,nij,nj->n", e, self.info, e)


class _Plan:
    """What is fixed during one solve, as index arrays over the *core*: the query's poses between
    its first and last loop endpoint, then the reference's, concatenated (local indices).

    Rows of the residual arrays: the core's odometry steps (query's, then reference's), then the
    loops. Blocks of the reduced system: the query's endpoints, then the reference's; the first
    reference endpoint is the gauge (held fixed).
    """

    def __init__(self, constraints: NDArray[np.int64], query: _Chain, reference: _Chain, loop_info: FloatArray,
                 loop_cov: FloatArray, loop_diagonal: bool) -> None:
        q_sep, r_sep = np.unique(constraints[:, 0]), np.unique(constraints[:, 1])
        self.q_lo, self.q_hi = int(q_sep[0]), int(q_sep[-1])
        self.r_lo, self.r_hi = int(r_sep[0]), int(r_sep[-1])
        nq, nr = self.q_hi - self.q_lo + 1, self.r_hi - self.r_lo + 1
        self.nq, self.n = nq, nq + nr
        sep_local = np.concatenate([q_sep - self.q_lo, nq + r_sep - self.r_lo]).astype(np.intp)
        self.sep_local = sep_local
        self.blocks = sep_local.size
        self.gauge = q_sep.size
        # Odometry steps of the core: step i joins local poses i and i + 1.
        steps = np.concatenate([np.arange(nq - 1), nq + np.arange(nr - 1)]).astype(np.intp)
        self.steps = steps.size
        self.step_from = steps
        # Segment of each step: between consecutive endpoints of its chain (never across chains,
        # as a chain's last endpoint is its last core pose).
        seg = np.searchsorted(sep_local, steps + 1) - 1
        self.seg = seg
        chain_break = q_sep.size - 1  # the (empty) "segment" from the query's last to the reference's first
        self.seg_a = np.delete(np.arange(self.blocks - 1), chain_break)  # every other one holds steps
        self.seg_b = self.seg_a + 1
        # Renumber segments 0..S-1 in step order for the reductions.
        self.seg_of_step = np.searchsorted(self.seg_a, seg)
        self.starts = np.searchsorted(seg, self.seg_a).astype(np.intp)
        self.seg_end = sep_local[seg + 1]  # local index of each step's segment end
        self.seg_a_local, self.seg_b_local = sep_local[self.seg_a], sep_local[self.seg_b]
        # Residual rows: odometry then loops, as (from, to) local indices with measurements.
        q_loc = (constraints[:, 0] - self.q_lo).astype(np.intp)
        r_loc = (nq + constraints[:, 1] - self.r_lo).astype(np.intp)
        self.loops = constraints.shape[0]
        self.row_from = np.concatenate([steps, q_loc])
        self.row_to = np.concatenate([steps + 1, r_loc])
        ql, qh, rl, rh, loops = self.q_lo, self.q_hi, self.r_lo, self.r_hi, self.loops
        self.z = np.concatenate([query.z[ql:qh], reference.z[rl:rh], np.zeros((loops, 3))])
        self.z_cos = np.concatenate([query.z_cos[ql:qh], reference.z_cos[rl:rh], np.ones(loops)])
        self.z_sin = np.concatenate([query.z_sin[ql:qh], reference.z_sin[rl:rh], np.zeros(loops)])
        diagonal = query.diagonal and reference.diagonal and loop_diagonal
        if diagonal:
            # Diagonal information of every row: the cost is one dot product, Σ_eff six sums.
            self.cov_diag = np.concatenate([query.cov_diag[ql:qh], reference.cov_diag[rl:rh]])
            self.info_diag = np.concatenate([query.info_diag[ql:qh], reference.info_diag[rl:rh],
                                             np.broadcast_to(np.diag(loop_info), (loops, 3))]).ravel()
            self.cov = self.info = None
        else:
            self.cov_diag = self.info_diag = None
            self.cov = np.concatenate([query.cov[ql:qh], reference.cov[rl:rh]])
            self.info = np.concatenate([query.info[ql:qh], reference.info[rl:rh],
                                        np.broadcast_to(loop_info, (loops, 3, 3))])
        self.q_block = np.searchsorted(q_sep, constraints[:, 0])
        self.r_block = q_sep.size + np.searchsorted(r_sep, constraints[:, 1])
        self.loop_info = loop_info
        self.loop_cov = loop_cov
        # Where each 3x3 block contribution lands in the reduced (gauge-free) Hessian and gradient,
        # in the order the step concatenates them, so assembly is one bincount each.
        # Binary factors of the reduced system: each segment's effective factor on (a, b), then
        # each loop on (q, r); Φ and the loops' Ad both come from Ad(x_b⁻¹ x_a) of these pairs.
        fa = np.concatenate([self.seg_a, self.q_block])
        fb = np.concatenate([self.seg_b, self.r_block])
        self.pair_from = np.concatenate([self.seg_b_local, r_loc])  # Ad(x_from⁻¹ x_to)
        self.pair_to = np.concatenate([self.seg_a_local, q_loc])
        self.segments = self.seg_a.size
        reduced = np.arange(self.blocks) - (np.arange(self.blocks) > self.gauge)  # block -> reduced block
        self.dim = 3 * (self.blocks - 1)
        self.fa, self.fb, self.reduced = fa, fb, reduced
        k3 = np.arange(3)

        def grad_entries(blocks):
            ok = (blocks != self.gauge)[:, None] & np.ones((1, 3), dtype=bool)
            return np.where(ok, 3 * reduced[blocks][:, None] + k3[None, :], -1).ravel()

        self.grad_groups = [grad_entries(fa), grad_entries(fb)]
        coupled = (fa != self.gauge) & (fb != self.gauge) & (fa != fb)
        self.couplings = (reduced[fa[coupled]], reduced[fb[coupled]])  # off-diagonal blocks of the system

    @functools.cached_property
    def hess_groups(self) -> list[NDArray[np.intp]]:
        """Where each entry of the step's block contributions lands in the reduced (gauge-free)
        Hessian, flat (-1: the gauge), in the step's order: J_aᵀWJ_a, J_bᵀWJ_b, J_aᵀWJ_b,
        J_bᵀWJ_a over the plan's factors (so the dense assembly is one bincount)."""
        fa, fb, reduced, k3 = self.fa, self.fb, self.reduced, np.arange(3)

        def hess_entries(rows, cols):
            r_idx = 3 * reduced[rows][:, None, None] + k3[None, :, None]
            c_idx = 3 * reduced[cols][:, None, None] + k3[None, None, :]
            ok = ((rows != self.gauge) & (cols != self.gauge))[:, None, None] & np.ones((1, 3, 3), dtype=bool)
            return np.where(ok, r_idx * self.dim + c_idx, -1).ravel()

        return [hess_entries(fa, fa), hess_entries(fb, fb), hess_entries(fa, fb), hess_entries(fb, fa)]

    @functools.cached_property
    def band(self) -> _Band | None:
        """This plan's banded layout of its reduced system (computed once per plan: the pattern is
        fixed during the solve); None when the band would be too wide."""
        return _Band.of(self)


class _Batch:
    """Several plans solved together: one vectorised pass per step for all of them (the children
    of one preemption round are independent), each with its own reduced system.

    Rows: the odometry steps of every plan (plan after plan), then the loops of every plan.
    Binary factors (segments and loops) plan after plan, each plan's segments before its loops.
    """

    def __init__(self, plans: list[_Plan]) -> None:
        self.plans = plans
        pose_off = np.cumsum([0] + [p.n for p in plans])
        step_off = np.cumsum([0] + [p.steps for p in plans])
        loop_off = np.cumsum([0] + [p.loops for p in plans])
        seg_off = np.cumsum([0] + [p.segments for p in plans])
        block_off = np.cumsum([0] + [p.blocks for p in plans])
        fac_off = np.cumsum([0] + [p.segments + p.loops for p in plans])
        self.n, self.steps, self.loops = int(pose_off[-1]), int(step_off[-1]), int(loop_off[-1])
        self.segments, self.blocks = int(seg_off[-1]), int(block_off[-1])
        self.factors = int(fac_off[-1])
        ns = [p.steps for p in plans]

        def cat(parts, empty_shape=(0,), dtype=np.intp):
            parts = [q for q in parts if q.size]
            return np.concatenate(parts) if parts else np.zeros(empty_shape, dtype=dtype)

        self.step_from = cat([p.step_from + o for p, o in zip(plans, pose_off)])
        odo_to = self.step_from + 1
        loop_from = cat([p.row_from[p.steps :] + o for p, o in zip(plans, pose_off)])
        loop_to = cat([p.row_to[p.steps :] + o for p, o in zip(plans, pose_off)])
        self.row_from = np.concatenate([self.step_from, loop_from])
        self.row_to = np.concatenate([odo_to, loop_to])
        self.row_problem = np.concatenate([np.repeat(np.arange(len(plans)), ns),
                                           np.repeat(np.arange(len(plans)), [p.loops for p in plans])])
        for name in ("z", "z_cos", "z_sin"):
            arrays = [getattr(p, name) for p in plans]
            setattr(self, name, np.concatenate([a[:k] for a, k in zip(arrays, ns)]
                                               + [a[k:] for a, k in zip(arrays, ns)]))
        diagonal = all(p.cov_diag is not None for p in plans)
        if diagonal:
            self.cov_diag = np.concatenate([p.cov_diag for p in plans])
            d3 = [p.info_diag.reshape(-1, 3) for p in plans]
            self.info_diag = np.concatenate([a[:k] for a, k in zip(d3, ns)] + [a[k:] for a, k in zip(d3, ns)]).ravel()
            self.cov = self.info = None
        else:
            self.cov_diag = self.info_diag = None
            self.cov = np.concatenate([p.cov if p.cov is not None else _full(p.cov_diag) for p in plans])
            infos = [p.info if p.info is not None else _full(p.info_diag.reshape(-1, 3)) for p in plans]
            self.info = np.concatenate([a[:k] for a, k in zip(infos, ns)] + [a[k:] for a, k in zip(infos, ns)])
        self.seg_end = cat([p.seg_end + o for p, o in zip(plans, pose_off)])
        self.starts = cat([p.starts + o for p, o in zip(plans, step_off)])
        self.seg_of_step = cat([p.seg_of_step + o for p, o in zip(plans, seg_off)])
        self.seg_a = cat([p.seg_a + o for p, o in zip(plans, block_off)])
        self.seg_b = self.seg_a + 1
        self.sep_local = cat([p.sep_local + o for p, o in zip(plans, pose_off)])
        self.pair_from = cat([p.pair_from + o for p, o in zip(plans, pose_off)])
        self.pair_to = cat([p.pair_to + o for p, o in zip(plans, pose_off)])
        self.seg_factor = cat([np.arange(p.segments) + o for p, o in zip(plans, fac_off)])
        self.loop_factor = cat([p.segments + np.arange(p.loops) + o for p, o in zip(plans, fac_off)])
        self.loop_info = plans[0].loop_info
        self.loop_diagonal = bool(np.all(self.loop_info == np.diag(np.diag(self.loop_info))))
        dims = [p.dim for p in plans]
        # Small reduced systems (every problem of the paper's methods: 3·(2L - 1) unknowns for
        # L <= 11 constraints) are dense; large ones (methods that add hundreds of loops) sparse.
        self.sparse = [d > DENSE_MAX_UNKNOWNS for d in dims]
        self.any_sparse = any(self.sparse)
        self.hess_off = np.cumsum([0] + [0 if sp else d * d for d, sp in zip(dims, self.sparse)])
        self.grad_off = np.cumsum([0] + dims)
        self.dims = dims
        spill_h, spill_g = int(self.hess_off[-1]), int(self.grad_off[-1])
        # Dense systems: one bincount of the contributions into their Hessians. Large ones are
        # assembled into their band (or, failing that, a sparse matrix) per problem.
        self.hess_index = None if all(self.sparse) else np.concatenate([
            np.full(p.fa.size * 9, spill_h) if sp else np.where(p.hess_groups[g] >= 0, p.hess_groups[g] + o, spill_h)
            for g in range(4) for p, o, sp in zip(plans, self.hess_off, self.sparse)])
        self._sparse_entries: dict[int, tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]]] = {}
        self.bands: dict[int, tuple[_Band, NDArray[np.intp]] | None] = {}
        for k, sp in enumerate(self.sparse):
            if sp:
                band = plans[k].band
                self.bands[k] = None if band is None else (band, band.positions(self.factors, int(fac_off[k])))
        self._fac_off = fac_off
        self.grad_index = np.concatenate([np.where(p.grad_groups[g] >= 0, p.grad_groups[g] + o, spill_g)
                                          for g in range(2) for p, o in zip(plans, self.grad_off)])
        self.free_block = np.ones(self.blocks, dtype=bool)
        self.free_block[block_off[:-1] + np.array([p.gauge for p in plans], dtype=np.intp)] = False
        self.pose_off, self.step_off, self.loop_off = pose_off, step_off, loop_off

    def sparse_entries(self, k: int) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]]:
        """Problem k's reduced system as (positions in the flat block contributions, rows, cols)."""
        if k not in self._sparse_entries:
            plan, nf, off = self.plans[k], self.factors, int(self._fac_off[k])
            pos, local = [], []
            for g in range(4):
                entries = plan.hess_groups[g]
                ok = np.flatnonzero(entries >= 0)
                pos.append((g * nf + off) * 9 + ok)
                local.append(entries[ok])
            p, loc = np.concatenate(pos), np.concatenate(local)
            self._sparse_entries[k] = (p, loc // plan.dim, loc % plan.dim)
        return self._sparse_entries[k]

    def rows_of(self, k: int) -> NDArray[np.intp]:
        """Problem k's rows of the batch's residual array, in its plan's order (odometry, loops)."""
        return np.concatenate([np.arange(self.step_off[k], self.step_off[k + 1]),
                               self.steps + np.arange(self.loop_off[k], self.loop_off[k + 1])])


DENSE_MAX_UNKNOWNS = 150
"""Reduced systems up to this many unknowns are factorised dense (LAPACK), larger ones sparse."""
BAND_MAX_WIDTH = 240
"""Largest half-bandwidth (unknowns) of a large reduced system, after the reverse Cuthill-McKee
ordering of its blocks, that is factorised as a band (LAPACK ``dpbtrf``: O(n·w²)); a wider one
(loops that tie far-apart stretches of the chains together) goes to the general sparse LU."""


@dataclass(frozen=True, eq=False)
class _Band:
    """Where a large reduced system's entries land in LAPACK's lower band storage after a
    symmetric reordering of its blocks that keeps the band narrow (reverse Cuthill-McKee).

    The reduced system of two chains tied by loops is a band once the endpoint blocks are ordered
    along the overlap: each block couples to its chain neighbours and to the blocks its loops
    reach, which lie close in that order. ``index[k]`` is the flat position in the (width + 1, dim)
    band of the k-th entry of the system's lower triangle, which comes from the step's block
    contribution of group ``group[k]`` (J_aᵀWJ_a, J_bᵀWJ_b, J_aᵀWJ_b, J_bᵀWJ_a), entry
    ``local[k] = 9 · factor + (0..8)`` of the plan's factors; ``perm`` maps band rows to the
    system's unknowns.
    """

    dim: int
    width: int
    perm: NDArray[np.intp]
    index: NDArray[np.intp]
    group: NDArray[np.intp]
    local: NDArray[np.intp]

    @classmethod
    def of(cls, plan: _Plan) -> _Band | None:
        dim, nb = plan.dim, plan.dim // 3
        ba, bb = plan.couplings
        # The block pattern as CSR (both triangles), built directly: rows sorted by a stable sort.
        rows, cols = np.concatenate([ba, bb]), np.concatenate([bb, ba])
        order = np.argsort(rows, kind="stable")
        indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=nb))]).astype(np.int32)
        pattern = csr_matrix((np.ones(rows.size, dtype=np.int8), cols[order].astype(np.int32), indptr), shape=(nb, nb))
        block_order = np.asarray(reverse_cuthill_mckee(pattern, symmetric_mode=True), dtype=np.intp)
        where = np.empty(nb, dtype=np.intp)
        where[block_order] = np.arange(nb)
        pa, pb = where[ba], where[bb]
        width = 3 * int(np.abs(pa - pb).max()) + 2 if ba.size else 2
        if width > BAND_MAX_WIDTH:
            return None
        fa, fb, gauge, reduced = plan.fa, plan.fb, plan.gauge, plan.reduced
        i3, j3 = np.arange(9) // 3, np.arange(9) % 3
        # Diagonal blocks (groups J_aᵀWJ_a, J_bᵀWJ_b): their lower triangles.
        tri = np.flatnonzero(i3 >= j3)
        fa_ok, fb_ok = np.flatnonzero(fa != gauge), np.flatnonzero(fb != gauge)
        diag_f = np.concatenate([fa_ok, fb_ok])
        diag_g = np.concatenate([np.zeros(fa_ok.size, dtype=np.intp), np.ones(fb_ok.size, dtype=np.intp)])
        diag_p = where[reduced[np.concatenate([fa[fa_ok], fb[fb_ok]])]]
        # Off-diagonal blocks: of J_aᵀWJ_b (a, b) and J_bᵀWJ_a (b, a), the one below the diagonal.
        off_f = np.flatnonzero((fa != gauge) & (fb != gauge))
        qa, qb = where[reduced[fa[off_f]]], where[reduced[fb[off_f]]]
        a_low = qa > qb
        off_g = np.where(a_low, 2, 3)
        hi, lo = np.where(a_low, qa, qb), np.where(a_low, qb, qa)
        d_row = 3 * diag_p[:, None] + i3[tri][None, :]
        d_col = 3 * diag_p[:, None] + j3[tri][None, :]
        o_row = 3 * hi[:, None] + i3[None, :]
        o_col = 3 * lo[:, None] + j3[None, :]
        index = np.concatenate([((d_row - d_col) * dim + d_col).ravel(), ((o_row - o_col) * dim + o_col).ravel()])
        group = np.concatenate([np.repeat(diag_g, tri.size), np.repeat(off_g, 9)])
        local = np.concatenate([(9 * diag_f[:, None] + tri[None, :]).ravel(), (9 * off_f[:, None] + np.arange(9)[None, :]).ravel()])
        return cls(dim, width, (3 * block_order[:, None] + np.arange(3)).ravel(), index, group, local)

    def positions(self, factors: int, offset: int) -> NDArray[np.intp]:
        """The entries' positions in a batch's flat block contributions (``factors`` binary
        factors in all, this problem's from ``offset``)."""
        return self.group * (9 * factors) + 9 * offset + self.local


def _band_solve(mats: FloatArray, band: _Band, pos: NDArray[np.intp], rhs: FloatArray, out: FloatArray) -> bool:
    """Solve one large reduced system by a banded Cholesky (its entries at ``pos`` of the flat
    block contributions); False when it is not numerically positive definite or not finite (the
    caller then takes the general sparse LU)."""
    dim = band.dim
    ab = np.bincount(band.index, weights=mats[pos], minlength=(band.width + 1) * dim).reshape(band.width + 1, dim)
    chol, info = dpbtrf(ab, lower=1, overwrite_ab=1)
    if info != 0:
        return False
    sol, info = dpbtrs(chol, rhs[band.perm], lower=1)
    if info != 0 or not np.isfinite(sol).all():
        return False
    out[band.perm] = sol
    return True


def _sparse_solve(mats: FloatArray, entries: tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]],
                  dim: int, rhs: FloatArray, out: FloatArray) -> str:
    """Solve one large reduced system from its scattered block entries (sparse LU, minimum
    degree ordering of the symmetric pattern); the solution goes to ``out[:dim]``."""
    from scipy.sparse import csc_matrix
    from scipy.sparse.linalg import splu

    pos, rows, cols = entries
    data = mats[pos]
    if not (np.isfinite(data).all() and np.isfinite(rhs).all()):
        return "non-finite"
    try:
        out[:dim] = splu(csc_matrix((data, (rows, cols)), shape=(dim, dim)), permc_spec="MMD_AT_PLUS_A").solve(rhs)
    except RuntimeError:  # an exactly singular factor
        return "indeterminate"
    return "ok" if np.isfinite(out[:dim]).all() else "indeterminate"


def _inverse_sym3(m: FloatArray) -> FloatArray | None:
    """Inverses of (n, 3, 3) symmetric matrices from their adjugates (one vectorised pass: far
    cheaper than a batched LU on 3x3s); None when one is singular (a zero determinant)."""
    a, b, c, d, e, f = m[:, 0, 0], m[:, 0, 1], m[:, 0, 2], m[:, 1, 1], m[:, 1, 2], m[:, 2, 2]
    a00, a01, a02 = d * f - e * e, c * e - b * f, b * e - c * d
    a11, a12, a22 = a * f - c * c, b * c - a * e, a * d - b * b
    det = a * a00 + b * a01 + c * a02
    if not np.all(det != 0.0):
        return None
    inv = 1.0 / det
    out = np.empty_like(m)
    out[:, 0, 0], out[:, 1, 1], out[:, 2, 2] = a00 * inv, a11 * inv, a22 * inv
    out[:, 0, 1] = out[:, 1, 0] = a01 * inv
    out[:, 0, 2] = out[:, 2, 0] = a02 * inv
    out[:, 1, 2] = out[:, 2, 1] = a12 * inv
    return out


def _blocks_general(plan: _Batch, phi: FloatArray, loop_ad: FloatArray, lam: FloatArray, j_inv: FloatArray,
                    s_seg: FloatArray, e_l: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The step's block contributions ``[J_aᵀWJ_a, J_bᵀWJ_b, J_aᵀWJ_b, J_bᵀWJ_a]`` (4·F, 3, 3)
    and gradients ``[J_aᵀWr, J_bᵀWr]`` (2·F, 3) of every binary factor, with each factor's
    (J_a, J_b, W, r) formed explicitly: a segment's is (-Φ, I, Σ_eff⁻¹, s); a loop's, e =
    Log(x_q⁻¹ x_r), is (-J_r(e)⁻¹ Ad(x_r⁻¹ x_q), J_r(e)⁻¹, W, e)."""
    seg_f, loop_f, nf = plan.seg_factor, plan.loop_factor, plan.factors
    j_a, j_b, info = np.empty((nf, 3, 3)), np.empty((nf, 3, 3)), np.empty((nf, 3, 3))
    res = np.empty((nf, 3))
    j_a[seg_f], j_a[loop_f] = -phi, -j_inv @ loop_ad
    j_b[seg_f], j_b[loop_f] = np.eye(3), j_inv
    info[seg_f], info[loop_f] = lam, plan.loop_info
    res[seg_f], res[loop_f] = s_seg, e_l
    ja_t_w, jb_t_w = j_a.transpose(0, 2, 1) @ info, j_b.transpose(0, 2, 1) @ info
    h_ab = ja_t_w @ j_b
    mats = np.concatenate([ja_t_w @ j_a, jb_t_w @ j_b, h_ab, h_ab.transpose(0, 2, 1)])
    grads = np.concatenate([np.einsum("nij,nj->ni", ja_t_w, res), np.einsum("nij,nj->ni", jb_t_w, res)])
    return mats, grads


def _blocks_by_shape(plan: _Batch, phi: FloatArray, loop_ad: FloatArray, lam: FloatArray, j_inv: FloatArray,
                     s_seg: FloatArray, e_l: FloatArray) -> tuple[FloatArray, FloatArray]:
    """:func:`_blocks_general`'s blocks and gradients (equal up to rounding) from the factors'
    shapes, with fewer 3x3 products: with a symmetric W and ``K = J_bᵀWJ_b``,
    a segment (J_a = -Φ, J_b = I, W = Λ) has K = Λ, KA = ΛΦ; a loop (J_a = -J Ad, J_b = J =
    J_r(e)⁻¹) has K = JᵀWJ, KA = K Ad; then J_aᵀWJ_a = Aᵀ KA, J_aᵀWJ_b = -KAᵀ, J_bᵀWJ_a = -KA,
    J_bᵀWr = g and J_aᵀWr = -Aᵀ g (A = Φ or Ad, g = Λ s or JᵀW e)."""
    seg_f, loop_f, nf = plan.seg_factor, plan.loop_factor, plan.factors
    if plan.loop_diagonal:
        w_j = np.diagonal(plan.loop_info)[None, :, None] * j_inv
    else:
        w_j = plan.loop_info @ j_inv
    k_mat, a_mat = np.empty((nf, 3, 3)), np.empty((nf, 3, 3))
    k_mat[seg_f], k_mat[loop_f] = lam, j_inv.transpose(0, 2, 1) @ w_j
    a_mat[seg_f], a_mat[loop_f] = phi, loop_ad
    ka = k_mat @ a_mat
    g_b = np.empty((nf, 3))
    g_b[seg_f] = np.einsum("nij,nj->ni", lam, s_seg)
    g_b[loop_f] = np.einsum("nji,nj->ni", w_j, e_l)
    mats = np.concatenate([a_mat.transpose(0, 2, 1) @ ka, k_mat, -ka.transpose(0, 2, 1), -ka])
    grads = np.concatenate([-np.einsum("nji,nj->ni", a_mat, g_b), g_b])
    return mats, grads


def _full(diag: FloatArray) -> FloatArray:
    out = np.zeros((diag.shape[0], 3, 3))
    out[:, [0, 1, 2], [0, 1, 2]] = diag
    return out


def _residuals(plan: _Batch, x: FloatArray, c: FloatArray, s: FloatArray
               ) -> tuple[FloatArray, FloatArray, tuple[FloatArray, FloatArray]]:
    """Every row's error ``Log(z⁻¹ ⊕ x_i⁻¹ ⊕ x_j)`` (rows: core odometry, then loops), each
    problem's cost (half the sum of squared whitened errors) and the rows'
    :func:`lie2.exp_coefficients`."""
    i, j = plan.row_from, plan.row_to
    ci, si = c[i], s[i]
    dx, dy = x[j, 0] - x[i, 0], x[j, 1] - x[i, 1]
    hx, hy = ci * dx + si * dy - plan.z[:, 0], -si * dx + ci * dy - plan.z[:, 1]
    zc, zs = plan.z_cos, plan.z_sin
    rel = np.empty((i.size, 3))
    rel[:, 0], rel[:, 1] = zc * hx + zs * hy, -zs * hx + zc * hy
    rel[:, 2] = x[j, 2] - x[i, 2] - plan.z[:, 2]
    e, a, b = lie2.log_with_coefficients(rel)
    if plan.info_diag is not None:
        sq = e.ravel()
        row_cost = (sq * sq * plan.info_diag).reshape(-1, 3).sum(axis=1)
    else:
        row_cost = np.einsum("ni,nij,nj->n", e, plan.info, e)
    return e, 0.5 * np.bincount(plan.row_problem, weights=row_cost, minlength=len(plan.plans)), (a, b)


class ChainSolver:
    """Gauss-Newton on two odometry chains, loop factors and a gauge prior on reference pose 0.

    Args:
        query_odometry, query_cov: (Q-1, 3) and (Q-1, 3, 3) odometry of the query map.
        reference_odometry, reference_cov: the same for the reference map.
        loop_cov: (3, 3) covariance of each loop factor (measurement identity).
        prior_pose: (3,) the gauge prior's mean for reference pose 0 (reference frame).
        prior_cov: (3, 3) its covariance (only used for the reported error).
        max_iterations: iteration cap.
        absolute_tol, relative_tol, divergence_tol: the stopping rules of
            :class:`deformap.posegraph.MergedPoseGraph` (same meaning).
    """

    def __init__(self, query_odometry: FloatArray, query_cov: FloatArray, reference_odometry: FloatArray,
                 reference_cov: FloatArray, loop_cov: FloatArray, prior_pose: FloatArray, prior_cov: FloatArray,
                 max_iterations: int, absolute_tol: float, relative_tol: float, divergence_tol: float) -> None:
        self.query = _Chain(query_odometry, query_cov)
        self.reference = _Chain(reference_odometry, reference_cov)
        self.loop_cov = np.asarray(loop_cov, dtype=np.float64)
        self.loop_info = np.linalg.inv(self.loop_cov)
        self.loop_diagonal = bool(np.all(self.loop_info == np.diag(np.diag(self.loop_info))))
        self.prior_pose = np.asarray(prior_pose, dtype=np.float64).reshape(1, 3)
        self.prior_info = np.linalg.inv(np.asarray(prior_cov, dtype=np.float64))
        self.max_iterations = max_iterations
        self.absolute_tol, self.relative_tol, self.divergence_tol = absolute_tol, relative_tol, divergence_tol

    # -- errors ------------------------------------------------------------------------------

    def _prefix(self, values: ChainValues) -> tuple[FloatArray, FloatArray]:
        if values.cost_prefix is None:
            prefix = tuple(np.concatenate([[0.0], np.cumsum(chain.step_costs(poses))])
                           for chain, poses in ((self.query, values.query), (self.reference, values.reference)))
            object.__setattr__(values, "cost_prefix", prefix)
        return values.cost_prefix  # type: ignore[return-value]

    def _free_error(self, plan: _Plan, values: ChainValues) -> float:
        """The error of the factors outside the core: the free ends' odometry and the prior."""
        qp, rp = self._prefix(values)
        err = qp[plan.q_lo] + (qp[-1] - qp[plan.q_hi]) + rp[plan.r_lo] + (rp[-1] - rp[plan.r_hi])
        e = lie2.log(lie2.between(self.prior_pose, values.reference[:1]))[0]
        return max(0.0, float(err)) + 0.5 * float(e @ self.prior_info @ e)

    # -- one Gauss-Newton step ---------------------------------------------------------------

    def _step(self, plan: _Batch, x: FloatArray, c: FloatArray, s: FloatArray, e: FloatArray,
              coefficients: tuple[FloatArray, FloatArray]) -> tuple[FloatArray, list[str]]:
        """The Gauss-Newton step of every problem of the batch from core poses ``x`` (cosines
        ``c``, sines ``s``, row errors ``e`` and their exp coefficients): the retracted core poses
        and each problem's status ("ok", or why its step failed)."""
        ns, nb = plan.steps, plan.blocks
        e_o, e_l = e[:ns], e[ns:]
        j, end = plan.step_from + 1, plan.seg_end
        # G_k = Ad(x_b⁻¹ x_{k+1}) J_r(e_k) = [[u, -v, g0], [v, u, g1], [0, 0, 1]].
        f_all, g_all = lie2.jacobian_coefficients(e[:, 2])
        a, b, f, g = coefficients[0][:ns], coefficients[1][:ns], f_all[:ns], g_all[:ns]
        e0, e1, e2 = e_o[:, 0], e_o[:, 1], e_o[:, 2]
        p, q = e0 * f - e1 * g, e0 * g + e1 * f
        ce, se = c[end], s[end]
        dx, dy = x[j, 0] - x[end, 0], x[j, 1] - x[end, 1]
        rx, ry = ce * dx + se * dy, -se * dx + ce * dy  # x_{k+1} in the frame of x_b
        cr, sr = c[j] * ce + s[j] * se, s[j] * ce - c[j] * se
        u, v = cr * a + sr * b, sr * a - cr * b
        g0, g1 = cr * p - sr * q + ry, sr * p + cr * q - rx
        ge = np.empty((ns, 3))
        ge[:, 0], ge[:, 1], ge[:, 2] = u * e0 - v * e1 + g0 * e2, v * e0 + u * e1 + g1 * e2, e2
        if ns and plan.cov_diag is not None:
            # Σ_eff = Σ_k G_k diag(σ²) G_kᵀ from its six distinct entries.
            vx, vy, vt = plan.cov_diag[:, 0], plan.cov_diag[:, 1], plan.cov_diag[:, 2]
            m6 = np.empty((ns, 6))
            m6[:, 0] = vx * u * u + vy * v * v + vt * g0 * g0
            m6[:, 1] = (vx - vy) * u * v + vt * g0 * g1
            m6[:, 2] = vx * v * v + vy * u * u + vt * g1 * g1
            m6[:, 3], m6[:, 4], m6[:, 5] = vt * g0, vt * g1, vt
            red = np.add.reduceat(m6, plan.starts, axis=0)
            sigma = red[:, [0, 1, 3, 1, 2, 4, 3, 4, 5]].reshape(-1, 3, 3)
            s_seg = np.add.reduceat(ge, plan.starts, axis=0)
        elif ns:
            gk = np.zeros((ns, 3, 3))
            gk[:, 0, 0], gk[:, 0, 1], gk[:, 0, 2] = u, -v, g0
            gk[:, 1, 0], gk[:, 1, 1], gk[:, 1, 2] = v, u, g1
            gk[:, 2, 2] = 1.0
            sigma = np.add.reduceat(gk @ plan.cov @ gk.transpose(0, 2, 1), plan.starts, axis=0)
            s_seg = np.add.reduceat(ge, plan.starts, axis=0)
        else:
            sigma, s_seg = np.zeros((0, 3, 3)), np.zeros((0, 3))
        ad = lie2.adjoint(lie2.between(x[plan.pair_from], x[plan.pair_to]))
        seg_f, loop_f, nf = plan.seg_factor, plan.loop_factor, plan.factors
        phi = ad[seg_f]
        j_inv = lie2.right_jacobian_inverse(e_l, (coefficients[0][ns:], coefficients[1][ns:], f_all[ns:], g_all[ns:]))
        if plan.any_sparse:
            lam = _inverse_sym3(sigma)
            if lam is None:
                return x, ["indeterminate"] * len(plan.plans)
            mats, grads = _blocks_by_shape(plan, phi, ad[loop_f], lam, j_inv, s_seg, e_l)
        else:
            # Batches of small systems only (the paper's methods) keep the general formulation,
            # so their results stay bit-identical to the solver's earlier versions.
            try:
                lam = np.linalg.inv(sigma)
            except np.linalg.LinAlgError:
                return x, ["indeterminate"] * len(plan.plans)
            mats, grads = _blocks_general(plan, phi, ad[loop_f], lam, j_inv, s_seg, e_l)
        h_size, g_size = int(plan.hess_off[-1]), int(plan.grad_off[-1])
        hess = (np.bincount(plan.hess_index, weights=mats.ravel(), minlength=h_size + 1)[:h_size]
                if plan.hess_index is not None else np.zeros(0))
        rhs = -np.bincount(plan.grad_index, weights=grads.ravel(), minlength=g_size + 1)[:g_size]
        solution = np.zeros(g_size)
        status = []
        flat_mats = mats.ravel()
        for k, dim in enumerate(plan.dims):
            r = rhs[plan.grad_off[k] : plan.grad_off[k + 1]]
            if plan.sparse[k]:
                band = plan.bands.get(k)
                if not (band is not None and np.isfinite(r).all()
                        and _band_solve(flat_mats, band[0], band[1], r, solution[plan.grad_off[k] : plan.grad_off[k + 1]])):
                    status.append(_sparse_solve(flat_mats, plan.sparse_entries(k), dim, r, solution[plan.grad_off[k] :]))
                else:
                    status.append("ok")
                continue
            h = hess[plan.hess_off[k] : plan.hess_off[k + 1]]
            if not (np.isfinite(h).all() and np.isfinite(r).all()):
                status.append("non-finite")
                continue
            # Raw LAPACK (the scipy wrappers cost more than these small factorisations).
            chol, info_f = dpotrf(h.reshape(dim, dim), lower=1, clean=0)
            if info_f == 0:
                sol, info_f = dpotrs(chol, r, lower=1)
            if info_f != 0:
                status.append("indeterminate")
                continue
            solution[plan.grad_off[k] : plan.grad_off[k + 1]] = sol
            status.append("ok")
        d_sep = np.zeros((nb, 3))
        d_sep[plan.free_block] = solution.reshape(-1, 3)

        d = np.empty((plan.n, 3))
        if ns:
            # Interiors: λ = Σ_eff⁻¹ ρ, r_k = Σ_k G_kᵀ λ, then δ_{k+1} = Ad(x_{k+1}⁻¹ x_b) (Φ δ_a + Σ G (r - e)).
            phi_da = np.einsum("nij,nj->ni", phi, d_sep[plan.seg_a])
            lagrange = np.einsum("nij,nj->ni", lam, d_sep[plan.seg_b] - phi_da + s_seg)[plan.seg_of_step]
            l0, l1, l2 = lagrange[:, 0], lagrange[:, 1], lagrange[:, 2]
            gtl = np.empty((ns, 3))  # G_kᵀ λ
            gtl[:, 0], gtl[:, 1], gtl[:, 2] = u * l0 + v * l1, -v * l0 + u * l1, g0 * l0 + g1 * l1 + l2
            r_k = plan.cov_diag * gtl if plan.cov_diag is not None else np.einsum("nij,nj->ni", plan.cov, gtl)
            r_k -= e_o
            gr = np.empty((ns, 3))  # G_k (r_k - e_k)
            gr[:, 0] = u * r_k[:, 0] - v * r_k[:, 1] + g0 * r_k[:, 2]
            gr[:, 1] = v * r_k[:, 0] + u * r_k[:, 1] + g1 * r_k[:, 2]
            gr[:, 2] = r_k[:, 2]
            csum = np.cumsum(gr, axis=0)
            before = np.concatenate([np.zeros((1, 3)), csum])[plan.starts]
            inner = phi_da[plan.seg_of_step] + csum - before[plan.seg_of_step]
            # Ad(rel)⁻¹ y = (R(rel)ᵀ (y_xy - y_θ (ry, -rx)), y_θ).
            tx, ty = inner[:, 0] - inner[:, 2] * ry, inner[:, 1] + inner[:, 2] * rx
            d[j, 0], d[j, 1], d[j, 2] = cr * tx + sr * ty, -sr * tx + cr * ty, inner[:, 2]
        d[plan.sep_local] = d_sep
        # Retract as gtsam: x ⊕ Exp(δ), Exp(δ) = (V(ω) v, ω).
        ea, eb = lie2.exp_coefficients(d[:, 2])
        tx, ty = ea * d[:, 0] - eb * d[:, 1], eb * d[:, 0] + ea * d[:, 1]
        out = np.empty_like(x)
        out[:, 0] = x[:, 0] + c * tx - s * ty
        out[:, 1] = x[:, 1] + s * tx + c * ty
        out[:, 2] = x[:, 2] + d[:, 2]
        return out, status

    # -- the solve ---------------------------------------------------------------------------

    def solve(self, constraints: NDArray[np.int64], initial: ChainValues) -> ChainOutcome:
        """Gauss-Newton from the initial query and reference poses (reference frame).

        ``constraints`` (L, 2), L >= 1. Stopping rules as gtsam's loop in
        :meth:`deformap.posegraph.MergedPoseGraph.solve`: converged when an iteration changes the
        error by at most the absolute or relative tolerance; diverged when it then settles above
        the initial error; failed after ``max_iterations``.
        """
        return self.solve_many([(constraints, initial)])[0]

    def solve_many(self, jobs: list[tuple[NDArray[np.int64], ChainValues]]) -> list[ChainOutcome]:
        """Several independent solves ``(constraints, initial)`` at once, each exactly as
        :meth:`solve` would do it (its own iterations and stopping rules): one vectorised pass per
        step over all problems still iterating, so numpy's per-call cost is paid once per batch."""
        plans, cores, err0, outcomes = [], [], [], [None] * len(jobs)
        for constraints, initial in jobs:
            plan = _Plan(np.asarray(constraints, dtype=np.int64).reshape(-1, 2), self.query, self.reference,
                         self.loop_info, self.loop_cov, self.loop_diagonal)
            query, reference = initial.query, initial.reference
            plans.append(plan)
            cores.append(np.concatenate([query[plan.q_lo : plan.q_hi + 1],
                                         reference[plan.r_lo : plan.r_hi + 1]]).astype(np.float64))
        active = list(range(len(jobs)))
        batch = _Batch(plans)
        x = np.concatenate(cores)
        c, s = np.cos(x[:, 2]), np.sin(x[:, 2])
        e, core_err, coefficients = _residuals(batch, x, c, s)
        for k, (_, initial) in enumerate(jobs):
            err0.append(float(core_err[k]) + self._free_error(plans[k], initial))
        err = list(err0)

        def failure(i: int, kind: str, reason: str, iteration: int, last: float) -> ChainOutcome:
            return ChainOutcome(None, kind, reason, iteration, err0[i], last)

        done = [k for k, i in enumerate(active) if not math.isfinite(err0[i])]
        for k in done:
            outcomes[active[k]] = failure(active[k], "non-finite", "non-finite error at the initial values", 0, err0[active[k]])
        iteration = 0
        while True:
            if done:
                keep = [k for k in range(len(active)) if k not in set(done)]
                if not keep:
                    break
                xs = [x[batch.pose_off[k] : batch.pose_off[k + 1]] for k in keep]
                active = [active[k] for k in keep]
                batch = _Batch([plans[i] for i in active])
                x = np.concatenate(xs)
                c, s = np.cos(x[:, 2]), np.sin(x[:, 2])
                e, _, coefficients = _residuals(batch, x, c, s)
                done = []
            if iteration == self.max_iterations:
                for k, i in enumerate(active):
                    xk = x[batch.pose_off[k] : batch.pose_off[k + 1]]
                    outcomes[i] = ChainOutcome(None, "max-iterations", f"did not converge within "
                                               f"{self.max_iterations} iterations (error {err0[i]:.6g} -> "
                                               f"{err[i]:.6g})", iteration, err0[i], err[i],
                                               self._assemble(plans[i], xk, e[batch.rows_of(k)]))
                break
            iteration += 1
            x, status = self._step(batch, x, c, s, e, coefficients)
            c, s = np.cos(x[:, 2]), np.sin(x[:, 2])
            e, new_err, coefficients = _residuals(batch, x, c, s)
            for k, i in enumerate(active):
                if status[k] != "ok":
                    outcomes[i] = failure(i, status[k], f"{status[k]} reduced system at iteration {iteration}",
                                          iteration, err[i])
                    done.append(k)
                    continue
                value = float(new_err[k])
                if not math.isfinite(value):
                    outcomes[i] = failure(i, "non-finite", f"non-finite error after iteration {iteration}",
                                          iteration, value)
                    done.append(k)
                    continue
                change = abs(err[i] - value)
                err[i] = value
                if change <= self.absolute_tol or change <= self.relative_tol * value:
                    if value > err0[i] * (1.0 + self.divergence_tol) + self.absolute_tol:
                        outcomes[i] = failure(i, "diverged", f"diverged: settled at error {value:.6g} above the "
                                              f"initial {err0[i]:.6g}", iteration, value)
                    else:
                        xk = x[batch.pose_off[k] : batch.pose_off[k + 1]]
                        outcomes[i] = ChainOutcome(self._assemble(plans[i], xk, e[batch.rows_of(k)]), "ok", None,
                                                   iteration, err0[i], value)
                    done.append(k)
        return outcomes  # type: ignore[return-value]

    def _assemble(self, plan: _Plan, x: FloatArray, e: FloatArray) -> ChainValues:
        """All poses from the solved core: the free ends dead-reckoned from the core's end poses
        (``x_k = x_end ⊕ dr_end⁻¹ ⊕ dr_k``, zero odometry residual), then the rigid motion that
        puts reference pose 0 on its prior, each as one composition per pose."""
        qx, rx = x[: plan.nq], x[plan.nq :]
        dq, dr = self.query.dead_reckoning, self.reference.dead_reckoning
        # Reference pose 0 before the gauge motion, and the motion itself.
        r0 = lie2.compose(rx[:1], lie2.between(dr[plan.r_lo : plan.r_lo + 1], dr[:1])) if plan.r_lo else rx[:1]
        motion = lie2.compose(self.prior_pose, se2.inverse(r0[0])[None])

        def place(chain_x, dead, lo, hi, size):
            out = np.empty((size, 3))
            out[lo : hi + 1] = lie2.compose(motion, chain_x)
            if lo > 0:
                anchor = lie2.compose(lie2.compose(motion, chain_x[:1]), se2.inverse(dead[lo])[None])
                out[:lo] = lie2.compose(anchor, dead[:lo])
            if hi < size - 1:
                anchor = lie2.compose(lie2.compose(motion, chain_x[-1:]), se2.inverse(dead[hi])[None])
                out[hi + 1 :] = lie2.compose(anchor, dead[hi + 1 :])
            out[:, 2] = lie2.wrap(out[:, 2])
            return out

        query = place(qx, dq, plan.q_lo, plan.q_hi, self.query.size)
        reference = place(rx, dr, plan.r_lo, plan.r_hi, self.reference.size)
        # The solution's step costs: the core's from its last residuals, zero on the free ends.
        costs = []
        for chain, lo, hi, rows in ((self.query, plan.q_lo, plan.q_hi, slice(0, plan.nq - 1)),
                                    (self.reference, plan.r_lo, plan.r_hi, slice(plan.nq - 1, plan.steps))):
            step = np.zeros(chain.size - 1)
            er = e[rows]
            if chain.diagonal:
                step[lo:hi] = 0.5 * np.einsum("ni,ni->n", er * er, chain.info_diag[lo:hi])
            else:
                step[lo:hi] = 0.5 * np.einsum("ni,nij,nj->n", er, chain.info[lo:hi], er)
            costs.append(np.concatenate([[0.0], np.cumsum(step)]))
        return ChainValues(query, reference, (costs[0], costs[1]))
