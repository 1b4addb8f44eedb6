"""False loops added on purpose, following the protocol of Sünderhauf and Protzel's switchable
constraints (IROS 2012; Vertigo's datasets): written from its description, not from its script.

Three kinds, each drawn with a numpy ``Generator`` from one seed:

- ``random``: both ends uniform over the vertices (at least two ids apart, so never odometry);
- ``local``: the first end uniform, the second within ``LOCAL_SPAN`` poses of it (either side);
- ``grouped``: groups of ``GROUP_SIZE`` loops ``(i + k, j + k)``, ``k = 0..GROUP_SIZE-1``, from one
  random pair ``(i, j)``, mutually consistent by construction: the k-th measurement is the first
  one carried along the odometry, ``z_k = D(i, i+k)⁻¹ ⊕ z_0 ⊕ D(j, j+k)`` (``D`` the odometry's
  composed steps), so every cycle through two of them closes exactly.

A false loop looks like a true one: its measurement (``z_0`` for a group) and information are
those of a true loop of the graph drawn at random (a graph without loops uses its odometry edges).
False loops are appended after the graph's own loops; ``is_false`` labels them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from deformap.geometry import se2
from deformap.posegraph2d.graph import Edges, PoseGraph2D

KINDS = ("random", "local", "grouped")
LOCAL_SPAN = 20
"""``local``: the second end lies within this many poses of the first."""
GROUP_SIZE = 10
"""``grouped``: loops per group of mutually consistent false loops."""


@dataclass(frozen=True, eq=False)
class SpoiledGraph:
    """A graph with false loops appended.

    Attributes:
        graph: the pose graph; its loops are the original ones, then the false ones.
        is_false: (L,) True for the appended loops.
        kind, count, seed: how they were made.
    """

    graph: PoseGraph2D
    is_false: NDArray[np.bool_]
    kind: str
    count: int
    seed: int


def _pairs(kind: str, count: int, n: int, rng: np.random.Generator) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    if kind == "random":
        i = rng.integers(0, n, size=count)
        gap = rng.integers(2, n - 2, size=count)  # j = i + gap (mod n): never i, i +- 1
        return i, (i + gap) % n
    # local: an offset of 2..LOCAL_SPAN either side, reflected into the graph at its ends
    i = rng.integers(0, n, size=count)
    offset = rng.integers(2, LOCAL_SPAN + 1, size=count) * rng.choice([-1, 1], size=count)
    j = i + offset
    j = np.where((j < 0) | (j >= n), i - offset, j)
    return i, j


def add_false_loops(graph: PoseGraph2D, kind: str, count: int, seed: int) -> SpoiledGraph:
    """``graph`` with ``count`` false loops of ``kind`` (``random``, ``local`` or ``grouped``;
    a grouped count is rounded down to whole groups of :data:`GROUP_SIZE`)."""
    if kind not in KINDS:
        raise ValueError(f"kind: expected one of {', '.join(KINDS)}, got {kind!r}")
    n = len(graph)
    if n < 2 * GROUP_SIZE + 4:
        raise ValueError(f"graph: {n} poses are too few for false loops")
    rng = np.random.default_rng(seed)
    pool = graph.loops if len(graph.loops) else graph.odometry
    if kind == "grouped":
        groups = count // GROUP_SIZE
        i0 = rng.integers(0, n - GROUP_SIZE, size=groups)
        j0 = rng.integers(0, n - GROUP_SIZE, size=groups)
        clash = np.abs(i0 - j0) < 2 * GROUP_SIZE  # keep the group's ends apart: loops, not odometry
        while clash.any():
            j0[clash] = rng.integers(0, n - GROUP_SIZE, size=int(clash.sum()))
            clash = np.abs(i0 - j0) < 2 * GROUP_SIZE
        pick = rng.integers(0, len(pool), size=groups)
        steps, _ = graph.chain_steps()
        dead = se2.integrate(steps)
        k = np.tile(np.arange(GROUP_SIZE), groups)
        gi, gj = np.repeat(i0, GROUP_SIZE) + k, np.repeat(j0, GROUP_SIZE) + k
        z0 = np.repeat(pool.measurement[pick], GROUP_SIZE, axis=0)
        d_i = se2.between(dead[np.repeat(i0, GROUP_SIZE)], dead[gi])
        d_j = se2.between(dead[np.repeat(j0, GROUP_SIZE)], dead[gj])
        meas = se2.compose(se2.compose(se2.inverse(d_i), z0), d_j)
        info = np.repeat(pool.information[pick], GROUP_SIZE, axis=0)
        i, j = gi, gj
    else:
        i, j = _pairs(kind, count, n, rng)
        pick = rng.integers(0, len(pool), size=count)
        meas, info = pool.measurement[pick], pool.information[pick]
    false = Edges(np.asarray(i, dtype=np.int64), np.asarray(j, dtype=np.int64), np.asarray(meas, dtype=np.float64),
                  np.asarray(info, dtype=np.float64), np.zeros(len(i), dtype=np.int64))
    loops = Edges.concatenate([graph.loops, false])
    is_false = np.concatenate([np.zeros(len(graph.loops), dtype=bool), np.ones(len(false), dtype=bool)])
    return SpoiledGraph(graph.with_loops(loops), is_false, kind, int(len(false)), int(seed))
