"""The joint pose graph of all sessions, solved robustly with gtsam's graduated non-convexity.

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
that slipped through the acceptance test loses its loops instead of bending the map. GNC starts
from a Levenberg-Marquardt solve with a Cauchy kernel on the loops, and each of its rounds runs
at most ``GNC_INNER_ITERATIONS`` LM iterations: with gtsam's defaults (from the rigid placement,
100 LM iterations per round) the 4-session world's graph took 270-400 s, this way about 30 s
(2 shared cores), with the same loops kept. The final poses are a plain Levenberg-Marquardt
solve of the odometry, the priors and the loops GNC kept, from GNC's solution: exactly the
least-squares optimum of the graph that the g2o export holds.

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

from deformap.geometry import se2
from deformap.config import Config
from deformap.maps import Map
from deformap.loopmodel import INLIER_WEIGHT
from deformap.posegraph import PRIOR_SIGMA_THETA_RAD, PRIOR_SIGMA_XY_M, _odometry_noise_models, loop_graph, loop_noise

GNC_MAX_ITERATIONS = 100
"""Cap on GNC's outer iterations (each runs one Levenberg-Marquardt solve)."""
GNC_INNER_ITERATIONS = 5
"""Levenberg-Marquardt iterations per GNC round (see the module docstring)."""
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


def solve_joint(maps: list[Map], links: list[Link], config: Config,
                initial: dict[str, NDArray[np.float64]] | None = None,
                on_note: Callable[[str], None] | None = None) -> JointSolution:
    """Build and solve the joint pose graph (module docstring) of ``maps`` with ``links``.

    ``initial``: each session's start poses in the common frame (a previous joint solution);
    default: the rigid placement of each session's dead reckoning by the pairs' transforms.
    ``on_note``: called with one line as each stage starts (progress for a person watching).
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
    between, pose2 = gtsam.BetweenFactorPose2, gtsam.Pose2
    for m in maps:
        off = offsets[m.name]
        for i, ((dx, dy, dth), model) in enumerate(zip(m.odometry.tolist(), _odometry_noise_models(m.odometry_cov))):
            graph.add(between(off + i, off + i + 1, pose2(dx, dy, dth), model))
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
        off = offsets[m.name]
        for i, (x, y, th) in enumerate(initial_poses[m.name].tolist()):
            values.insert(off + i, pose2(x, y, th))

    inlier = np.zeros(len(loops), dtype=bool)
    iterations = 0
    if len(loops):
        note(f"joint solve: {total} poses, {len(loops)} loops; Cauchy start")
        start = loop_graph(base, keys_a, keys_b, noise, cauchy_scale=CAUCHY_SCALE)
        values = gtsam.LevenbergMarquardtOptimizer(start, values, gtsam.LevenbergMarquardtParams()).optimize()
        inner = gtsam.LevenbergMarquardtParams()
        inner.setMaxIterations(GNC_INNER_ITERATIONS)
        params = gtsam.GncLMParams(inner)
        params.setLossType(gtsam.GncLossType.TLS)
        params.setKnownInliers(list(range(known)))
        # The attribute, not setMaxIterations(): that one prints a warning on every call.
        params.maxIterations = GNC_MAX_ITERATIONS
        note(f"joint solve: GNC (truncated least squares) over {len(loops)} loops")
        gnc = gtsam.GncLMOptimizer(graph, values, params)
        gnc.setInlierCostThresholdsAtProbability(config.merge.probability)
        gnc_values = gnc.optimize()
        weights = np.asarray(gnc.getWeights(), dtype=np.float64)
        inlier = weights[known:] > INLIER_WEIGHT
        final = loop_graph(base, keys_a[inlier], keys_b[inlier], noise)
        lm = gtsam.LevenbergMarquardtParams()
        lm.setMaxIterations(FINAL_MAX_ITERATIONS)
        # Tight tolerances: the tail of a session past its last loop bends softly, and a solve
        # stopped at gtsam's default 1e-5 relative decrease leaves it decimetres short of the optimum.
        lm.setRelativeErrorTol(FINAL_ERROR_TOL)
        lm.setAbsoluteErrorTol(FINAL_ERROR_TOL)
        note(f"joint solve: final least squares over the {int(inlier.sum())} kept loops")
        optimizer = gtsam.LevenbergMarquardtOptimizer(final, gnc_values, lm)
        values = optimizer.optimize()
        iterations = int(optimizer.iterations())
    else:
        # No loops: the priors and the odometry alone; the dead reckoning is their optimum.
        pass
    all_poses = np.asarray(gtsam.utilities.extractPose2(values), dtype=np.float64)
    poses = {m.name: all_poses[offsets[m.name]:offsets[m.name] + len(m)].copy() for m in maps}
    # Each loop's squared whitened residual at the solution, through the one loop model.
    loop_chi2 = config.loops.whitened_sq(all_poses, all_poses, np.column_stack([keys_a, keys_b]))
    return JointSolution(poses=poses, initial=initial_poses, components=components, loops=loops, inlier=inlier,
                         offsets=offsets, seconds=time.perf_counter() - started, iterations=iterations,
                         loop_chi2=loop_chi2)
