"""The joint pose graph of all sessions, its loops selected by GNC or by ``cycle-gate``.

Variables: every pose of every session, session ``k``'s pose ``i`` under key ``offset[k] + i``,
all in one common frame, the frame of the first session (its own dead-reckoning frame). Factors:

- each session's odometry, ``BetweenFactorPose2`` with its own covariance (known inliers);
- one gauge prior on the first session's first pose at its own estimate (a known inlier), and
  one on the first session of any group of sessions that no accepted pair links to the first
  (each such group keeps its own frame and is reported as a separate component);
- every loop of every accepted pair, ``BetweenFactorPose2(query pose, reference pose, identity)``
  with the config's loop noise: the outlier candidates.

GNC with the truncated-least-squares loss (Yang et al., RA-L 2020; ``gtsam.GncLMOptimizer``,
inlier threshold ``chi2.ppf(merge_probability, 3)``) decides which loops to trust, so a wrong pair
that slipped through the pair's verdict loses its loops instead of bending the map. GNC starts
from a Levenberg-Marquardt solve with a Cauchy kernel on the loops, and each of its rounds runs
at most ``GNC_INNER_ITERATIONS`` LM iterations: with gtsam's defaults (from the rigid placement,
100 LM iterations per round) the 4-session world's graph took 270-400 s, this way about 30 s
(2 shared cores), with the same loops kept. The final poses are a plain Levenberg-Marquardt
solve of the odometry, the priors and the loops GNC kept, from GNC's solution: exactly the
least-squares optimum of the graph that the g2o export holds.

With ``merge.joint_solver = "cycle-gate"`` the loops are selected instead by the pair cycles,
variance factor, residual gate and re-admission of ``deformap solve``'s default
(:func:`_gate`, :mod:`deformap.posegraph2d.gate`), each accepted pair's loops tested only among
themselves; docs/solve.md measures both on the merge benchmark.

Initial values: sessions are placed by a breadth-first walk over the accepted pairs from the first
session, composing each pair's rigid transform (query frame in reference frame).
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import gtsam
import numpy as np
from numpy.typing import NDArray

from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from deformap.geometry import se2
from deformap.config import Config
from deformap.consistency import PairTests, chain_covariance
from deformap.maps import Map
from deformap.loopmodel import INLIER_WEIGHT
from deformap.posegraph import PRIOR_SIGMA_THETA_RAD, PRIOR_SIGMA_XY_M, add_odometry, insert_poses, loop_graph, loop_noise
from deformap.posegraph2d.cycles import bound, window_pairs
from deformap.posegraph2d.gate import readmit, residual_gate, variance_factor
from deformap.posegraph2d.params import SolveParams

GNC_MAX_ITERATIONS = 100
"""Cap on GNC's outer iterations (each runs one Levenberg-Marquardt solve)."""
GNC_INNER_ITERATIONS = 5
"""Levenberg-Marquardt iterations per GNC round (see the module docstring)."""
GNC_MU_STEP = 2.0
"""Factor by which GNC's control parameter mu grows each round (gtsam's ``lambdaStep``, default
1.4, Yang et al.'s value): the truncated-least-squares surrogate reaches the plain TLS loss in
about half the rounds. Measured on the merge benchmark's joint graphs (seeds 0-2 4 sessions, seed
0 8 and 16 sessions): the same loops kept to the last one and the same poses, GNC 15.3 -> 7.0 s
(8 sessions) and 81 -> 42 s (16 sessions) on one core (docs/merge.md, "The joint graph")."""
CAUCHY_SCALE = 1.0
"""Scale (whitened units) of the Cauchy kernel of GNC's starting solve."""
FINAL_MAX_ITERATIONS = 500
"""Iteration cap of the final least-squares solve over the kept loops."""
FINAL_ERROR_TOL = 1e-12
"""Relative and absolute error decrease at which the final solve stops."""


@dataclass(frozen=True)
class Link:
    """The loops one accepted pair contributes.

    Attributes:
        query, reference: session names (equal for a session's own revisits).
        loops: (k, 2) int64 (query pose index, reference pose index).
        transform: the query's frame in the reference's frame ``(x m, y m, θ rad)``.
    """

    query: str
    reference: str
    loops: NDArray[np.int64]
    transform: NDArray[np.float64]


@dataclass(frozen=True)
class JointSolution:
    """The merged map.

    Attributes:
        poses: each session's (N, 3) poses in the common frame (metres, radians).
        initial: each session's poses as placed before the solve (rigidly moved dead reckoning).
        components: groups of session names linked by accepted pairs (the first holds the first session).
        loops: (L, 4) int64 every candidate loop as (query session index, query pose, reference
            session index, reference pose); ``inlier`` (L,) bool which of them GNC kept.
        offsets: first key of each session.
        seconds: wall time of GNC and the final solve.
        iterations: LM iterations of the final solve (0 when there are no loops).
        loop_chi2: (L,) squared Mahalanobis norm of each candidate loop's residual under the loop
            noise in the final poses (kept or not): how much the merged map disagrees with it.
        details: the loop selection's name (``merge.joint_solver``) and its own counts (JSON-ready).
    """

    poses: dict[str, NDArray[np.float64]]
    initial: dict[str, NDArray[np.float64]]
    components: list[list[str]]
    loops: NDArray[np.int64]
    inlier: NDArray[np.bool_]
    offsets: dict[str, int]
    seconds: float
    iterations: int
    loop_chi2: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    details: dict[str, object] = field(default_factory=dict)


def _placements(names: list[str], links: list[Link]) -> tuple[dict[str, NDArray[np.float64]], list[list[str]]]:
    """Each session's frame in the common frame, and the connected components (BFS from each root)."""
    neighbours: dict[str, list[tuple[str, NDArray[np.float64]]]] = {n: [] for n in names}
    for link in links:
        if link.query == link.reference:
            continue
        t = np.asarray(link.transform, dtype=np.float64)
        neighbours[link.reference].append((link.query, t))          # frame(query) = frame(ref) ∘ T
        neighbours[link.query].append((link.reference, se2.inverse(t)))
    frames: dict[str, NDArray[np.float64]] = {}
    components: list[list[str]] = []
    for root in names:
        if root in frames:
            continue
        frames[root] = np.zeros(3)
        component, queue = [root], deque([root])
        while queue:
            here = queue.popleft()
            for other, t in neighbours[here]:
                if other not in frames:
                    frames[other] = se2.compose(frames[here], t)
                    component.append(other)
                    queue.append(other)
        components.append(sorted(component, key=names.index))
    return frames, components


def linked_components(names: list[str], links: list[Link]) -> list[list[str]]:
    """The sessions ``links`` join, as :func:`solve_joint` groups them (its ``components``): one
    list per connected group, in ``names``' order, the first holding the first session."""
    return _placements(names, links)[1]


def solve_joint(maps: list[Map], links: list[Link], config: Config,
                initial: dict[str, NDArray[np.float64]] | None = None,
                on_note: Callable[[str], None] | None = None, select_loops: bool = True) -> JointSolution:
    """Build and solve the joint pose graph (module docstring) of ``maps`` with ``links``.

    ``initial``: each session's start poses in the common frame (a previous joint solution);
    default: the rigid placement of each session's dead reckoning by the pairs' transforms.
    ``on_note``: called with one line as each stage starts (progress for a person watching).
    ``select_loops`` False: only the Levenberg-Marquardt solve under the Cauchy kernel that GNC
    starts from, every loop counted as kept (no GNC, no final least squares): a map to test
    against, for loops that a later solve with selection judges again (the never-worse check's
    core graph, :mod:`~deformap.multisession.never_worse`).
    """
    def note(message: str) -> None:
        if on_note is not None:
            on_note(message)

    started = time.perf_counter()
    names = [m.name for m in maps]
    index = {n: k for k, n in enumerate(names)}
    offsets, total = {}, 0
    for m in maps:
        offsets[m.name] = total
        total += len(m)
    frames, components = _placements(names, links)
    if initial is None:
        initial_poses = {m.name: se2.compose(frames[m.name], m.poses) for m in maps}
    else:
        initial_poses = {m.name: np.asarray(initial[m.name], dtype=np.float64) for m in maps}

    graph = gtsam.NonlinearFactorGraph()
    prior_noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([PRIOR_SIGMA_XY_M, PRIOR_SIGMA_XY_M, PRIOR_SIGMA_THETA_RAD]))
    for component in components:
        first = component[0]
        x, y, th = initial_poses[first][0]
        graph.add(gtsam.PriorFactorPose2(offsets[first], gtsam.Pose2(x, y, th), prior_noise))
    for m in maps:
        add_odometry(graph, offsets[m.name], m.odometry, m.odometry_cov)
    known = graph.size()

    rows = [np.column_stack([np.full(len(link.loops), index[link.query]), link.loops[:, 0],
                             np.full(len(link.loops), index[link.reference]), link.loops[:, 1]])
            for link in links if len(link.loops)]
    loops = np.concatenate(rows).astype(np.int64) if rows else np.zeros((0, 4), dtype=np.int64)
    noise = loop_noise(config.loops)
    keys_a = np.array([offsets[names[s]] for s in loops[:, 0]], dtype=np.int64) + loops[:, 1] if len(loops) else loops[:, 1]
    keys_b = np.array([offsets[names[s]] for s in loops[:, 2]], dtype=np.int64) + loops[:, 3] if len(loops) else loops[:, 3]
    base, graph = graph, loop_graph(graph, keys_a, keys_b, noise)

    values = gtsam.Values()
    for m in maps:
        insert_poses(values, offsets[m.name], initial_poses[m.name])

    inlier = np.zeros(len(loops), dtype=bool)
    iterations = 0
    details: dict[str, object] = {"solver": config.merge.joint_solver}
    if len(loops) and not select_loops:
        note(f"joint solve: {total} poses, {len(loops)} loops; least squares under a Cauchy kernel")
        inlier = np.ones(len(loops), dtype=bool)
        values, iterations = _cauchy_start(base, keys_a, keys_b, noise, values)
        details["solver"] = "cauchy"
    elif len(loops):
        if config.merge.joint_solver == "cycle-gate":
            note(f"joint solve: {total} poses, {len(loops)} loops; pair cycles and residual gate")
            inlier, start_values, gate = _gate(maps, links, base, keys_a, keys_b, noise, values, config)
            details.update(gate)
        else:
            inlier, start_values = _gnc(base, graph, keys_a, keys_b, noise, values, known, config, note)
        note(f"joint solve: final least squares over the {int(inlier.sum())} kept loops")
        values, iterations = _final(base, keys_a, keys_b, noise, inlier, start_values)
        if config.merge.joint_solver == "cycle-gate":
            kept, values, rounds, more = _readmit(base, keys_a, keys_b, noise, inlier, values, config)
            inlier = np.zeros(len(loops), dtype=bool)
            inlier[kept] = True
            iterations += more
            details["readmit_rounds"] = rounds
    else:
        # No loops: the priors and the odometry alone; the dead reckoning is their optimum.
        pass
    all_poses = _all_poses(values)
    poses = {m.name: all_poses[offsets[m.name]:offsets[m.name] + len(m)].copy() for m in maps}
    # Each loop's squared whitened residual at the solution, through the one loop model.
    loop_chi2 = config.loops.whitened_sq(all_poses, all_poses, np.column_stack([keys_a, keys_b]))
    return JointSolution(poses=poses, initial=initial_poses, components=components, loops=loops, inlier=inlier,
                         offsets=offsets, seconds=time.perf_counter() - started, iterations=iterations,
                         loop_chi2=loop_chi2, details=details)


def _gnc(base: gtsam.NonlinearFactorGraph, graph: gtsam.NonlinearFactorGraph, keys_a: NDArray[np.int64],
         keys_b: NDArray[np.int64], noise: gtsam.noiseModel.Base, values: gtsam.Values, known: int, config: Config,
         note: Callable[[str], None]) -> tuple[NDArray[np.bool_], gtsam.Values]:
    """GNC-TLS after a Cauchy start (module docstring): which loops it keeps, and its solution."""
    values, _ = _cauchy_start(base, keys_a, keys_b, noise, values)
    inner = gtsam.LevenbergMarquardtParams()
    inner.setMaxIterations(GNC_INNER_ITERATIONS)
    params = gtsam.GncLMParams(inner)
    params.setLossType(gtsam.GncLossType.TLS)
    params.setKnownInliers(list(range(known)))
    # The attribute, not setMaxIterations(): that one prints a warning on every call.
    params.maxIterations = GNC_MAX_ITERATIONS
    params.setLambdaStep(GNC_MU_STEP)
    note(f"joint solve: GNC (truncated least squares) over {len(keys_a)} loops")
    gnc = gtsam.GncLMOptimizer(graph, values, params)
    gnc.setInlierCostThresholdsAtProbability(config.merge.probability)
    gnc_values = gnc.optimize()
    weights = np.asarray(gnc.getWeights(), dtype=np.float64)
    return weights[known:] > INLIER_WEIGHT, gnc_values


def _cauchy_start(base: gtsam.NonlinearFactorGraph, keys_a: NDArray[np.int64], keys_b: NDArray[np.int64],
                  noise: gtsam.noiseModel.Base, values: gtsam.Values) -> tuple[gtsam.Values, int]:
    """Levenberg-Marquardt (gtsam's defaults) over the odometry, the priors and every loop under a
    Cauchy kernel of scale ``CAUCHY_SCALE``: GNC's start. Its solution and iterations."""
    start = loop_graph(base, keys_a, keys_b, noise, cauchy_scale=CAUCHY_SCALE)
    optimizer = gtsam.LevenbergMarquardtOptimizer(start, values, gtsam.LevenbergMarquardtParams())
    return optimizer.optimize(), int(optimizer.iterations())


def _final(base: gtsam.NonlinearFactorGraph, keys_a: NDArray[np.int64], keys_b: NDArray[np.int64],
           noise: gtsam.noiseModel.Base, inlier: NDArray[np.bool_], start: gtsam.Values) -> tuple[gtsam.Values, int]:
    """The plain least-squares optimum over the kept loops from ``start``, and its LM iterations."""
    final = loop_graph(base, keys_a[inlier], keys_b[inlier], noise)
    lm = gtsam.LevenbergMarquardtParams()
    lm.setMaxIterations(FINAL_MAX_ITERATIONS)
    # Tight tolerances: the tail of a session past its last loop bends softly, and a solve
    # stopped at gtsam's default 1e-5 relative decrease leaves it decimetres short of the optimum.
    lm.setRelativeErrorTol(FINAL_ERROR_TOL)
    lm.setAbsoluteErrorTol(FINAL_ERROR_TOL)
    optimizer = gtsam.LevenbergMarquardtOptimizer(final, start, lm)
    return optimizer.optimize(), int(optimizer.iterations())


def _all_poses(values: gtsam.Values) -> NDArray[np.float64]:
    """(N, 3) every pose of the joint graph's values, by key."""
    return np.asarray(gtsam.utilities.extractPose2(values), dtype=np.float64)


def _loop_chi2(config: Config, values: gtsam.Values, keys_a: NDArray[np.int64],
               keys_b: NDArray[np.int64]) -> NDArray[np.float64]:
    """(L,) each loop's squared whitened residual under ``config.loops`` at ``values``."""
    poses = _all_poses(values)
    return config.loops.whitened_sq(poses, poses, np.column_stack([keys_a, keys_b]))


def _gate(maps: list[Map], links: list[Link], base: gtsam.NonlinearFactorGraph, keys_a: NDArray[np.int64],
          keys_b: NDArray[np.int64], noise: gtsam.noiseModel.Base, values: gtsam.Values,
          config: Config) -> tuple[NDArray[np.bool_], gtsam.Values, dict[str, object]]:
    """``cycle-gate``'s steps 2-4 (docs/solve.md) on the joint graph's loops.

    Step 1 (a loop against the odometry between its ends) needs both ends on one chain, so it is
    left out. Step 2: two loops of the same link whose query ends and reference ends are each
    within ``window`` poses close a cycle through both sessions' odometry, tested by
    :class:`deformap.consistency.PairTests` (the two-map test of the pair jobs) at the loop model;
    loops joined by passing cycles form clusters, never across links; a loop that agrees with
    none is left out of the start (a session's own revisits, query = reference, are tested as two
    independent chains: where the two stretches overlap, the shared odometry counts twice and
    the test is looser than the truth). Step 3: the variance factor of those cycles sets the Cauchy
    kernel's scale. Step 4: the residual gate, every solve from the start poses ``values``.
    """
    params = SolveParams()
    limit = bound(config.merge.probability)
    chains = {m.name: chain_covariance(m) for m in maps}
    with_loops = [link for link in links if len(link.loops)]
    offsets = np.cumsum([0] + [len(link.loops) for link in with_loops])
    firsts, seconds, cycles = [], [], []
    for link, off in zip(with_loops, offsets[:-1].tolist()):
        a, b = window_pairs(link.loops[:, 0], link.loops[:, 1], params.window)
        tests = PairTests(chains[link.query], chains[link.reference], link.loops, config)
        firsts.append(a + off)
        seconds.append(b + off)
        cycles.append(tests.mahalanobis_sq(a, b))
    n = int(offsets[-1])
    a, b, pair = (np.concatenate(x) for x in (firsts, seconds, cycles))
    ok = pair <= limit
    support = np.bincount(np.concatenate([a[ok], b[ok]]), minlength=n)
    _, cluster = connected_components(coo_matrix((np.ones(int(ok.sum())), (a[ok], b[ok])), shape=(n, n)),
                                      directed=False)
    scale = float(np.sqrt(variance_factor(pair)))

    def solve(chosen: NDArray[np.int64]) -> gtsam.Values:
        lm = gtsam.LevenbergMarquardtParams()
        lm.setMaxIterations(params.max_iterations)
        cauchy = loop_graph(base, keys_a[chosen], keys_b[chosen], noise, cauchy_scale=scale)
        return gtsam.LevenbergMarquardtOptimizer(cauchy, values, lm).optimize()

    gated = residual_gate(solve, lambda c, v: _loop_chi2(config, v, keys_a[c], keys_b[c]),
                          np.flatnonzero(support >= 1), cluster, limit, params.drop_fraction)
    inlier = np.zeros(n, dtype=bool)
    inlier[gated.chosen] = True
    start = gated.poses if gated.poses is not None else values
    return inlier, start, {"pair_tests": int(pair.size), "unsupported": int((support == 0).sum()),
                           "variance_factor": scale**2, "gate_rounds": gated.rounds,
                           "gate": {k: getattr(params, k) for k in ("window", "drop_fraction", "readmit_rounds",
                                                                    "max_iterations")}}


def _readmit(base: gtsam.NonlinearFactorGraph, keys_a: NDArray[np.int64], keys_b: NDArray[np.int64],
             noise: gtsam.noiseModel.Base, inlier: NDArray[np.bool_], values: gtsam.Values,
             config: Config) -> tuple[NDArray[np.int64], gtsam.Values, int, int]:
    """``cycle-gate``'s step 5 on the joint graph: every loop within the bound at the solution is
    kept and the graph solved again (each solve the tight final least squares)."""
    iterations = [0]

    def solve(chosen: NDArray[np.int64], start: gtsam.Values) -> gtsam.Values:
        mask = np.zeros(len(keys_a), dtype=bool)
        mask[chosen] = True
        out, its = _final(base, keys_a, keys_b, noise, mask, start)
        iterations[0] += its
        return out

    chosen, values, rounds = readmit(solve, lambda v: _loop_chi2(config, v, keys_a, keys_b),
                                     np.ones(len(keys_a), dtype=bool), np.flatnonzero(inlier), values,
                                     bound(config.merge.probability), SolveParams().readmit_rounds)
    return chosen, values, rounds, iterations[0]
