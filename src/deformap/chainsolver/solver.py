"""The chain solver's iterations (docs/rerank.md, "The chain solver"; the method is described in
:mod:`deformap.chainsolver`): :class:`ChainSolver` runs Gauss-Newton steps of the merged pose
graph on the reduced system of :mod:`~deformap.chainsolver.reduced`, factorised by
:mod:`~deformap.chainsolver.banded`, with gtsam's iteration and stopping rules, and reports a
numerical failure instead of raising.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.lapack import dpotrf, dpotrs

from deformap.geometry import lie2, se2
from deformap.chainsolver.banded import band_solve, sparse_solve
from deformap.chainsolver.reduced import Batch, Chain, Plan, blocks_by_shape, blocks_general, inverse_sym3, residuals

FloatArray = NDArray[np.float64]

MAX_STEP_HALVINGS = 10
"""Most halvings of one Gauss-Newton step by the line search (down to 1/1024 of it)."""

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


@dataclass(frozen=True, eq=False)
class StepTaken:
    """The poses after one (possibly shortened) Gauss-Newton step of every problem of a batch.

    Attributes:
        x: (P, 3) the batch's core poses (metres, radians, reference frame); ``c``, ``s`` the
            cosines and sines of their headings.
        e: the batch's row residuals at ``x``; ``coefficients`` the exp coefficients
            (:func:`deformap.chainsolver.reduced.residuals`).
        error: (B,) core error per problem at ``x``.
        length: (B,) the share of its Gauss-Newton step each problem took (1 = the whole step).
    """

    x: FloatArray
    c: FloatArray
    s: FloatArray
    e: FloatArray
    coefficients: tuple[FloatArray, FloatArray]
    error: FloatArray
    length: FloatArray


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
        line_search: halve a step that raises the error (:meth:`_line_search`) instead of
            taking every Gauss-Newton step whole (``solver.line_search``).
    """

    def __init__(self, query_odometry: FloatArray, query_cov: FloatArray, reference_odometry: FloatArray,
                 reference_cov: FloatArray, loop_cov: FloatArray, prior_pose: FloatArray, prior_cov: FloatArray,
                 max_iterations: int, absolute_tol: float, relative_tol: float, divergence_tol: float,
                 line_search: bool = False) -> None:
        self.query = Chain(query_odometry, query_cov)
        self.reference = Chain(reference_odometry, reference_cov)
        self.loop_cov = np.asarray(loop_cov, dtype=np.float64)
        self.loop_info = np.linalg.inv(self.loop_cov)
        self.loop_diagonal = bool(np.all(self.loop_info == np.diag(np.diag(self.loop_info))))
        self.prior_pose = np.asarray(prior_pose, dtype=np.float64).reshape(1, 3)
        self.prior_info = np.linalg.inv(np.asarray(prior_cov, dtype=np.float64))
        self.max_iterations = max_iterations
        self.absolute_tol, self.relative_tol, self.divergence_tol = absolute_tol, relative_tol, divergence_tol
        self.line_search = line_search

    # -- errors ------------------------------------------------------------------------------

    def _prefix(self, values: ChainValues) -> tuple[FloatArray, FloatArray]:
        if values.cost_prefix is None:
            prefix = tuple(np.concatenate([[0.0], np.cumsum(chain.step_costs(poses))])
                           for chain, poses in ((self.query, values.query), (self.reference, values.reference)))
            object.__setattr__(values, "cost_prefix", prefix)
        return values.cost_prefix  # type: ignore[return-value]

    def _free_error(self, plan: Plan, values: ChainValues) -> float:
        """The error of the factors outside the core: the free ends' odometry and the prior."""
        qp, rp = self._prefix(values)
        err = qp[plan.q_lo] + (qp[-1] - qp[plan.q_hi]) + rp[plan.r_lo] + (rp[-1] - rp[plan.r_hi])
        e = lie2.log(lie2.between(self.prior_pose, values.reference[:1]))[0]
        return max(0.0, float(err)) + 0.5 * float(e @ self.prior_info @ e)

    # -- one Gauss-Newton step ---------------------------------------------------------------

    def _step(self, plan: Batch, x: FloatArray, c: FloatArray, s: FloatArray, e: FloatArray,
              coefficients: tuple[FloatArray, FloatArray]) -> tuple[FloatArray, list[str]]:
        """The Gauss-Newton step of every problem of the batch from core poses ``x`` (cosines
        ``c``, sines ``s``, row errors ``e`` and their exp coefficients): the tangent step ``δ``
        per core pose (its own frame; :meth:`_retract` applies it) and each problem's status
        ("ok", or why its step failed; its rows of ``δ`` are then zero)."""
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
            lam = inverse_sym3(sigma)
            if lam is None:
                return np.zeros_like(x), ["indeterminate"] * len(plan.plans)
            mats, grads = blocks_by_shape(plan, phi, ad[loop_f], lam, j_inv, s_seg, e_l)
        else:
            # Batches of small systems only (the paper's methods) keep the general formulation,
            # so their results stay bit-identical to the solver's earlier versions.
            try:
                lam = np.linalg.inv(sigma)
            except np.linalg.LinAlgError:
                return np.zeros_like(x), ["indeterminate"] * len(plan.plans)
            mats, grads = blocks_general(plan, phi, ad[loop_f], lam, j_inv, s_seg, e_l)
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
                        and band_solve(flat_mats, band[0], band[1], r, solution[plan.grad_off[k] : plan.grad_off[k + 1]])):
                    status.append(sparse_solve(flat_mats, plan.sparse_entries(k), dim, r, solution[plan.grad_off[k] :]))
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
        return d, status

    @staticmethod
    def _retract(x: FloatArray, c: FloatArray, s: FloatArray, d: FloatArray) -> FloatArray:
        """Core poses ``x`` (cosines ``c``, sines ``s``) moved by tangent steps ``d``, as gtsam
        retracts: x ⊕ Exp(δ), Exp(δ) = (V(ω) v, ω)."""
        ea, eb = lie2.exp_coefficients(d[:, 2])
        tx, ty = ea * d[:, 0] - eb * d[:, 1], eb * d[:, 0] + ea * d[:, 1]
        out = np.empty_like(x)
        out[:, 0] = x[:, 0] + c * tx - s * ty
        out[:, 1] = x[:, 1] + s * tx + c * ty
        out[:, 2] = x[:, 2] + d[:, 2]
        return out

    def _line_search(self, batch: Batch, x: FloatArray, c: FloatArray, s: FloatArray, d: FloatArray,
                     status: list[str], core_err: list[float], starts: list[float] | None) -> StepTaken:
        """The Gauss-Newton step ``d`` of each problem scaled by its start length (``starts``, 1 =
        the whole step) where that lowers the problem's core error, else halved until it does (at
        most :data:`MAX_STEP_HALVINGS` times; a step that still raises it is not taken, so that
        problem has converged along its Gauss-Newton direction). ``starts`` None: plain
        Gauss-Newton, every step whole."""
        n = len(batch.plans)
        if starts is None:
            x_new = self._retract(x, c, s, d)
            c_new, s_new = np.cos(x_new[:, 2]), np.sin(x_new[:, 2])
            e, new_err, coefficients = residuals(batch, x_new, c_new, s_new)
            return StepTaken(x_new, c_new, s_new, e, coefficients, new_err, np.ones(n))
        scale = np.asarray(starts, dtype=np.float64).copy()
        sizes = np.diff(np.asarray(batch.pose_off))
        halvings = 0
        while True:
            step = d * np.repeat(scale, sizes)[:, None] if (scale != 1.0).any() else d
            x_new = self._retract(x, c, s, step)
            c_new, s_new = np.cos(x_new[:, 2]), np.sin(x_new[:, 2])
            e, new_err, coefficients = residuals(batch, x_new, c_new, s_new)
            worse = np.array([st == "ok" and not float(new_err[k]) <= core_err[k] for k, st in enumerate(status)])
            if halvings > MAX_STEP_HALVINGS or not worse.any():
                return StepTaken(x_new, c_new, s_new, e, coefficients, new_err, scale)
            halvings += 1
            scale[worse] = 0.0 if halvings > MAX_STEP_HALVINGS else 0.5 * scale[worse]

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
            plan = Plan(np.asarray(constraints, dtype=np.int64).reshape(-1, 2), self.query, self.reference,
                         self.loop_info, self.loop_cov, self.loop_diagonal)
            query, reference = initial.query, initial.reference
            plans.append(plan)
            cores.append(np.concatenate([query[plan.q_lo : plan.q_hi + 1],
                                         reference[plan.r_lo : plan.r_hi + 1]]).astype(np.float64))
        active = list(range(len(jobs)))
        batch = Batch(plans)
        x = np.concatenate(cores)
        c, s = np.cos(x[:, 2]), np.sin(x[:, 2])
        e, core_err, coefficients = residuals(batch, x, c, s)
        for k, (_, initial) in enumerate(jobs):
            err0.append(float(core_err[k]) + self._free_error(plans[k], initial))
        err = list(err0)
        core = [float(v) for v in core_err]  # the core's error alone, which a step changes
        length = [1.0] * len(jobs)  # each problem's first trial step length (line search)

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
                batch = Batch([plans[i] for i in active])
                x = np.concatenate(xs)
                c, s = np.cos(x[:, 2]), np.sin(x[:, 2])
                e, _, coefficients = residuals(batch, x, c, s)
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
            d, status = self._step(batch, x, c, s, e, coefficients)
            taken = self._line_search(batch, x, c, s, d, status, [core[i] for i in active],
                                      [length[i] for i in active] if self.line_search else None)
            x, c, s, e, coefficients, new_err = taken.x, taken.c, taken.s, taken.e, taken.coefficients, taken.error
            for k, i in enumerate(active):
                # The next step starts at twice this one's length (whole steps again within a few
                # iterations once Gauss-Newton's model holds): fewer halvings on long descents.
                length[i] = min(1.0, max(2.0 * float(taken.length[k]), 0.5 ** MAX_STEP_HALVINGS))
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
                err[i] = core[i] = value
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

    def _assemble(self, plan: Plan, x: FloatArray, e: FloatArray) -> ChainValues:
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
