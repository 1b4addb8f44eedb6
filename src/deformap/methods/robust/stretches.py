"""Stretches of loops: the streets two sessions drove, one claim each (issue 23, docs/robust.md).

A hypothesis's loops come in stretches: loops chained by neighbours within ``gap_m`` metres of
each other in the travel of both sessions, one street driven by both. The main stretch is the one
spanning most of the query's travel; every other stretch is a separate claim that two places are
one, which a look-alike place makes over a few metres with dozens of loops. The pair tests of a
clique take its loops one pair at a time from the rigid odometry; here the stretch is tested as
**one** measurement against the map the main stretch alone makes: the relative pose of its middle
loop's two poses in that map, ``e = Log(x_q⁻¹ x_r)``, against its covariance there (the graph's
linearised information, inverted for those two poses: the odometry's drift from the nearest ties)
plus the loop noise, within the chi-square bound. The matcher
(:meth:`deformap.methods.robust.method._Task.standing_stretches`) and the merge
(:mod:`deformap.multisession.never_worse`, on the joint map of every link's main stretch) run the
same test.

Travel distances are metres along each session's own dead reckoning; poses (x m, y m, θ rad) in
the common frame; keys and indices 0-based.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from deformap.geometry import se2
from deformap.loopmodel import LoopModel

GAUGE_SIGMA = 1.0
"""Sigma (metres, radians) of the gauge prior on each component's first pose in the graph whose
information :func:`information_factors` inverts: a relative pose's covariance does not depend on
it (a rigid motion of a whole component leaves every relative pose unchanged), and a unit prior
keeps the system well conditioned."""
STRETCH_BLOCK = 8
"""Pairs whose covariances one sparse solve computes: its dense right-hand side holds 6 columns
of 3 rows per pose for each (about 46 MB for 8 pairs on a 40,000-pose graph)."""


def stretch_labels(query_travel: NDArray[np.float64], reference_travel: NDArray[np.float64],
                   gap_m: float) -> NDArray[np.int64]:
    """(k,) the stretch of each of k loops given the travel (m) of its query and reference pose
    (module docstring). Label 0 is the main stretch, the one spanning most of the query's travel;
    the others are numbered by their first query pose.

    >>> import numpy as np
    >>> stretch_labels(np.array([0.0, 10, 20, 300, 305]), np.array([0.0, 10, 20, 40, 45]), 20.0).tolist()
    [0, 0, 0, 1, 1]
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    tq = np.asarray(query_travel, dtype=np.float64).reshape(-1)
    tr = np.asarray(reference_travel, dtype=np.float64).reshape(-1)
    if tq.size == 0:
        return np.zeros(0, dtype=np.int64)
    near = (np.abs(tq[:, None] - tq[None, :]) <= gap_m) & (np.abs(tr[:, None] - tr[None, :]) <= gap_m)
    count, labels = connected_components(csr_matrix(near), directed=False)
    low = np.full(count, np.inf)
    high = np.full(count, -np.inf)
    np.minimum.at(low, labels, tq)
    np.maximum.at(high, labels, tq)
    main = int(np.argmax(high - low))
    others = [k for k in np.argsort(low, kind="stable").tolist() if k != main]
    relabel = np.empty(count, dtype=np.int64)
    relabel[main] = 0
    relabel[others] = np.arange(1, count)
    return relabel[labels]


@dataclass(frozen=True)
class Chain:
    """One session's odometry in a pose graph whose information :func:`information_factors` factors.

    Attributes:
        odometry: (N - 1, 3) relative poses between consecutive poses (x m, y m, θ rad, each in
            the earlier pose's frame).
        odometry_cov: (N - 1, 3, 3) their covariances (m², rad²).
        first_key: the key of the session's first pose; its poses are keys first_key .. + N - 1.
    """

    odometry: NDArray[np.float64]
    odometry_cov: NDArray[np.float64]
    first_key: int


def odometry_graph(chains: list[Chain], gauge_keys: list[int]) -> Any:
    """The gtsam factor graph of every chain's odometry and a :data:`GAUGE_SIGMA` prior on each of
    ``gauge_keys`` (one per linked component): the part of :func:`information_factors`'s graph
    that does not change between tests, built once. The priors' means are the identity: a prior's
    mean does not enter a relative pose's covariance."""
    import gtsam

    from deformap.posegraph import add_odometry

    graph = gtsam.NonlinearFactorGraph()
    gauge = gtsam.noiseModel.Isotropic.Sigma(3, GAUGE_SIGMA)
    for key in gauge_keys:
        graph.add(gtsam.PriorFactorPose2(int(key), gtsam.Pose2(), gauge))
    for c in chains:
        add_odometry(graph, c.first_key, c.odometry, c.odometry_cov)
    return graph


def information_factors(base: Any, poses: NDArray[np.float64], loops: NDArray[np.int64], loop_model: LoopModel
                        ) -> Any:
    """The sparse LU factors of a pose graph's information matrix at ``poses`` ((M, 3), every pose
    by key, the common frame): ``base`` (:func:`odometry_graph`) and an identity loop factor under
    ``loop_model`` per row (key a, key b) of ``loops``, linearised by gtsam; three columns per pose
    in key order."""
    import gtsam
    import scipy.sparse as sparse
    from scipy.sparse.linalg import splu

    from deformap.posegraph import insert_poses, loop_graph, loop_noise

    loops = np.asarray(loops, dtype=np.int64).reshape(-1, 2)
    graph = loop_graph(base, loops[:, 0], loops[:, 1], loop_noise(loop_model))
    values = insert_poses(gtsam.Values(), 0, np.asarray(poses, dtype=np.float64))
    rows, cols, vals = graph.linearize(values).sparseJacobian_()  # 1-based; the last column is the right-hand side
    rows, cols = rows.astype(np.int64) - 1, cols.astype(np.int64) - 1
    size = 3 * len(poses)
    inside = cols < size
    jacobian = sparse.csc_matrix((vals[inside], (rows[inside], cols[inside])), shape=(int(rows.max()) + 1, size))
    return splu((jacobian.T @ jacobian).tocsc(), permc_spec="COLAMD")


def relative_pose_tests(factors: Any, poses: NDArray[np.float64], pairs: NDArray[np.int64], loop_model: LoopModel
                        ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Each pair of keys (a, b) of ``pairs`` as one loop measurement against the graph factored in
    ``factors`` (:func:`information_factors` at ``poses``): the relative pose
    ``e = Log(x_a⁻¹ x_b)`` of the two poses (``poses``: every pose by key, (M, 3), common frame)
    against its covariance in the graph plus ``loop_model``'s. Returns per pair the squared
    Mahalanobis norm ``eᵀ Σ⁻¹ e`` (dimensionless), the gap ``|e_xy|`` (m) and the position
    standard deviation (m, the square root of the trace of Σ's position block)."""
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    size = 3 * len(poses)
    chi2, gap, sigma = (np.zeros(len(pairs)) for _ in range(3))
    loop_cov = loop_model.covariance()
    for start in range(0, len(pairs), STRETCH_BLOCK):
        block = pairs[start:start + STRETCH_BLOCK]
        rhs = np.zeros((size, 6 * len(block)))
        for b, (ka, kb) in enumerate(block.tolist()):
            rhs[3 * ka:3 * ka + 3, 6 * b:6 * b + 3] = np.eye(3)
            rhs[3 * kb:3 * kb + 3, 6 * b + 3:6 * b + 6] = np.eye(3)
        solved = factors.solve(rhs)
        for b, (ka, kb) in enumerate(block.tolist()):
            rows = np.r_[3 * ka:3 * ka + 3, 3 * kb:3 * kb + 3]
            joint_cov = solved[rows, 6 * b:6 * b + 6]
            relative = se2.between(poses[ka], poses[kb])
            e = se2.logmap(relative)
            # Log(x_a⁻¹ x_b) under right perturbations of both: d e ≈ -Ad(T⁻¹) ξ_a + ξ_b.
            jac = np.hstack([-se2.adjoint(se2.inverse(relative)), np.eye(3)])
            cov = jac @ joint_cov @ jac.T + loop_cov
            k = start + b
            chi2[k] = float(e @ np.linalg.solve(cov, e))
            gap[k] = float(np.hypot(e[0], e[1]))
            sigma[k] = float(np.sqrt(cov[0, 0] + cov[1, 1]))
    return chi2, gap, sigma


def middle_loop(loops: NDArray[np.int64], query_travel: NDArray[np.float64]) -> NDArray[np.int64]:
    """(2,) the middle loop of one stretch's (k, 2) ``loops`` by the query's travel (``query_travel``:
    metres per query pose): the pair a stretch is tested by."""
    return loops[np.argsort(query_travel[loops[:, 0]], kind="stable")[len(loops) // 2]]


def middle_loops(loops: NDArray[np.int64], labels: NDArray[np.int64], query_travel: NDArray[np.float64]
                 ) -> NDArray[np.int64]:
    """(S, 2) :func:`middle_loop` of each stretch 1 .. S of ``labels``."""
    out = [middle_loop(loops[labels == k], query_travel) for k in range(1, int(labels.max()) + 1 if labels.size else 1)]
    return np.asarray(out, dtype=np.int64).reshape(-1, 2)
