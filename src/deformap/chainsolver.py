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


class _Topology:
    """What is fixed during one solve: the cores, endpoints, segments and block numbering."""

    def __init__(self, constraints: NDArray[np.int64]) -> None:
        self.q_sep = np.unique(constraints[:, 0])
        self.r_sep = np.unique(constraints[:, 1])
        self.blocks = self.q_sep.size + self.r_sep.size
        self.q_block = np.searchsorted(self.q_sep, constraints[:, 0])
        self.r_block = self.q_sep.size + np.searchsorted(self.r_sep, constraints[:, 1])
        self.gauge = self.q_sep.size  # the first reference endpoint is held fixed
        keep = np.ones(3 * self.blocks, dtype=bool)
        keep[3 * self.gauge : 3 * self.gauge + 3] = False
        self.keep = keep
        self.chains = [_SegmentIndex(self.q_sep, 0), _SegmentIndex(self.r_sep, self.q_sep.size)]


class _SegmentIndex:
    """Steps of one chain's core grouped by segment (between consecutive endpoints)."""

    def __init__(self, sep: NDArray[np.int64], block_offset: int) -> None:
        self.sep = sep
        self.lo, self.hi = int(sep[0]), int(sep[-1])
        self.block_offset = block_offset
        steps = np.arange(self.lo, self.hi)
        self.steps = steps.size
        seg = np.searchsorted(sep, steps + 1) - 1  # segment j holds steps sep[j]..sep[j+1]-1
        self.seg = seg
        self.segments = sep.size - 1
        self.starts = (sep[:-1] - self.lo).astype(np.intp)  # first step of each segment (local)
        self.end_local = (sep[1:][seg] - self.lo).astype(np.intp)  # each step's segment end pose
        self.sep_local = (sep - self.lo).astype(np.intp)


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

    def _step(self, topo: _Topology, cores: list[FloatArray], constraints: NDArray[np.int64]
              ) -> tuple[list[FloatArray] | None, str]:
        """The Gauss-Newton step from ``cores``; returns the retracted cores, or None and why."""
        nb = topo.blocks
        rows: list[NDArray[np.intp]] = []
        cols: list[NDArray[np.intp]] = []
        mats: list[FloatArray] = []
        grad = np.zeros((nb, 3))
        per_chain = []
        for chain, idx, x in zip((self.query, self.reference), topo.chains, cores):
            if idx.steps == 0:
                per_chain.append(None)
                continue
            lo, hi = idx.lo, idx.hi
            e = lie2.log(lie2.between(chain.z[lo:hi], lie2.between(x[:-1], x[1:])))
            g_k = lie2.adjoint(lie2.between(x[idx.end_local], x[1:])) @ lie2.right_jacobian(e)
            sigma = np.add.reduceat(g_k @ chain.cov[lo:hi] @ g_k.transpose(0, 2, 1), idx.starts, axis=0)
            s = np.add.reduceat(np.einsum("nij,nj->ni", g_k, e), idx.starts, axis=0)
            phi = lie2.adjoint(lie2.between(x[idx.sep_local[1:]], x[idx.sep_local[:-1]]))
            try:
                lam = np.linalg.inv(sigma)
            except np.linalg.LinAlgError:
                return None, "indeterminate"
            phi_t_lam = phi.transpose(0, 2, 1) @ lam
            a = idx.block_offset + np.arange(idx.segments)
            b = a + 1
            rows += [a, b, a, b]
            cols += [a, b, b, a]
            mats += [phi_t_lam @ phi, lam, -phi_t_lam, -(phi_t_lam.transpose(0, 2, 1))]
            np.add.at(grad, a, -np.einsum("nij,nj->ni", phi_t_lam, s))
            np.add.at(grad, b, np.einsum("nij,nj->ni", lam, s))
            per_chain.append((e, g_k, s, phi, lam))
        # Loop factors: e = Log(x_q⁻¹ x_r); de = J_r(e)⁻¹ (δ_r - Ad(x_r⁻¹ x_q) δ_q).
        xq = cores[0][constraints[:, 0] - topo.chains[0].lo]
        xr = cores[1][constraints[:, 1] - topo.chains[1].lo]
        relative, e_loop = self._loop_residuals(xq, xr)
        j_r = lie2.right_jacobian_inverse(e_loop)
        j_q = -j_r @ lie2.adjoint(lie2.between(xr, xq))
        w = self.loop_info
        jq_t_w, jr_t_w = j_q.transpose(0, 2, 1) @ w, j_r.transpose(0, 2, 1) @ w
        qb, rb = topo.q_block, topo.r_block
        rows += [qb, rb, qb, rb]
        cols += [qb, rb, rb, qb]
        mats += [jq_t_w @ j_q, jr_t_w @ j_r, jq_t_w @ j_r, jr_t_w @ j_q]
        np.add.at(grad, qb, np.einsum("nij,nj->ni", jq_t_w, e_loop))
        np.add.at(grad, rb, np.einsum("nij,nj->ni", jr_t_w, e_loop))

        h4 = np.zeros((nb, nb, 3, 3))
        np.add.at(h4, (np.concatenate(rows), np.concatenate(cols)), np.concatenate(mats))
        hess = h4.transpose(0, 2, 1, 3).reshape(3 * nb, 3 * nb)[np.ix_(topo.keep, topo.keep)]
        rhs = -grad.reshape(-1)[topo.keep]
        if not (np.isfinite(hess).all() and np.isfinite(rhs).all()):
            return None, "non-finite"
        try:
            factor = scipy.linalg.cho_factor(hess, lower=True, check_finite=False)
        except np.linalg.LinAlgError:
            return None, "indeterminate"
        delta = np.zeros(3 * nb)
        delta[topo.keep] = scipy.linalg.cho_solve(factor, rhs, check_finite=False)
        delta = delta.reshape(nb, 3)

        out = []
        for idx, x, pc in zip(topo.chains, cores, per_chain):
            d = np.empty((x.shape[0], 3))
            d_sep = delta[idx.block_offset : idx.block_offset + idx.sep.size]
            if pc is not None:
                e, g_k, s, phi, lam = pc
                da, db = d_sep[:-1], d_sep[1:]
                phi_da = np.einsum("nij,nj->ni", phi, da)
                lagrange = np.einsum("nij,nj->ni", lam, db - phi_da + s)
                # r_k = Σ_k G_kᵀ λ (least-norm residuals), then the chained increments.
                chain = self.query if idx.block_offset == 0 else self.reference
                lam_k = lagrange[idx.seg]
                r_k = np.einsum("nij,nkj,nk->ni", chain.cov[idx.lo : idx.hi], g_k, lam_k)
                v = np.einsum("nij,nj->ni", g_k, r_k - e)
                csum = np.cumsum(v, axis=0)
                before = np.concatenate([np.zeros((1, 3)), csum])[idx.starts]  # sum before each segment
                inner = phi_da[idx.seg] + csum - before[idx.seg]  # δ_{k+1} in the frame of x_b
                back = lie2.adjoint(lie2.between(x[1:], x[idx.end_local]))
                d[1:] = np.einsum("nij,nj->ni", back, inner)
            d[idx.sep_local] = d_sep
            out.append(lie2.compose(x, lie2.exp(d)))
        return out, "ok"

    def _core_error(self, topo: _Topology, cores: list[FloatArray], constraints: NDArray[np.int64]) -> float:
        err = 0.0
        for chain, idx, x in zip((self.query, self.reference), topo.chains, cores):
            if idx.steps:
                e = lie2.log(lie2.between(chain.z[idx.lo : idx.hi], lie2.between(x[:-1], x[1:])))
                err += 0.5 * float(np.einsum("ni,nij,nj->", e, chain.info[idx.lo : idx.hi], e))
        xq = cores[0][constraints[:, 0] - topo.chains[0].lo]
        xr = cores[1][constraints[:, 1] - topo.chains[1].lo]
        _, e = self._loop_residuals(xq, xr)
        return err + 0.5 * float(np.einsum("ni,ij,nj->", e, self.loop_info, e))

    # -- the solve ---------------------------------------------------------------------------

    def solve(self, constraints: NDArray[np.int64], query: FloatArray, reference: FloatArray) -> ChainOutcome:
        """Gauss-Newton from the initial (Q, 3) query and (R, 3) reference poses (reference frame).

        ``constraints`` (L, 2), L >= 1. Stopping rules as gtsam's loop in
        :meth:`deformap.posegraph.MergedPoseGraph.solve`: converged when an iteration changes the
        error by at most the absolute or relative tolerance; diverged when it then settles above
        the initial error; failed after ``max_iterations``.
        """
        constraints = np.asarray(constraints, dtype=np.int64).reshape(-1, 2)
        topo = _Topology(constraints)
        err0 = self.full_error(query, reference, constraints)

        def failure(kind: str, reason: str, iteration: int, err: float) -> ChainOutcome:
            return ChainOutcome(None, kind, reason, iteration, err0, err)

        if not math.isfinite(err0):
            return failure("non-finite", "non-finite error at the initial values", 0, err0)
        qi, ri = topo.chains
        cores = [np.array(query[qi.lo : qi.hi + 1], dtype=np.float64),
                 np.array(reference[ri.lo : ri.hi + 1], dtype=np.float64)]
        err = err0
        for iteration in range(1, self.max_iterations + 1):
            stepped, kind = self._step(topo, cores, constraints)
            if stepped is None:
                return failure(kind, f"{kind} reduced system at iteration {iteration}", iteration, err)
            cores = stepped
            new_err = self._core_error(topo, cores, constraints)
            if not math.isfinite(new_err):
                return failure("non-finite", f"non-finite error after iteration {iteration}", iteration, new_err)
            change = abs(err - new_err)
            err = new_err
            if change <= self.absolute_tol or change <= self.relative_tol * err:
                if err > err0 * (1.0 + self.divergence_tol) + self.absolute_tol:
                    return failure("diverged", f"diverged: settled at error {err:.6g} above the initial {err0:.6g}",
                                   iteration, err)
                return ChainOutcome(self._assemble(topo, cores), "ok", None, iteration, err0, err)
        return failure("max-iterations", f"did not converge within {self.max_iterations} iterations "
                       f"(error {err0:.6g} -> {err:.6g})", self.max_iterations, err)

    def _assemble(self, topo: _Topology, cores: list[FloatArray]) -> ChainValues:
        qi, ri = topo.chains
        query = self.query.recompose(cores[0], qi.lo, qi.hi)
        reference = self.reference.recompose(cores[1], ri.lo, ri.hi)
        # The gauge: the rigid motion that puts reference pose 0 on its prior.
        motion = lie2.compose(self.prior_pose, se2.inverse(reference[0])[None])
        query = lie2.compose(motion, query)
        reference = lie2.compose(motion, reference)
        query[:, 2] = lie2.wrap(query[:, 2])
        reference[:, 2] = lie2.wrap(reference[:, 2])
        return ChainValues(query, reference)
