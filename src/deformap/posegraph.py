"""The merged pose graph of a hypothesis (docs/design.md, "Merged pose graph"), built and solved with gtsam.

Variables: all Q query poses (keys ``0..Q-1``) and R reference poses (keys ``Q..Q+R-1``), every
one in the reference map's frame. Factors:

- odometry of each map: ``BetweenFactorPose2(i, i+1, odometry[i])`` with the map's own
  ``odometry_cov[i]`` (both maps);
- a tight prior on the first reference pose at its reference-frame estimate, which fixes the
  gauge (the merged map is expressed in the reference frame);
- one loop factor per constraint ``(q, r)``: ``BetweenFactorPose2(q, Q + r, identity)`` with the
  config's loop model (:class:`deformap.loopmodel.LoopModel`): the two images are assumed taken
  from the same pose. :func:`loop_graph` is the one place that assembles loop factors, with or
  without a robust kernel.

The odometry factors and the prior are the same for every hypothesis of a task, so
:class:`MergedPoseGraph` builds them once and each solve only appends its loop factors to a
shallow copy (gtsam shares the factor objects). Nothing here reads or writes files.

Two solvers minimise this one graph: gtsam's Gauss-Newton (the reference), and the chain solver
of :mod:`deformap.chainsolver`, an exact Gauss-Newton of our own that exploits the two chains
(``Config.solver``, default ``"chain"``). The chain solver hands a solve over to gtsam, from the
same initial values, when it meets a numerical failure or the cases listed by
``Config.solver_handover``; a solve's values are then gtsam ``Values`` instead of
:class:`~deformap.chainsolver.ChainValues`, and every method here accepts either.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import gtsam
import numpy as np
from numpy.typing import ArrayLike, NDArray

from deformap import progress
from deformap.chainsolver import ChainSolver, ChainValues
from deformap.config import Config
from deformap.kinds import Optimizer, Solver
from deformap.loopmodel import LoopModel
from deformap.maps import Map

PRIOR_SIGMA_XY_M = 1e-4
"""Standard deviation of the gauge prior's translation: tight, so the reference frame stays put."""
PRIOR_SIGMA_THETA_RAD = 1e-5
"""Standard deviation of the gauge prior's heading."""
RELATIVE_ERROR_TOL = 1e-5
"""A solve has converged when an iteration lowers the error by less than this fraction."""
ABSOLUTE_ERROR_TOL = 1e-5
"""... or by less than this absolute amount (the error is half the sum of squared whitened residuals)."""
DIVERGENCE_TOL = 1e-6
"""A solve that settles at an error above the initial one by more than this fraction diverged."""


INDETERMINATE = "indeterminate linear system"
DEFAULT_ORDERING = "COLAMD"
DEFAULT_LINEAR_SOLVER = "MULTIFRONTAL_CHOLESKY"


@dataclass(frozen=True)
class SolveOutcome:
    """The result of one graph solve.

    Attributes:
        values: the solution, or None if failed: gtsam Values (keys as in the module docstring)
            from gtsam, :class:`~deformap.chainsolver.ChainValues` from the chain solver.
        failed: why the solve failed (non-convergence, indeterminate system, non-finite result),
            or None on success.
        iterations: solver iterations run.
        initial_error, final_error: the graph error before and after (half the sum of squared
            whitened residuals; ``nan`` where not computed).
        seconds: wall time of the solve, including appending the loop factors.
        solver: which solver gave the outcome: ``"chain"`` or ``"gtsam"`` (also after a handover).
        last: the last iterate of a solve stopped by the iteration cap (None otherwise: also
            when ``values`` is set); the solve still counts as failed, a caller may judge it.
    """

    values: gtsam.Values | ChainValues | None
    failed: str | None
    iterations: int
    initial_error: float
    final_error: float
    seconds: float
    solver: str = "gtsam"
    last: gtsam.Values | ChainValues | None = None


def _diagonal_noise(sigma_xy_m: float, sigma_theta_rad: float) -> gtsam.noiseModel.Base:
    return gtsam.noiseModel.Diagonal.Sigmas(np.array([sigma_xy_m, sigma_xy_m, sigma_theta_rad]))


def loop_noise(model: LoopModel) -> gtsam.noiseModel.Base:
    """The gtsam noise model of one loop factor (:class:`~deformap.loopmodel.LoopModel`'s sigmas)."""
    return gtsam.noiseModel.Diagonal.Sigmas(model.sigmas())


def loop_graph(base: gtsam.NonlinearFactorGraph, keys_a: ArrayLike, keys_b: ArrayLike,
               noise: gtsam.noiseModel.Base, cauchy_scale: float | None = None) -> gtsam.NonlinearFactorGraph:
    """The one builder of loop graphs: ``base``'s factors (shared, not copied) followed by one
    identity ``BetweenFactorPose2(keys_a[k], keys_b[k])`` per loop with ``noise``, wrapped in a
    Cauchy robust kernel of ``cauchy_scale`` (whitened units) when given. Used by the merged
    pose graph, the merge's acceptance test and its joint graph."""
    graph = gtsam.NonlinearFactorGraph()
    graph.push_back(base)
    model = noise if cauchy_scale is None else gtsam.noiseModel.Robust.Create(
        gtsam.noiseModel.mEstimator.Cauchy.Create(cauchy_scale), noise)
    between, identity = gtsam.BetweenFactorPose2, gtsam.Pose2()
    for a, b in zip(np.asarray(keys_a, dtype=np.int64).tolist(), np.asarray(keys_b, dtype=np.int64).tolist()):
        graph.add(between(a, b, identity, model))
    return graph


def _odometry_noise_models(cov: NDArray[np.float64]) -> list[gtsam.noiseModel.Base]:
    """One gtsam noise model per odometry step; identical covariances share one model.

    Diagonal covariances (the usual case) become cheap diagonal models; a full covariance
    becomes a Gaussian model from its matrix.
    """
    models: dict[bytes, gtsam.noiseModel.Base] = {}
    out = []
    off_diagonal = np.abs(cov - cov * np.eye(3)).max(axis=(1, 2)) if cov.size else np.zeros(0)
    for c, off in zip(cov, off_diagonal):
        key = c.tobytes()
        model = models.get(key)
        if model is None:
            if off == 0.0:
                model = gtsam.noiseModel.Diagonal.Variances(np.diag(c).copy())
            else:
                model = gtsam.noiseModel.Gaussian.Covariance(c)
            models[key] = model
        out.append(model)
    return out


def add_odometry(graph: gtsam.NonlinearFactorGraph, first_key: int, odometry: ArrayLike,
                 odometry_cov: ArrayLike) -> gtsam.NonlinearFactorGraph:
    """The one builder of a session's odometry factors: ``BetweenFactorPose2(first_key + i,
    first_key + i + 1, odometry[i])`` with that step's covariance (``odometry`` (N - 1, 3): x m,
    y m, θ rad in the earlier pose's frame; ``odometry_cov`` (N - 1, 3, 3)), added to ``graph``.
    Used by the merged pose graph, the merge's joint graph and the stretch test's information."""
    between, pose2 = gtsam.BetweenFactorPose2, gtsam.Pose2
    models = _odometry_noise_models(np.asarray(odometry_cov, dtype=np.float64))
    for i, ((dx, dy, dth), model) in enumerate(zip(np.asarray(odometry, dtype=np.float64).tolist(), models),
                                               start=int(first_key)):
        graph.add(between(i, i + 1, pose2(dx, dy, dth), model))
    return graph


def insert_poses(values: gtsam.Values, first_key: int, poses: NDArray[np.float64]) -> gtsam.Values:
    """Insert (n, 3) poses (x m, y m, θ rad, in the graph's frame) as ``Pose2`` under keys
    ``first_key .. first_key + n - 1``; returns ``values`` (gtsam has no batch insert)."""
    pose2, insert = gtsam.Pose2, values.insert
    for k, (x, y, th) in enumerate(poses.tolist(), start=first_key):
        insert(k, pose2(x, y, th))
    return values


class MergedPoseGraph:
    """The factors shared by every hypothesis of one (query, reference) task, and the solver.

    Args:
        query, reference: the two maps (poses in their own frames, odometry with covariances).
        config: loop-constraint sigmas and the solver's iteration cap and optimizer.
        ordering: gtsam's elimination ordering ("COLAMD" or "METIS").
        linear_solver: gtsam's linear solver ("MULTIFRONTAL_CHOLESKY", "MULTIFRONTAL_QR",
            "SEQUENTIAL_CHOLESKY", "SEQUENTIAL_QR"). The defaults are the fastest measured
            (docs/rerank.md); the others exist for that measurement.
    """

    def __init__(self, query: Map, reference: Map, config: Config, *, ordering: str = DEFAULT_ORDERING,
                 linear_solver: str = DEFAULT_LINEAR_SOLVER) -> None:
        self.ordering = ordering
        self.linear_solver = linear_solver
        self.query_size = len(query)
        self.reference_size = len(reference)
        self.optimizer = Optimizer(config.solver.optimizer)
        self.max_iterations = config.solver.max_iterations
        # The chain solver is exact Gauss-Newton; Levenberg-Marquardt stays gtsam's.
        self.use_chain = config.solver.kind == Solver.CHAIN and self.optimizer is Optimizer.GAUSS_NEWTON
        self.handover_on = frozenset(config.solver.handover)
        self.loop_model = config.loops
        self.loop_noise = loop_noise(self.loop_model)
        self._reference_origin = np.asarray(reference.poses[0], dtype=np.float64)
        self._reference_estimate = np.asarray(reference.poses, dtype=np.float64)
        self._reference_values: gtsam.Values | None = None
        self._maps = (query, reference)
        self._base: gtsam.NonlinearFactorGraph | None = None
        self.chain = ChainSolver(
            query.odometry, query.odometry_cov, reference.odometry, reference.odometry_cov,
            self.loop_model.covariance(),
            self._reference_origin, np.diag([PRIOR_SIGMA_XY_M**2, PRIOR_SIGMA_XY_M**2, PRIOR_SIGMA_THETA_RAD**2]),
            self.max_iterations, ABSOLUTE_ERROR_TOL, RELATIVE_ERROR_TOL, DIVERGENCE_TOL,
            line_search=bool(config.solver.line_search),
        ) if self.use_chain else None
        self.solves = 0
        self.solve_seconds = 0.0
        self.qr_retries = 0
        self.handovers = 0
        """Chain solves handed over to gtsam."""
        self.iterations = 0
        """Solver iterations over all solves (a handed-over solve counts both solvers')."""

    @property
    def base(self) -> gtsam.NonlinearFactorGraph:
        """The shared factors as a gtsam graph, built on first use (the chain solver never needs
        them unless it hands a solve over)."""
        if self._base is None:
            self._base = self._shared_factors(*self._maps)
        return self._base

    def _shared_factors(self, query: Map, reference: Map) -> gtsam.NonlinearFactorGraph:
        graph = gtsam.NonlinearFactorGraph()
        x, y, th = self._reference_origin
        graph.add(gtsam.PriorFactorPose2(self.query_size, gtsam.Pose2(x, y, th),
                                         _diagonal_noise(PRIOR_SIGMA_XY_M, PRIOR_SIGMA_THETA_RAD)))
        for offset, m in ((0, query), (self.query_size, reference)):
            add_odometry(graph, offset, m.odometry, m.odometry_cov)
        return graph

    # -- values <-> arrays --------------------------------------------------------------------

    def values_from_poses(self, merged_query: ArrayLike, merged_reference: ArrayLike) -> gtsam.Values | ChainValues:
        """Initial values from (Q, 3) query and (R, 3) reference poses in the reference frame:
        :class:`~deformap.chainsolver.ChainValues` for the chain solver, else gtsam Values."""
        q = np.asarray(merged_query, dtype=np.float64)
        r = np.asarray(merged_reference, dtype=np.float64)
        if q.shape != (self.query_size, 3) or r.shape != (self.reference_size, 3):
            raise ValueError(f"expected ({self.query_size}, 3) and ({self.reference_size}, 3) poses, "
                             f"got {q.shape} and {r.shape}")
        if self.use_chain:
            return ChainValues(q.copy(), r.copy())
        return self.gtsam_values(q, r)

    def gtsam_values(self, q: NDArray[np.float64], r: NDArray[np.float64]) -> gtsam.Values:
        """gtsam Values from (Q, 3) query and (R, 3) reference poses in the reference frame."""
        # A seed's reference part is the reference's own estimate: insert it once per task and
        # copy it (a C++ copy), so each seed only pays for its query poses.
        if np.array_equal(r, self._reference_estimate):
            if self._reference_values is None:
                self._reference_values = insert_poses(gtsam.Values(), self.query_size, r)
            values = gtsam.Values(self._reference_values)
        else:
            values = insert_poses(gtsam.Values(), self.query_size, r)
        return insert_poses(values, 0, q)

    def poses_from_values(self, values: gtsam.Values | ChainValues) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The (Q, 3) merged query and (R, 3) merged reference poses of a solution."""
        if isinstance(values, ChainValues):
            return values.query.copy(), values.reference.copy()
        # extractPose2 returns the poses in key order (Values is ordered by key).
        poses = np.asarray(gtsam.utilities.extractPose2(values), dtype=np.float64)
        return poses[: self.query_size].copy(), poses[self.query_size :].copy()

    # -- solving -----------------------------------------------------------------------------

    def graph_with(self, constraints: ArrayLike, cauchy_scale: float | None = None) -> gtsam.NonlinearFactorGraph:
        """The merged graph: the shared factors plus one loop factor per constraint (q, r), under
        a Cauchy kernel of ``cauchy_scale`` (whitened units) when one is given
        (:func:`loop_graph`)."""
        c = np.asarray(constraints, dtype=np.int64).reshape(-1, 2)
        return loop_graph(self.base, c[:, 0], self.query_size + c[:, 1], self.loop_noise, cauchy_scale)

    def solve(self, constraints: ArrayLike, initial: gtsam.Values | ChainValues) -> SolveOutcome:
        """Solve the merged graph of ``constraints`` from ``initial`` values.

        Never raises for a numerical failure: a system gtsam finds indeterminate, a solve that does
        not converge within ``solver_max_iterations`` or diverges, or a non-finite result gives an
        outcome with ``failed`` set and no values. A Cholesky solve that meets an indeterminate
        system is retried once with QR before it is declared failed. With the chain solver, a solve
        it cannot finish (a numerical failure, or an outcome named in ``Config.solver_handover``)
        is solved again by gtsam from the same initial values, and gtsam's outcome stands.
        """
        start = time.perf_counter()
        cons = np.asarray(constraints, dtype=np.int64).reshape(-1, 2)
        outcome = None
        if self.chain is not None and cons.shape[0] > 0:
            start_values = initial if isinstance(initial, ChainValues) else ChainValues(*self.poses_from_values(initial))
            chained = self.chain.solve(cons, start_values)
            self.iterations += chained.iterations
            outcome = SolveOutcome(chained.values, chained.failed, chained.iterations, chained.initial_error,
                                   chained.final_error, time.perf_counter() - start, "chain", chained.last)
            if chained.kind in self.handover_on or chained.kind in ("indeterminate", "non-finite"):
                self.handovers += 1
                outcome = self._gtsam_solve(cons, self.gtsam_values(start_values.query, start_values.reference), start)
        elif self.chain is not None:
            # No constraint: the query floats (gtsam reports the indeterminate system).
            outcome = self._gtsam_solve(cons, self._as_gtsam(initial), start)
        else:
            outcome = self._gtsam_solve(cons, self._as_gtsam(initial), start)
        self.solves += 1
        self.solve_seconds += outcome.seconds
        progress.advance("solves")
        return outcome

    def solve_many(self, jobs: list[tuple[ArrayLike, gtsam.Values | ChainValues]]) -> list[SolveOutcome]:
        """Independent solves ``(constraints, initial)``, each with the outcome :meth:`solve`
        gives it. The chain solver runs them as one batch (one vectorised pass per Gauss-Newton
        step over all of them, each keeping its own iterations and stopping rules); a batched
        solve's ``seconds`` is its share of the batch's wall time (the batch divided evenly).
        With gtsam they run one after the other."""
        if self.chain is None:
            return [self.solve(c, v) for c, v in jobs]
        start = time.perf_counter()
        cons = [np.asarray(c, dtype=np.int64).reshape(-1, 2) for c, _ in jobs]
        batched = [k for k, c in enumerate(cons) if c.shape[0] > 0]
        starts = [jobs[k][1] if isinstance(jobs[k][1], ChainValues) else ChainValues(*self.poses_from_values(jobs[k][1]))
                  for k in batched]
        chained = self.chain.solve_many([(cons[k], v) for k, v in zip(batched, starts)]) if batched else []
        share = (time.perf_counter() - start) / max(1, len(batched))
        outcomes: list[SolveOutcome | None] = [None] * len(jobs)
        for k, v, o in zip(batched, starts, chained):
            self.iterations += o.iterations
            outcome = SolveOutcome(o.values, o.failed, o.iterations, o.initial_error, o.final_error, share, "chain",
                                   o.last)
            if o.kind in self.handover_on or o.kind in ("indeterminate", "non-finite"):
                self.handovers += 1
                outcome = self._gtsam_solve(cons[k], self.gtsam_values(v.query, v.reference), time.perf_counter())
            outcomes[k] = outcome
        for k, c in enumerate(cons):
            if outcomes[k] is None:  # no constraint: gtsam reports the indeterminate system
                outcomes[k] = self._gtsam_solve(c, self._as_gtsam(jobs[k][1]), time.perf_counter())
        for o in outcomes:
            self.solves += 1
            self.solve_seconds += o.seconds  # type: ignore[union-attr]
        progress.advance("solves", len(outcomes))
        return outcomes  # type: ignore[return-value]

    def _as_gtsam(self, values: gtsam.Values | ChainValues) -> gtsam.Values:
        if isinstance(values, ChainValues):
            return self.gtsam_values(values.query, values.reference)
        return values

    def _gtsam_solve(self, constraints: NDArray[np.int64], initial: gtsam.Values, start: float) -> SolveOutcome:
        graph = self.graph_with(constraints)
        outcome = self._iterate(graph, initial, start, self.linear_solver)
        if outcome.failed and outcome.failed.startswith(INDETERMINATE) and "CHOLESKY" in self.linear_solver:
            # Cholesky squares the condition number: a long free tail of a map (hundreds of poses
            # past the last constraint) has a bending mode soft enough that its pivots drown in
            # roundoff although the system is well-posed. QR works on the Jacobian itself.
            self.qr_retries += 1
            outcome = self._iterate(graph, initial, start, "MULTIFRONTAL_QR")
        self.iterations += outcome.iterations
        return outcome

    def _make_optimizer(self, graph: gtsam.NonlinearFactorGraph, initial: gtsam.Values,
                        linear_solver: str) -> gtsam.NonlinearOptimizer:
        gauss_newton = self.optimizer is Optimizer.GAUSS_NEWTON
        params = gtsam.GaussNewtonParams() if gauss_newton else gtsam.LevenbergMarquardtParams()
        params.setMaxIterations(self.max_iterations)
        # One elimination ordering per solve instead of one per iteration (the graph's structure
        # does not change between iterations).
        make_ordering = (gtsam.Ordering.MetisNonlinearFactorGraph if self.ordering == "METIS"
                         else gtsam.Ordering.ColamdNonlinearFactorGraph)
        params.setOrdering(make_ordering(graph))
        params.setLinearSolverType(linear_solver)
        if gauss_newton:
            return gtsam.GaussNewtonOptimizer(graph, initial, params)
        return gtsam.LevenbergMarquardtOptimizer(graph, initial, params)

    def _iterate(self, graph: gtsam.NonlinearFactorGraph, initial: gtsam.Values, start: float,
                 linear_solver: str) -> SolveOutcome:
        def failure(reason: str, iterations: int, err0: float, err: float) -> SolveOutcome:
            return SolveOutcome(None, reason, iterations, err0, err, time.perf_counter() - start)

        err0 = float(graph.error(initial))
        if not math.isfinite(err0):
            return failure("non-finite error at the initial values", 0, err0, err0)
        optimizer = self._make_optimizer(graph, initial, linear_solver)
        err = err0
        # Iterating here rather than calling optimize() tells convergence from the iteration cap,
        # and lets Gauss-Newton go on after a step that raised the error (gtsam's own loop stops
        # there and calls it converged); Levenberg-Marquardt never accepts such a step.
        for iteration in range(1, self.max_iterations + 1):
            try:
                optimizer.iterate()
            except RuntimeError as exc:  # gtsam's IndeterminantLinearSystemException and kin
                reason = " ".join(str(exc).split())[:200]
                return failure(f"{INDETERMINATE}: {reason}", iteration, err0, err)
            new_err = float(optimizer.error())
            if not math.isfinite(new_err):
                return failure(f"non-finite error after iteration {iteration}", iteration, err0, new_err)
            change = abs(err - new_err)
            err = new_err
            if change <= ABSOLUTE_ERROR_TOL or change <= RELATIVE_ERROR_TOL * err:
                if err > err0 * (1.0 + DIVERGENCE_TOL) + ABSOLUTE_ERROR_TOL:
                    return failure(f"diverged: settled at error {err:.6g} above the initial {err0:.6g}",
                                   iteration, err0, err)
                return SolveOutcome(optimizer.values(), None, iteration, err0, err, time.perf_counter() - start)
        return SolveOutcome(None, f"did not converge within {self.max_iterations} iterations "
                            f"(error {err0:.6g} -> {err:.6g})", self.max_iterations, err0, err,
                            time.perf_counter() - start, last=optimizer.values())
