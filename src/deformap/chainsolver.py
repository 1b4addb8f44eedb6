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
3. The endpoint increments come from one dense Cholesky of ``3·(endpoints - 1)`` unknowns (the
   first reference endpoint is held fixed: the gauge), the segment interiors from the same
   formula (a cumulative sum), and each pose is retracted by ``x ⊕ Exp(δ)`` as gtsam does.

Nothing is approximated: each step is the Gauss-Newton step of the full graph. The solver reports
a numerical failure (a non-positive-definite reduced system, a non-finite value) instead of
raising, so :class:`deformap.posegraph.MergedPoseGraph` can hand the solve to gtsam.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.lapack import dpotrf, dpotrs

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
    ``"max-iterations"``; ``failed`` is the message (None when ok).
    """

    values: ChainValues | None
    kind: str
    failed: str | None
    iterations: int
    initial_error: float
    final_error: float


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
        rows = np.concatenate([fa, fb, fa, fb])
        cols = np.concatenate([fa, fb, fb, fa])
        reduced = np.arange(self.blocks) - (np.arange(self.blocks) > self.gauge)  # block -> reduced block
        self.dim = 3 * (self.blocks - 1)
        k3 = np.arange(3)
        r_idx = 3 * reduced[rows][:, None, None] + k3[None, :, None]
        c_idx = 3 * reduced[cols][:, None, None] + k3[None, None, :]
        ok = ((rows != self.gauge) & (cols != self.gauge))[:, None, None] & np.ones((1, 3, 3), dtype=bool)
        flat = (r_idx * self.dim + c_idx) * ok + (self.dim * self.dim) * ~ok  # gauge rows go to a spill bin
        self.hess_index = flat.ravel()
        g_blocks = np.concatenate([fa, fb])
        g_ok = (g_blocks != self.gauge)[:, None] & np.ones((1, 3), dtype=bool)
        self.grad_index = ((3 * reduced[g_blocks][:, None] + k3[None, :]) * g_ok + self.dim * ~g_ok).ravel()
        self.reduced_of_block = reduced


def _residuals(plan: _Plan, x: FloatArray, c: FloatArray, s: FloatArray
               ) -> tuple[FloatArray, float, tuple[FloatArray, FloatArray]]:
    """Every row's error ``Log(z⁻¹ ⊕ x_i⁻¹ ⊕ x_j)`` (rows: core odometry, then loops), the cost
    (half the sum of squared whitened errors) and the rows' :func:`lie2.exp_coefficients`."""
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
        return e, 0.5 * float(np.dot(sq * sq, plan.info_diag)), (a, b)
    return e, 0.5 * float(np.einsum("ni,nij,nj->", e, plan.info, e)), (a, b)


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

    def _loop_residuals(self, xq: FloatArray, xr: FloatArray) -> tuple[FloatArray, FloatArray]:
        relative = lie2.between(xq, xr)
        return relative, lie2.log(relative)

    def full_error(self, query: FloatArray, reference: FloatArray, constraints: NDArray[np.int64]) -> float:
        """The gtsam graph's error (half the sum of squared whitened residuals of every factor)."""
        err = self.query.error(query, 0, self.query.size - 1) + self.reference.error(reference, 0, self.reference.size - 1)
        e = lie2.log(lie2.between(self.prior_pose, reference[:1]))[0]
        err += 0.5 * float(e @ self.prior_info @ e)
        if constraints.shape[0]:
            _, e = self._loop_residuals(query[constraints[:, 0]], reference[constraints[:, 1]])
            err += 0.5 * float(np.einsum("ni,ij,nj->", e, self.loop_info, e))
        return err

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

    def _step(self, plan: _Plan, x: FloatArray, c: FloatArray, s: FloatArray, e: FloatArray,
              coefficients: tuple[FloatArray, FloatArray]) -> FloatArray | str:
        """The Gauss-Newton step from core poses ``x`` (cosines ``c``, sines ``s``, row errors
        ``e`` and their exp coefficients): the retracted core poses, or why the step failed."""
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
        nseg = plan.segments
        phi = ad[:nseg]
        try:
            lam = np.linalg.inv(sigma)
        except np.linalg.LinAlgError:
            return "indeterminate"
        # Every binary factor as (J_a, J_b, information, residual): a segment's is (-Φ, I, Σ_eff⁻¹, s);
        # a loop's, e = Log(x_q⁻¹ x_r), is (-J_r(e)⁻¹ Ad(x_r⁻¹ x_q), J_r(e)⁻¹, W, e).
        j_inv = lie2.right_jacobian_inverse(e_l, (coefficients[0][ns:], coefficients[1][ns:], f_all[ns:], g_all[ns:]))
        j_a = np.concatenate([-phi, -j_inv @ ad[nseg:]])
        j_b = np.concatenate([np.broadcast_to(np.eye(3), (nseg, 3, 3)), j_inv])
        info = np.concatenate([lam, np.broadcast_to(plan.loop_info, (plan.loops, 3, 3))])
        res = np.concatenate([s_seg, e_l])
        ja_t_w, jb_t_w = j_a.transpose(0, 2, 1) @ info, j_b.transpose(0, 2, 1) @ info
        h_ab = ja_t_w @ j_b
        mats = np.concatenate([ja_t_w @ j_a, jb_t_w @ j_b, h_ab, h_ab.transpose(0, 2, 1)])
        dim = plan.dim
        hess = np.bincount(plan.hess_index, weights=mats.ravel(), minlength=dim * dim + 1)[: dim * dim]
        grads = np.concatenate([np.einsum("nij,nj->ni", ja_t_w, res), np.einsum("nij,nj->ni", jb_t_w, res)])
        rhs = -np.bincount(plan.grad_index, weights=grads.ravel(), minlength=dim + 1)[:dim]
        if not (np.isfinite(hess).all() and np.isfinite(rhs).all()):
            return "non-finite"
        # Raw LAPACK (the scipy wrappers cost more than these small factorisations).
        chol, info = dpotrf(hess.reshape(dim, dim), lower=1, clean=0)
        if info != 0:
            return "indeterminate"
        solution, info = dpotrs(chol, rhs, lower=1)
        if info != 0:
            return "indeterminate"
        d_sep = np.zeros((nb, 3))
        d_sep[np.arange(nb) != plan.gauge] = solution.reshape(-1, 3)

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
        return out

    # -- the solve ---------------------------------------------------------------------------

    def solve(self, constraints: NDArray[np.int64], initial: ChainValues) -> ChainOutcome:
        """Gauss-Newton from the initial query and reference poses (reference frame).

        ``constraints`` (L, 2), L >= 1. Stopping rules as gtsam's loop in
        :meth:`deformap.posegraph.MergedPoseGraph.solve`: converged when an iteration changes the
        error by at most the absolute or relative tolerance; diverged when it then settles above
        the initial error; failed after ``max_iterations``.
        """
        constraints = np.asarray(constraints, dtype=np.int64).reshape(-1, 2)
        plan = _Plan(constraints, self.query, self.reference, self.loop_info, self.loop_cov, self.loop_diagonal)
        query, reference = initial.query, initial.reference
        x = np.concatenate([query[plan.q_lo : plan.q_hi + 1], reference[plan.r_lo : plan.r_hi + 1]]).astype(np.float64)
        c, s = np.cos(x[:, 2]), np.sin(x[:, 2])
        e, core_err, coefficients = _residuals(plan, x, c, s)
        err0 = core_err + self._free_error(plan, initial)

        def failure(kind: str, reason: str, iteration: int, err: float) -> ChainOutcome:
            return ChainOutcome(None, kind, reason, iteration, err0, err)

        if not math.isfinite(err0):
            return failure("non-finite", "non-finite error at the initial values", 0, err0)
        err = err0
        for iteration in range(1, self.max_iterations + 1):
            stepped = self._step(plan, x, c, s, e, coefficients)
            if isinstance(stepped, str):
                return failure(stepped, f"{stepped} reduced system at iteration {iteration}", iteration, err)
            x = stepped
            c, s = np.cos(x[:, 2]), np.sin(x[:, 2])
            e, new_err, coefficients = _residuals(plan, x, c, s)
            if not math.isfinite(new_err):
                return failure("non-finite", f"non-finite error after iteration {iteration}", iteration, new_err)
            change = abs(err - new_err)
            err = new_err
            if change <= self.absolute_tol or change <= self.relative_tol * err:
                if err > err0 * (1.0 + self.divergence_tol) + self.absolute_tol:
                    return failure("diverged", f"diverged: settled at error {err:.6g} above the initial {err0:.6g}",
                                   iteration, err)
                return ChainOutcome(self._assemble(plan, x, e), "ok", None, iteration, err0, err)
        return failure("max-iterations", f"did not converge within {self.max_iterations} iterations "
                       f"(error {err0:.6g} -> {err:.6g})", self.max_iterations, err)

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
