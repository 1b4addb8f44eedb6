"""The chain solver's reduced system (:mod:`deformap.chainsolver`): each odometry chain, the plan
of one solve (which poses are loop endpoints, the segments between them, the reduced system's
layout) and a batch of plans solved together, with the vectorised block contributions of a
Gauss-Newton step.
"""

from __future__ import annotations

import functools

import numpy as np
from numpy.typing import NDArray

from deformap.geometry import lie2, se2

FloatArray = NDArray[np.float64]

from deformap.chainsolver.banded import DENSE_MAX_UNKNOWNS, Band

FloatArray = NDArray[np.float64]


class Chain:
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


class Plan:
    """What is fixed during one solve, as index arrays over the *core*: the query's poses between
    its first and last loop endpoint, then the reference's, concatenated (local indices).

    Rows of the residual arrays: the core's odometry steps (query's, then reference's), then the
    loops. Blocks of the reduced system: the query's endpoints, then the reference's; the first
    reference endpoint is the gauge (held fixed).
    """

    def __init__(self, constraints: NDArray[np.int64], query: Chain, reference: Chain, loop_info: FloatArray,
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
    def band(self) -> Band | None:
        """This plan's banded layout of its reduced system (computed once per plan: the pattern is
        fixed during the solve); None when the band would be too wide."""
        return Band.of(self)


class Batch:
    """Several plans solved together: one vectorised pass per step for all of them (the children
    of one preemption round are independent), each with its own reduced system.

    Rows: the odometry steps of every plan (plan after plan), then the loops of every plan.
    Binary factors (segments and loops) plan after plan, each plan's segments before its loops.
    """

    def __init__(self, plans: list[Plan]) -> None:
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
            self.cov = np.concatenate([p.cov if p.cov is not None else full_symmetric(p.cov_diag) for p in plans])
            infos = [p.info if p.info is not None else full_symmetric(p.info_diag.reshape(-1, 3)) for p in plans]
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
        self.bands: dict[int, tuple[Band, NDArray[np.intp]] | None] = {}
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



def inverse_sym3(m: FloatArray) -> FloatArray | None:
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


def blocks_general(plan: Batch, phi: FloatArray, loop_ad: FloatArray, lam: FloatArray, j_inv: FloatArray,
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


def blocks_by_shape(plan: Batch, phi: FloatArray, loop_ad: FloatArray, lam: FloatArray, j_inv: FloatArray,
                     s_seg: FloatArray, e_l: FloatArray) -> tuple[FloatArray, FloatArray]:
    """:func:`blocks_general`'s blocks and gradients (equal up to rounding) from the factors'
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


def full_symmetric(diag: FloatArray) -> FloatArray:
    out = np.zeros((diag.shape[0], 3, 3))
    out[:, [0, 1, 2], [0, 1, 2]] = diag
    return out


def residuals(plan: Batch, x: FloatArray, c: FloatArray, s: FloatArray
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
