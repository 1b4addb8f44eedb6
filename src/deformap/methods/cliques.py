"""Maximum cliques of a consistency graph (for PCM, :mod:`deformap.methods.pcm`), exact within a
work cap, with a greedy heuristic when the cap is hit.

Why networkx: it is well kept, pure Python (no build step on any platform), already a default
dependency, and its Bron–Kerbosch enumeration with Tomita pivoting (``networkx.find_cliques``) is
exact and is a generator, so the search can stop between two maximal cliques
(``max_weight_clique`` is exact too but cannot be interrupted). The cap counts maximal cliques
enumerated, not seconds: a wall-clock cap made results depend on the machine's load (the same
task gave other hypotheses in a thread pool than inline), and results must be reproducible. Three things keep the exact
search small: a greedy clique gives a lower bound ``w``; only the ``w``-core (vertices of degree
at least ``w``) can hold a larger clique, so the search runs there; when that core has at most
``w`` vertices the greedy clique is already maximum. Among maximal cliques of equal size the one
with the smallest summed weight (the descriptor distances) wins, then the earlier found.

Nearly complete graphs (a pose graph's pair cycles through long, loose odometry pass almost every
pair: M3500's 2,124 loops gave 99.994% of the pairs) are where Bron–Kerbosch is slowest (its pivot
choice scans every candidate's neighbours at each step; 5,000 maximal cliques took 100 s of CPU
and did not finish) and where the answer is simplest. So the search first splits the graph by the
connected components of its *complement*: vertices in two different components are all adjacent
to each other, so a maximum clique is the union of a maximum clique of each component (sizes and
weights add), and a vertex adjacent to every other one is a component of its own, in every
maximum clique. Each component is searched as above, the components sharing the budget.
"""

from __future__ import annotations

from dataclasses import dataclass

import networkx as nx
import numpy as np
from numpy.typing import NDArray

GREEDY_STARTS = 20
"""Start vertices (highest degree first) tried by the greedy heuristic."""
EXACT_MAX_EDGES = 5_000_000
"""Edges of a core beyond which the exact search is not started and the greedy clique stands
(``exact=False``), as when the enumeration budget runs out: networkx holds each edge in two
dictionaries (about 0.4 kB), so 5 million edges are about 2 GB per worker. The densest graph the
search was built for (M3500's 2,124 loops, 2.25 million pairs) stays under it; a session's
26,000 revisit candidates (PCM on a merge's self pair) would need tens of GB."""


@dataclass(frozen=True)
class Clique:
    """A clique of the consistency graph.

    Attributes:
        vertices: (k,) int64 vertex indices, ascending.
        exact: True when it is a maximum clique of the graph searched (the search finished);
            False when the work cap was hit and it is the best of the greedy heuristic and the
            cliques enumerated so far.
        enumerated: maximal cliques the exact search enumerated (its work).
    """

    vertices: NDArray[np.int64]
    exact: bool
    enumerated: int = 0


def _k_core(adjacency: NDArray[np.bool_], active: NDArray[np.bool_], k: int) -> NDArray[np.bool_]:
    """The vertices of the k-core of the subgraph on ``active`` (peeled until every degree >= k)."""
    core = active.copy()
    while True:
        degree = adjacency[:, core].sum(axis=1) - 1  # the diagonal is True: no self-count
        drop = core & (degree < k)
        if not drop.any():
            return core
        core &= ~drop


def greedy_clique(adjacency: NDArray[np.bool_], active: NDArray[np.bool_], weights: NDArray[np.float64]) -> NDArray[np.int64]:
    """A maximal clique by greedy growth: from each of the :data:`GREEDY_STARTS` highest-degree
    active vertices, add vertices in decreasing degree order while they are adjacent to all
    members; the largest (then lightest) result. ``adjacency`` has a True diagonal."""
    idx = np.flatnonzero(active)
    if idx.size == 0:
        return np.zeros(0, dtype=np.int64)
    degree = adjacency[np.ix_(idx, idx)].sum(axis=1)
    order = idx[np.lexsort((weights[idx], -degree))]
    best: NDArray[np.int64] = order[:1]
    for start in order[:GREEDY_STARTS]:
        allowed = adjacency[start] & active
        members = []
        for v in order:
            if allowed[v]:
                members.append(v)
                allowed &= adjacency[v]
        clique = np.array(sorted(members), dtype=np.int64)
        if (clique.size, -weights[clique].sum()) > (best.size, -weights[best].sum()):
            best = clique
    return np.sort(best)


def complement_components(adjacency: NDArray[np.bool_], idx: NDArray[np.int64]) -> tuple[int, NDArray[np.int64]]:
    """The connected components of the *complement* of the subgraph of ``adjacency`` (n×n bool,
    True diagonal) on the vertices ``idx``: their number and each vertex's component (labels in
    the order of each component's first vertex in ``idx``, as scipy's ``connected_components``
    numbers them). A search over the complement's rows, never the complement itself: a sparse
    consistency graph has a dense complement (26,000 revisit candidates of one session: 585
    million edges, more memory than a worker has); memory O(n), time O(n·|idx|)."""
    n = adjacency.shape[0]
    position = np.full(n, -1, dtype=np.int64)
    position[idx] = np.arange(idx.size)
    unvisited = np.zeros(n, dtype=bool)
    unvisited[idx] = True
    part = np.full(idx.size, -1, dtype=np.int64)
    count = 0
    for start in idx.tolist():
        if not unvisited[start]:
            continue
        unvisited[start] = False
        part[position[start]] = count
        frontier = [start]
        while frontier:
            vertex = frontier.pop()
            new = np.flatnonzero(unvisited & ~adjacency[vertex])
            if new.size:
                unvisited[new] = False
                part[position[new]] = count
                frontier.extend(new.tolist())
        count += 1
    return count, part


def maximum_clique(adjacency: NDArray[np.bool_], active: NDArray[np.bool_], weights: NDArray[np.float64],
                   budget: int | None = None) -> Clique:
    """A maximum clique of the subgraph of ``adjacency`` (n×n bool, True diagonal) on ``active``.

    Args:
        weights: (n,) tie-break among cliques of equal size: the smallest sum wins.
        budget: maximal cliques the exact search may enumerate (None: no cap), over all the
            components of the complement (module docstring) together; when it would enumerate
            more, each component it stops in keeps its best clique so far (at least the greedy one) and
            the result is flagged ``exact=False``.
    """
    idx = np.flatnonzero(active)
    if idx.size == 0:
        return Clique(np.zeros(0, dtype=np.int64), exact=True)
    count, part = complement_components(adjacency, idx)
    if count == 1:
        return _search(adjacency, active, weights, budget)
    members: list[NDArray[np.int64]] = []
    exact, enumerated = True, 0
    sizes = np.bincount(part, minlength=count)
    members.append(idx[sizes[part] == 1])  # adjacent to every other vertex: in every maximum clique
    for c in np.flatnonzero(sizes > 1):
        inside = np.zeros_like(active)
        inside[idx[part == c]] = True
        found = _search(adjacency, inside, weights, None if budget is None else max(0, budget - enumerated))
        members.append(found.vertices)
        exact &= found.exact
        enumerated += found.enumerated
    return Clique(np.sort(np.concatenate(members)), exact=exact, enumerated=enumerated)


def _search(adjacency: NDArray[np.bool_], active: NDArray[np.bool_], weights: NDArray[np.float64],
            budget: int | None) -> Clique:
    """:func:`maximum_clique` of one subgraph: the greedy bound, its core, Bron–Kerbosch within ``budget``."""
    best = greedy_clique(adjacency, active, weights)
    if best.size == 0:
        return Clique(best, exact=True)
    core = _k_core(adjacency, active, best.size)  # a larger clique's vertices have degree >= best.size
    idx = np.flatnonzero(core)
    if idx.size <= best.size:
        return Clique(best, exact=True)
    sub = adjacency[np.ix_(idx, idx)]
    if (int(np.count_nonzero(sub)) - idx.size) // 2 > EXACT_MAX_EDGES:
        return Clique(best, exact=False)
    rows, cols = np.nonzero(np.triu(sub, k=1))
    graph = nx.Graph()
    graph.add_nodes_from(range(idx.size))
    graph.add_edges_from(zip(rows.tolist(), cols.tolist()))  # no edge attributes: half the build time
    key = (best.size, -weights[best].sum())
    enumerated = 0
    for found in nx.find_cliques(graph):
        if budget is not None and enumerated >= budget:
            return Clique(best, exact=False, enumerated=enumerated)
        enumerated += 1
        if len(found) >= best.size:
            clique = np.sort(idx[np.asarray(found, dtype=np.int64)])
            candidate = (clique.size, -weights[clique].sum())
            if candidate > key:
                best, key = clique, candidate
    return Clique(best, exact=True, enumerated=enumerated)


def peeled_cliques(adjacency: NDArray[np.bool_], weights: NDArray[np.float64], count: int,
                   budget: int) -> list[Clique]:
    """Up to ``count`` vertex-disjoint cliques: the maximum clique, then the maximum clique of the
    graph without its vertices, and so on (each is a distinct answer, not a near-copy of the
    first). The exact searches share ``budget`` enumerated maximal cliques; once it is spent,
    each remaining clique is the greedy one (``exact=False``)."""
    n = adjacency.shape[0]
    active = np.ones(n, dtype=bool)
    left = budget
    out: list[Clique] = []
    while len(out) < count and active.any():
        if left <= 0:
            clique = Clique(greedy_clique(adjacency, active, weights), exact=False)
        else:
            clique = maximum_clique(adjacency, active, weights, left)
            left -= clique.enumerated
        out.append(clique)
        active[clique.vertices] = False
    return out
