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
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from numpy.typing import NDArray

from deformap import lie2, se2

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class ChainValues:
    """Merged poses as arrays: the chain solver's counterpart of gtsam ``Values``.

    Attributes:
        query: (Q, 3) merged query poses in the reference frame (metres, radians).
        reference: (R, 3) merged reference poses in the reference frame.
    """

    query: FloatArray
    reference: FloatArray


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
        self.dead_reckoning = se2.integrate(self.z) if self.z.size else np.zeros((1, 3))
        self.size = self.z.shape[0] + 1

    def error(self, poses: FloatArray, lo: int, hi: int) -> float:
        """Half the squared whitened odometry residuals of steps lo..hi-1."""
        if hi <= lo:
            return 0.0
        e = lie2.log(lie2.between(self.z[lo:hi], lie2.between(poses[lo:hi], poses[lo + 1 : hi + 1])))
        return 0.5 * float(np.einsum("ni,nij,nj->", e, self.info[lo:hi], e))

    def recompose(self, core: FloatArray, lo: int, hi: int) -> FloatArray:
        """All poses of the chain: ``core`` (poses lo..hi) and the free ends dead-reckoned from it."""
        out = np.empty((self.size, 3))
        out[lo : hi + 1] = core
        dr = self.dead_reckoning
        # x_k = x_anchor ⊕ (dr_anchor⁻¹ ⊕ dr_k): zero odometry residual along the free end.
        if lo > 0:
            out[:lo] = lie2.compose(core[:1], lie2.between(dr[lo : lo + 1], dr[:lo]))
        if hi < self.size - 1:
            out[hi + 1 :] = lie2.compose(core[-1:], lie2.between(dr[hi : hi + 1], dr[hi + 1 :]))
        return out


class _Plan:
    """What is fixed during one solve, as index arrays over the *core*: the query's poses between
    its first and last loop endpoint, then the reference's, concatenated (local indices).

    Rows of the residual arrays: the core's odometry steps (query's, then reference's), then the
    loops. Blocks of the reduced system: the query's endpoints, then the reference's; the first
    reference endpoint is the gauge (held fixed).
    """

    def __init__(self, constraints: NDArray[np.int64], query: _Chain, reference: _Chain, loop_info: FloatArray,
                 loop_cov: FloatArray) -> None:
        q_sep, r_sep = np.unique(constraints[:, 0]), np.unique(constraints[:, 1])
        self.q_lo, self.q_hi = int(q_sep[0]), int(q_sep[-1])
        self.r_lo, self.r_hi = int(r_sep[0]), int(r_sep[-1])
        nq, nr = self.q_hi - self.q_lo + 1, self.r_hi - self.r_lo + 1
        self.nq, self.n = nq, nq + nr
        sep_local = np.concatenate([q_sep - self.q_lo, nq + r_sep - self.r_lo]).astype(np.intp)
        self.sep_local = sep_local
        self.blocks = sep_local.size
        self.gauge = q_sep.size
        keep = np.ones(3 * self.blocks, dtype=bool)
        keep[3 * self.gauge : 3 * self.gauge + 3] = False
        self.keep = keep
        # Odometry steps of the core: step i joins local poses i and i + 1.
        steps = np.concatenate([np.arange(nq - 1), nq + np.arange(nr - 1)]).astype(np.intp)
        self.steps = steps.size
        self.step_from = steps
        # Segment of each step: between consecutive endpoints of its chain (never across chains,
        # as a chain's last endpoint is its last core pose).
        seg = np.searchsorted(sep_local, steps + 1) - 1
        self.seg = seg
        seg_ids = np.unique(seg)  # segments that hold steps: all pairs of consecutive endpoints
        chain_break = q_sep.size - 1  # the (empty) "segment" from the query's last to the reference's first
        self.seg_a = np.delete(np.arange(self.blocks - 1), chain_break)
        assert np.array_equal(seg_ids, self.seg_a), "every segment holds steps"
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
        z = np.concatenate([query.z[self.q_lo : self.q_hi], reference.z[self.r_lo : self.r_hi],
                            np.zeros((self.loops, 3))])
        self.z = z
        self.z_cos, self.z_sin = np.cos(z[:, 2]), np.sin(z[:, 2])
        self.info = np.concatenate([query.info[self.q_lo : self.q_hi], reference.info[self.r_lo : self.r_hi],
                                    np.broadcast_to(loop_info, (self.loops, 3, 3))])
        self.cov = np.concatenate([query.cov[self.q_lo : self.q_hi], reference.cov[self.r_lo : self.r_hi]])
        self.q_block = np.searchsorted(q_sep, constraints[:, 0])
        self.r_block = q_sep.size + np.searchsorted(r_sep, constraints[:, 1])
        self.loop_info = loop_info
        self.loop_cov = loop_cov


def _residuals(plan: _Plan, x: FloatArray, c: FloatArray, s: FloatArray) -> tuple[FloatArray, float]:
    """Every row's error ``Log(z⁻¹ ⊕ x_i⁻¹ ⊕ x_j)`` (rows: core odometry, then loops) and the
    cost, half the sum of squared whitened errors."""
    i, j = plan.row_from, plan.row_to
    ci, si = c[i], s[i]
    dx, dy = x[j, 0] - x[i, 0], x[j, 1] - x[i, 1]
    hx, hy = ci * dx + si * dy - plan.z[:, 0], -si * dx + ci * dy - plan.z[:, 1]
    zc, zs = plan.z_cos, plan.z_sin
    rel = np.empty((i.size, 3))
    rel[:, 0], rel[:, 1] = zc * hx + zs * hy, -zs * hx + zc * hy
    rel[:, 2] = x[j, 2] - x[i, 2] - plan.z[:, 2]
    e = lie2.log(rel)
    return e, 0.5 * float(np.einsum("ni,nij,nj->", e, plan.info, e))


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

    # -- one Gauss-Newton step ---------------------------------------------------------------

    def _step(self, plan: _Plan, x: FloatArray, c: FloatArray, s: FloatArray, e: FloatArray
              ) -> FloatArray | None | str:
        """The Gauss-Newton step from core poses ``x`` (cosines ``c``, sines ``s``, row errors
        ``e``): the retracted core poses, or why the step failed."""
        ns, nb = plan.steps, plan.blocks
        e_o, e_l = e[:ns], e[ns:]
        j, end = plan.step_from + 1, plan.seg_end
        # G_k = Ad(x_b⁻¹ x_{k+1}) J_r(e_k) = [[u, -v, g0], [v, u, g1], [0, 0, 1]].
        w = e_o[:, 2]
        a, b = lie2._ab(w)
        f, g = lie2._fg(w)
        p, q = e_o[:, 0] * f - e_o[:, 1] * g, e_o[:, 0] * g + e_o[:, 1] * f
        ce, se = c[end], s[end]
        dx, dy = x[j, 0] - x[end, 0], x[j, 1] - x[end, 1]
        rx, ry = ce * dx + se * dy, -se * dx + ce * dy  # x_{k+1} in the frame of x_b
        cr, sr = c[j] * ce + s[j] * se, s[j] * ce - c[j] * se
        u, v = cr * a + sr * b, sr * a - cr * b
        gk = np.zeros((ns, 3, 3))
        gk[:, 0, 0], gk[:, 0, 1], gk[:, 0, 2] = u, -v, cr * p - sr * q + ry
        gk[:, 1, 0], gk[:, 1, 1], gk[:, 1, 2] = v, u, sr * p + cr * q - rx
        gk[:, 2, 2] = 1.0
        ge = np.einsum("nij,nj->ni", gk, e_o)
        if ns:
            sigma = np.add.reduceat(gk @ plan.cov @ gk.transpose(0, 2, 1), plan.starts, axis=0)
            s_seg = np.add.reduceat(ge, plan.starts, axis=0)
        else:
            sigma, s_seg = np.zeros((0, 3, 3)), np.zeros((0, 3))
        xa, xb = x[plan.seg_a_local], x[plan.seg_b_local]
        phi = lie2.adjoint(lie2.between(xb, xa))
        try:
            lam = np.linalg.inv(sigma)
        except np.linalg.LinAlgError:
            return "indeterminate"
        phi_t_lam = phi.transpose(0, 2, 1) @ lam
        # Loops: e = Log(x_q⁻¹ x_r); de = J_r(e)⁻¹ (δ_r - Ad(x_r⁻¹ x_q) δ_q).
        xq, xr = x[plan.row_from[ns:]], x[plan.row_to[ns:]]
        j_r = lie2.right_jacobian_inverse(e_l)
        j_q = -j_r @ lie2.adjoint(lie2.between(xr, xq))
        jq_t_w, jr_t_w = j_q.transpose(0, 2, 1) @ plan.loop_info, j_r.transpose(0, 2, 1) @ plan.loop_info
        sa, sb, qb, rb = plan.seg_a, plan.seg_b, plan.q_block, plan.r_block
        rows = np.concatenate([sa, sb, sa, sb, qb, rb, qb, rb])
        cols = np.concatenate([sa, sb, sb, sa, qb, rb, rb, qb])
        mats = np.concatenate([phi_t_lam @ phi, lam, -phi_t_lam, -phi_t_lam.transpose(0, 2, 1),
                               jq_t_w @ j_q, jr_t_w @ j_r, jq_t_w @ j_r, jr_t_w @ j_q])
        h4 = np.zeros((nb, nb, 3, 3))
        np.add.at(h4, (rows, cols), mats)
        grad = np.zeros((nb, 3))
        np.add.at(grad, np.concatenate([sa, sb, qb, rb]), np.concatenate([
            -np.einsum("nij,nj->ni", phi_t_lam, s_seg), np.einsum("nij,nj->ni", lam, s_seg),
            np.einsum("nij,nj->ni", jq_t_w, e_l), np.einsum("nij,nj->ni", jr_t_w, e_l)]))
        hess = h4.transpose(0, 2, 1, 3).reshape(3 * nb, 3 * nb)[np.ix_(plan.keep, plan.keep)]
        rhs = -grad.reshape(-1)[plan.keep]
        if not (np.isfinite(hess).all() and np.isfinite(rhs).all()):
            return "non-finite"
        try:
            factor = scipy.linalg.cho_factor(hess, lower=True, check_finite=False)
        except np.linalg.LinAlgError:
            return "indeterminate"
        delta = np.zeros(3 * nb)
        delta[plan.keep] = scipy.linalg.cho_solve(factor, rhs, check_finite=False)
        d_sep = delta.reshape(nb, 3)

        d = np.empty((plan.n, 3))
        if ns:
            # Interiors: λ = Σ_eff⁻¹ ρ, r_k = Σ_k G_kᵀ λ, then δ_{k+1} = Ad(x_{k+1}⁻¹ x_b) (Φ δ_a + Σ G (r - e)).
            phi_da = np.einsum("nij,nj->ni", phi, d_sep[sa])
            lagrange = np.einsum("nij,nj->ni", lam, d_sep[sb] - phi_da + s_seg)[plan.seg_of_step]
            r_k = np.einsum("nij,nkj,nk->ni", plan.cov, gk, lagrange)
            csum = np.cumsum(np.einsum("nij,nj->ni", gk, r_k) - ge, axis=0)
            before = np.concatenate([np.zeros((1, 3)), csum])[plan.starts]
            inner = phi_da[plan.seg_of_step] + csum - before[plan.seg_of_step]
            # Ad(rel)⁻¹ y = (R(rel)ᵀ (y_xy - y_θ (ry, -rx)), y_θ).
            tx, ty = inner[:, 0] - inner[:, 2] * ry, inner[:, 1] + inner[:, 2] * rx
            d[j, 0], d[j, 1], d[j, 2] = cr * tx + sr * ty, -sr * tx + cr * ty, inner[:, 2]
        d[plan.sep_local] = d_sep
        # Retract as gtsam: x ⊕ Exp(δ).
        step = lie2.exp(d)
        out = np.empty_like(x)
        out[:, 0] = x[:, 0] + c * step[:, 0] - s * step[:, 1]
        out[:, 1] = x[:, 1] + s * step[:, 0] + c * step[:, 1]
        out[:, 2] = x[:, 2] + step[:, 2]
        return out

    # -- the solve ---------------------------------------------------------------------------

    def solve(self, constraints: NDArray[np.int64], query: FloatArray, reference: FloatArray) -> ChainOutcome:
        """Gauss-Newton from the initial (Q, 3) query and (R, 3) reference poses (reference frame).

        ``constraints`` (L, 2), L >= 1. Stopping rules as gtsam's loop in
        :meth:`deformap.posegraph.MergedPoseGraph.solve`: converged when an iteration changes the
        error by at most the absolute or relative tolerance; diverged when it then settles above
        the initial error; failed after ``max_iterations``.
        """
        constraints = np.asarray(constraints, dtype=np.int64).reshape(-1, 2)
        plan = _Plan(constraints, self.query, self.reference, self.loop_info, self.loop_cov)
        err0 = self.full_error(query, reference, constraints)

        def failure(kind: str, reason: str, iteration: int, err: float) -> ChainOutcome:
            return ChainOutcome(None, kind, reason, iteration, err0, err)

        if not math.isfinite(err0):
            return failure("non-finite", "non-finite error at the initial values", 0, err0)
        x = np.concatenate([query[plan.q_lo : plan.q_hi + 1], reference[plan.r_lo : plan.r_hi + 1]]).astype(np.float64)
        c, s = np.cos(x[:, 2]), np.sin(x[:, 2])
        e, _ = _residuals(plan, x, c, s)
        err = err0
        for iteration in range(1, self.max_iterations + 1):
            stepped = self._step(plan, x, c, s, e)
            if isinstance(stepped, str):
                return failure(stepped, f"{stepped} reduced system at iteration {iteration}", iteration, err)
            x = stepped
            c, s = np.cos(x[:, 2]), np.sin(x[:, 2])
            e, new_err = _residuals(plan, x, c, s)
            if not math.isfinite(new_err):
                return failure("non-finite", f"non-finite error after iteration {iteration}", iteration, new_err)
            change = abs(err - new_err)
            err = new_err
            if change <= self.absolute_tol or change <= self.relative_tol * err:
                if err > err0 * (1.0 + self.divergence_tol) + self.absolute_tol:
                    return failure("diverged", f"diverged: settled at error {err:.6g} above the initial {err0:.6g}",
                                   iteration, err)
                return ChainOutcome(self._assemble(plan, x), "ok", None, iteration, err0, err)
        return failure("max-iterations", f"did not converge within {self.max_iterations} iterations "
                       f"(error {err0:.6g} -> {err:.6g})", self.max_iterations, err)

    def _assemble(self, plan: _Plan, x: FloatArray) -> ChainValues:
        query = self.query.recompose(x[: plan.nq], plan.q_lo, plan.q_hi)
        reference = self.reference.recompose(x[plan.nq :], plan.r_lo, plan.r_hi)
        # The gauge: the rigid motion that puts reference pose 0 on its prior.
        motion = lie2.compose(self.prior_pose, se2.inverse(reference[0])[None])
        query = lie2.compose(motion, query)
        reference = lie2.compose(motion, reference)
        query[:, 2] = lie2.wrap(query[:, 2])
        reference[:, 2] = lie2.wrap(reference[:, 2])
        return ChainValues(query, reference)
