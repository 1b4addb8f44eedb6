"""The residual gate of ``cycle-gate`` (steps 3-5 of :func:`deformap.posegraph2d.methods.cycle_gate`),
written once for any pose graph whose loops come in clusters: the 2-D graphs of ``deformap solve``
and the merge's joint graph (:mod:`deformap.multisession.joint`).

The graph itself stays with the caller, behind two functions: ``solve(chosen, start)`` returns the
poses that the odometry, the gauge and the loops ``chosen`` give (by whatever solver the caller
uses), and ``chi2(poses)`` the (L,) squared whitened residual of every candidate loop at those
poses. Everything here is index arithmetic on numpy arrays; nothing solves or reads a file.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray
from scipy.stats import chi2

from deformap.posegraph2d.cycles import CYCLE_DOF

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]
Poses = TypeVar("Poses")
VARIANCE_FLOOR = 1e-4
"""Smallest variance factor :func:`variance_factor` returns (a hundredth of the file's standard deviation)."""


def variance_factor(pair_chi2: FloatArray) -> float:
    """The a-posteriori variance factor (dimensionless) of the information matrices, estimated from
    the short pair cycles: their median squared norm over the median of χ²(3), capped at 1.

    Short cycles are mostly of two true loops, whose squared norms follow the variance factor times
    χ²(3); the median ignores the rest. Capped at 1: it only ever tightens a kernel the file's
    information made too loose (Olson's M3500 gives about 0.02: its information is that of a
    standard deviation seven times the true one). At least :data:`VARIANCE_FLOOR` (noise-free
    cycles would give 0)."""
    if pair_chi2.size == 0:
        return 1.0
    return float(np.clip(np.median(pair_chi2) / chi2.ppf(0.5, CYCLE_DOF), VARIANCE_FLOOR, 1.0))


@dataclass(frozen=True, eq=False)
class Gated:
    """What the gate kept: ``chosen`` (indices into the candidate loops, ascending), the poses of
    the last solve (None when nothing was solved) and the rounds it took."""

    chosen: IntArray
    poses: object
    rounds: int


def residual_gate(solve: Callable[[IntArray], Poses], chi2_of: Callable[[IntArray, Poses], FloatArray],
                  chosen: IntArray, cluster: IntArray, limit: float, drop_fraction: float) -> Gated:
    """Step 4 of ``cycle-gate``: solve with the loops ``chosen``; while any of them has a squared
    residual above ``limit``, drop the failing loops of every cluster that holds a loop at least
    ``drop_fraction`` of the worst one's, and solve again.

    Args:
        solve: ``solve(chosen)``: poses of the graph with those loops (the caller's robust solve,
            from the same start every round, so a bent map does not carry over).
        chi2_of: ``chi2_of(chosen, poses)``: (k,) squared residuals of the loops ``chosen``.
        chosen: the loops to start with; cluster: (L,) each candidate loop's cluster id.
    """
    chosen = np.asarray(chosen, dtype=np.int64)
    poses = None
    rounds = 0
    while chosen.size:
        poses = solve(chosen)
        rounds += 1
        residual = chi2_of(chosen, poses)
        worst = float(residual.max())
        if worst <= limit:
            break
        bad_clusters = np.unique(cluster[chosen][residual >= max(limit, drop_fraction * worst)])
        chosen = chosen[~((residual > limit) & np.isin(cluster[chosen], bad_clusters))]
    return Gated(chosen, poses, rounds)


def readmit(solve: Callable[[IntArray, Poses], Poses], chi2_all: Callable[[Poses], FloatArray],
            allowed: NDArray[np.bool_], chosen: IntArray, poses: Poses, limit: float,
            rounds: int) -> tuple[IntArray, Poses, int]:
    """Step 5 of ``cycle-gate``: up to ``rounds`` times, keep every ``allowed`` loop whose squared
    residual at ``poses`` is within ``limit`` and solve again from ``poses`` (``solve(chosen,
    start)``); stops when the set no longer changes. Returns the loops, the poses and the rounds run."""
    done = 0
    for _ in range(rounds):
        now = np.flatnonzero(allowed & (chi2_all(poses) <= limit))
        if np.array_equal(now, chosen):
            break
        chosen = now
        done += 1
        poses = solve(chosen, poses)
    return chosen, poses, done
