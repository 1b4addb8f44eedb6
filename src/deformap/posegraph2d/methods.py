"""The registry of loop-selection methods of ``deformap solve``, and the methods.

A method is a function ``(graph, params) -> Selection`` registered once under a name with a
one-line description; ``--method``'s choices, the benchmark and the docs read :func:`method_names`
(registration order). Every method keeps the odometry and the gauge prior as known inliers and
judges only the candidate loops.

- ``none``: least squares over every loop.
- ``gnc``: gtsam's graduated non-convexity (``GncLMOptimizer``, truncated least squares, Yang et
  al., RA-L 2020), odometry and prior as known inliers, inlier threshold at ``probability``.
- ``gnc-default``: the same optimiser with gtsam's defaults (Geman-McClure, every factor robust).
- ``dcs``: dynamic covariance scaling (Agarwal et al., ICRA 2013; gtsam's ``mEstimator.DCS``) on
  the loops, one Levenberg-Marquardt solve.
- ``pcm``: the exact maximum clique (within ``clique_budget``) of the pair-cycle consistency graph
  of all loops that pass their odometry cycle (Mangelson et al., ICRA 2018), then least squares.
- ``cycle-gate`` (the default, ours): cycle tests, a variance factor, a Cauchy-kernel residual gate
  and a final least-squares solve; see :func:`cycle_gate`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import gtsam
import numpy as np
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from deformap.errors import InputError
from deformap.methods.cliques import maximum_clique
from deformap.posegraph2d.cycles import CYCLE_DOF, CycleTests, bound
from deformap.posegraph2d.factors import FactorGraph, loop_chi2, poses_of
from deformap.posegraph2d.gate import readmit, residual_gate, variance_factor
from deformap.posegraph2d.graph import PoseGraph2D
from deformap.posegraph2d.params import SolveParams

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
INLIER_WEIGHT = 0.5
"""A loop whose final robust weight exceeds this counts as an inlier (TLS weights end at 0 or 1)."""
DEFAULT_METHOD = "cycle-gate"
PCM_BLOCK = 500
"""Loops per row block of pcm's all-pairs test."""


@dataclass(frozen=True, eq=False)
class Selection:
    """What a method decided.

    Attributes:
        poses: (N, 3) solved poses (metres, radians) in the graph's frame (pose 0 at its initial value).
        inlier: (L,) which candidate loops it trusts, in input order.
        weight: (L,) each loop's final weight in the solve (1/0 for a hard choice).
        details: method-specific counts for the output (JSON-ready).
    """

    poses: FloatArray
    inlier: NDArray[np.bool_]
    weight: FloatArray
    details: dict[str, object] = field(default_factory=dict)


MethodFunction = Callable[[PoseGraph2D, SolveParams], Selection]


@dataclass(frozen=True)
class MethodSpec:
    """One registered method: its name, function and one-line description."""

    name: str
    function: MethodFunction
    description: str


_REGISTRY: dict[str, MethodSpec] = {}


def register(name: str, description: str) -> Callable[[MethodFunction], MethodFunction]:
    """Register a method under ``name`` (a name registered twice is a programming error)."""
    def wrap(function: MethodFunction) -> MethodFunction:
        if name in _REGISTRY:
            raise ValueError(f"method {name!r} registered twice")
        _REGISTRY[name] = MethodSpec(name, function, description)
        return function
    return wrap


def method_names() -> tuple[str, ...]:
    """The registered methods, in registration order."""
    return tuple(_REGISTRY)


def get_method(name: str) -> MethodSpec:
    """The method called ``name``; an unknown name is an :class:`InputError` listing the known ones."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise InputError(f"--method: unknown method {name!r} (known: {', '.join(_REGISTRY)})") from None


def _hard(graph: PoseGraph2D, poses: FloatArray, chosen: IntArray, details: dict[str, object]) -> Selection:
    inlier = np.zeros(len(graph.loops), dtype=bool)
    inlier[chosen] = True
    return Selection(poses, inlier, inlier.astype(np.float64), details)


@register("none", "plain least squares over every loop (no outlier rejection)")
def least_squares(graph: PoseGraph2D, params: SolveParams) -> Selection:
    """Levenberg-Marquardt over odometry, prior and every loop, from the initial poses."""
    every = np.arange(len(graph.loops))
    return _hard(graph, FactorGraph(graph).least_squares(every, graph.initial, params.max_iterations), every, {})


def _gnc(graph: PoseGraph2D, params: SolveParams, defaults: bool) -> Selection:
    factors = FactorGraph(graph)
    every = np.arange(len(graph.loops))
    inner = gtsam.LevenbergMarquardtParams()
    if not defaults:
        inner.setMaxIterations(params.max_iterations)
    gnc_params = gtsam.GncLMParams(inner)
    if not defaults:
        gnc_params.setLossType(gtsam.GncLossType.TLS)
        gnc_params.setKnownInliers(list(range(factors.known)))
    optimizer = gtsam.GncLMOptimizer(factors.with_loops(every), factors.values(graph.initial), gnc_params)
    if not defaults:
        optimizer.setInlierCostThresholdsAtProbability(params.probability)
    poses = poses_of(optimizer.optimize())
    weight = np.asarray(optimizer.getWeights(), dtype=np.float64)[factors.known:]
    return Selection(poses, weight > INLIER_WEIGHT, weight, {})


@register("gnc", "gtsam GNC, truncated least squares, odometry and prior as known inliers")
def gnc(graph: PoseGraph2D, params: SolveParams) -> Selection:
    """GNC-TLS (module docstring)."""
    return _gnc(graph, params, defaults=False)


@register("gnc-default", "gtsam GNC with its defaults (Geman-McClure, every factor robust)")
def gnc_default(graph: PoseGraph2D, params: SolveParams) -> Selection:
    """GNC as gtsam's defaults run it: no known inliers, gtsam's loss and thresholds."""
    return _gnc(graph, params, defaults=True)


@register("dcs", "dynamic covariance scaling (Agarwal et al. 2013), gtsam's mEstimator.DCS on the loops")
def dcs(graph: PoseGraph2D, params: SolveParams) -> Selection:
    """One Levenberg-Marquardt solve with the DCS kernel on every loop; a loop's weight is the
    kernel's weight at its final whitened residual."""
    factors = FactorGraph(graph)
    every = np.arange(len(graph.loops))
    phi = float(params.dcs_phi)
    graph_dcs = factors.with_loops(every, kernel=lambda: gtsam.noiseModel.mEstimator.DCS.Create(phi))
    lm = gtsam.LevenbergMarquardtParams()
    lm.setMaxIterations(params.max_iterations)
    poses = poses_of(gtsam.LevenbergMarquardtOptimizer(graph_dcs, factors.values(graph.initial), lm).optimize())
    kernel = gtsam.noiseModel.mEstimator.DCS.Create(phi)
    residual = np.sqrt(loop_chi2(graph.loops, poses))
    weight = np.array([kernel.weight(float(r)) for r in residual.tolist()])
    return Selection(poses, weight > INLIER_WEIGHT, weight, {})


def _odometry_passers(tests: CycleTests, limit: float) -> IntArray:
    return np.flatnonzero(tests.odometry_chi2() <= limit)


@register("pcm", "exact maximum clique of pair-cycle-consistent loops (Mangelson et al. 2018), then least squares")
def pcm(graph: PoseGraph2D, params: SolveParams) -> Selection:
    """PCM: every pair of the loops that pass their odometry cycle is tested (O(L²)); the maximum
    clique of the consistency graph (``deformap.methods.cliques``, exact unless ``clique_budget``
    maximal cliques did not suffice: ``details["clique_exact"]`` says which) is solved by least squares."""
    tests = CycleTests(graph.chain(), graph.loops)
    limit = bound(params.probability)
    candidates = _odometry_passers(tests, limit)
    n = candidates.size
    adjacency = np.eye(n, dtype=bool)
    for start in range(0, n, PCM_BLOCK):
        rows = np.arange(start, min(n, start + PCM_BLOCK))
        a, b = np.meshgrid(rows, np.arange(n), indexing="ij")
        upper = b > a
        a, b = a[upper], b[upper]
        ok = tests.pair_chi2(candidates[a], candidates[b]) <= limit
        adjacency[a[ok], b[ok]] = True
        adjacency[b[ok], a[ok]] = True
    clique = maximum_clique(adjacency, np.ones(n, dtype=bool), np.zeros(n), params.clique_budget)
    chosen = candidates[clique.vertices]
    poses = FactorGraph(graph).least_squares(chosen, graph.initial, params.max_iterations)
    return _hard(graph, poses, chosen, {"odometry_cycle_rejected": len(graph.loops) - n, "pair_tests": n * (n - 1) // 2,
                                        "clique_exact": bool(clique.exact), "cliques_enumerated": int(clique.enumerated)})


def _cauchy_solve(factors: FactorGraph, chosen: IntArray, start: FloatArray, scale: float,
                  max_iterations: int) -> FloatArray:
    kernel = gtsam.noiseModel.mEstimator.Cauchy.Create(scale)
    lm = gtsam.LevenbergMarquardtParams()
    lm.setMaxIterations(max_iterations)
    graph = factors.with_loops(chosen, kernel=lambda: kernel)
    return poses_of(gtsam.LevenbergMarquardtOptimizer(graph, factors.values(start), lm).optimize())


@register("cycle-gate", "ours: odometry- and pair-cycle tests, variance factor, Cauchy residual gate, least squares")
def cycle_gate(graph: PoseGraph2D, params: SolveParams) -> Selection:
    """deformap's selector, built from the cycle tests of :mod:`deformap.posegraph2d.cycles`.

    1. **Odometry cycle**: a loop whose measurement disagrees with the odometry between its ends
       (chi-square bound at ``probability``) is rejected for good.
    2. **Short pair cycles**: every two surviving loops whose ends are each within ``window`` poses
       are tested; a loop that agrees with none of them (no support) is left out of the start.
       Loops joined by passing pairs form clusters (connected components).
    3. **Variance factor** ``s`` (:func:`variance_factor`) of the short cycles: the Cauchy kernel
       of the gate's solves has scale ``sqrt(s)`` in the file's whitened units, so a false loop
       that sits many true standard deviations off pulls little even where the file's information
       is loose.
    4. **Residual gate**: solve the odometry, the prior and the supported loops with that kernel
       from the initial poses; while any loop's squared residual exceeds the bound, drop the
       failing loops of the clusters holding a loop at least ``drop_fraction`` of the worst, and
       solve again from the initial poses.
    5. **Final least squares** over the loops kept, then up to ``readmit_rounds`` rounds of
       re-admission: every loop that passed step 1 and passes the bound at the solution is kept,
       and the graph solved again.

    Cost: O(L) odometry-cycle tests, O(L·k) pair tests for k loops per window, and one sparse
    solve per gate round (a few rounds: the worst clusters go together).
    """
    tests = CycleTests(graph.chain(), graph.loops)
    limit = bound(params.probability)
    n = len(graph.loops)
    passed = tests.odometry_chi2() <= limit
    a, b = tests.window_pairs(params.window, np.flatnonzero(passed))
    pair = tests.pair_chi2(a, b)
    ok = pair <= limit
    support = np.bincount(np.concatenate([a[ok], b[ok]]), minlength=n)
    _, cluster = connected_components(coo_matrix((np.ones(int(ok.sum())), (a[ok], b[ok])), shape=(n, n)),
                                      directed=False)
    scale = float(np.sqrt(variance_factor(pair)))
    factors = FactorGraph(graph)
    gated = residual_gate(lambda c: _cauchy_solve(factors, c, graph.initial, scale, params.max_iterations),
                          lambda c, p: loop_chi2(graph.loops.take(c), p),
                          np.flatnonzero(passed & (support >= 1)), cluster, limit, params.drop_fraction)
    chosen, gate_rounds = gated.chosen, gated.rounds
    poses = factors.least_squares(chosen, graph.initial, params.max_iterations)
    chosen, poses, readmitted = readmit(lambda c, start: factors.least_squares(c, start, params.max_iterations),
                                        lambda p: loop_chi2(graph.loops, p), passed, chosen, poses, limit,
                                        params.readmit_rounds)
    return _hard(graph, poses, chosen, {
        "odometry_cycle_rejected": int((~passed).sum()), "pair_tests": int(a.size),
        "unsupported": int((passed & (support == 0)).sum()), "variance_factor": scale**2,
        "gate_rounds": gate_rounds, "readmit_rounds": readmitted})
