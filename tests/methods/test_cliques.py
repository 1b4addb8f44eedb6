"""Maximum cliques of small hand-made consistency graphs (deformap.methods.cliques)."""

from __future__ import annotations

import numpy as np
import pytest

from deformap.methods.cliques import greedy_clique, maximum_clique, peeled_cliques


def _graph(n: int, edges: list[tuple[int, int]]) -> np.ndarray:
    a = np.eye(n, dtype=bool)
    for i, j in edges:
        a[i, j] = a[j, i] = True
    return a


# 0-1-2-3 is a 4-clique; 4-5-6 a triangle; 3-4 and 2-5 tie the two; 7 is alone.
EDGES = [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3), (4, 5), (4, 6), (5, 6), (3, 4), (2, 5)]


def test_maximum_clique_of_a_hand_made_graph() -> None:
    a = _graph(8, EDGES)
    clique = maximum_clique(a, np.ones(8, dtype=bool), np.zeros(8), budget=None)
    assert clique.exact
    assert clique.vertices.tolist() == [0, 1, 2, 3]


def test_peeling_gives_disjoint_cliques_largest_first() -> None:
    a = _graph(8, EDGES)
    cliques = peeled_cliques(a, np.zeros(8), count=10, budget=10_000)
    assert [c.vertices.tolist() for c in cliques] == [[0, 1, 2, 3], [4, 5, 6], [7]]
    assert all(c.exact for c in cliques)
    assert len(peeled_cliques(a, np.zeros(8), count=2, budget=10_000)) == 2


def test_equal_sizes_go_to_the_lighter_clique() -> None:
    # Two triangles sharing nothing: the one with the smaller summed weight (descriptor distance) wins.
    a = _graph(6, [(0, 1), (0, 2), (1, 2), (3, 4), (3, 5), (4, 5)])
    w = np.array([5.0, 5.0, 5.0, 1.0, 1.0, 1.0])
    assert maximum_clique(a, np.ones(6, dtype=bool), w).vertices.tolist() == [3, 4, 5]
    assert greedy_clique(a, np.ones(6, dtype=bool), w).tolist() == [3, 4, 5]


def test_exact_search_beats_a_fooled_greedy() -> None:
    # Vertex 0 has the highest degree but lies in no 4-clique: greedy from it finds a triangle;
    # {4, 5, 6, 7} is the maximum clique.
    edges = [(0, 1), (0, 2), (0, 3), (0, 4), (0, 5), (1, 2), (4, 5), (4, 6), (4, 7), (5, 6), (5, 7), (6, 7)]
    a = _graph(8, edges)
    clique = maximum_clique(a, np.ones(8, dtype=bool), np.zeros(8))
    assert clique.exact and clique.vertices.tolist() == [4, 5, 6, 7]


def test_work_cap_flags_the_heuristic() -> None:
    a = _graph(8, EDGES)
    cliques = peeled_cliques(a, np.zeros(8), count=3, budget=0)
    assert not any(c.exact for c in cliques)
    assert cliques[0].vertices.size >= 3  # greedy still returns a clique
    for c in cliques:
        sub = a[np.ix_(c.vertices, c.vertices)]
        assert sub.all()


@pytest.mark.parametrize("seed,sizes,density", [
    (1, (5, 30), 0.5),  # sparse enough that the search enumerates
    (2, (8, 40), 0.9),  # dense: the complement falls apart and the search splits by it
])
def test_random_graphs_match_networkx_clique_number(seed: int, sizes: tuple[int, int], density: float) -> None:
    import networkx as nx

    rng = np.random.default_rng(seed)
    for _ in range(20):
        n = int(rng.integers(*sizes))
        upper = np.triu(rng.random((n, n)) < density, k=1)
        a = upper | upper.T | np.eye(n, dtype=bool)
        g = nx.from_numpy_array((a & ~np.eye(n, dtype=bool)).astype(np.uint8))
        want = max(len(c) for c in nx.find_cliques(g))
        clique = maximum_clique(a, np.ones(n, dtype=bool), np.zeros(n))
        assert clique.exact and clique.vertices.size == want
        assert a[np.ix_(clique.vertices, clique.vertices)].all()


def test_a_small_budget_stops_the_exact_search_and_counts_its_work() -> None:
    # The complement of a 12-cycle: its complement (the cycle) is connected, so no split helps,
    # and it has many maximal cliques (the cycle's maximal independent sets).
    n = 12
    a = np.ones((n, n), dtype=bool)
    for k in range(n):
        a[k, (k + 1) % n] = a[(k + 1) % n, k] = False
    full = maximum_clique(a, np.ones(n, dtype=bool), np.zeros(n), budget=None)
    assert full.exact and full.vertices.size == 6
    capped = maximum_clique(a, np.ones(n, dtype=bool), np.zeros(n), budget=3)
    assert capped.enumerated == 3 and capped.vertices.size == 6  # greedy already found one
    assert not capped.exact


def test_a_nearly_complete_graph_splits_by_its_complement() -> None:
    # The complement of a perfect matching on 12 vertices has 2^6 maximum cliques, one vertex of
    # each missing edge: six components of the complement, each solved alone, nothing enumerated.
    n = 12
    a = np.ones((n, n), dtype=bool)
    for k in range(0, n, 2):
        a[k, k + 1] = a[k + 1, k] = False
    w = np.arange(n, dtype=np.float64)
    clique = maximum_clique(a, np.ones(n, dtype=bool), w, budget=0)
    assert clique.exact and clique.enumerated == 0
    assert clique.vertices.tolist() == [0, 2, 4, 6, 8, 10]  # the lighter end of each missing edge


@pytest.mark.parametrize("seed", range(6))
def test_complement_components_are_scipys_without_building_the_complement(seed: int) -> None:
    # The same number of components and the same labels as scipy's connected_components on the
    # explicit complement, for graphs from empty to complete and any subset of active vertices.
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    from deformap.methods.cliques import complement_components

    rng = np.random.default_rng(seed)
    for _ in range(40):
        n = int(rng.integers(1, 40))
        a = rng.random((n, n)) < rng.uniform(0.0, 1.0)
        a = a | a.T
        np.fill_diagonal(a, True)
        idx = np.sort(rng.choice(n, size=int(rng.integers(1, n + 1)), replace=False))
        expected_count, expected = connected_components(csr_matrix(~a[np.ix_(idx, idx)]), directed=False)
        count, part = complement_components(a, idx)
        assert count == expected_count and part.tolist() == expected.tolist()


def test_a_core_too_large_for_the_exact_search_keeps_the_greedy_clique(monkeypatch: pytest.MonkeyPatch) -> None:
    # A 5-cycle: the greedy clique is an edge, every vertex has degree 2, so its core is the
    # whole cycle and the exact search would run (its complement, another 5-cycle, does not split);
    # its 5 edges are over a cap of 3, so the greedy clique stands, flagged as not exact, nothing
    # enumerated. Without the cap the search runs and finishes (exact).
    import deformap.methods.cliques as cliques

    a = _graph(5, [(0, 1), (1, 2), (2, 3), (3, 4), (4, 0)])
    everyone, weights = np.ones(5, dtype=bool), np.zeros(5)
    assert maximum_clique(a, everyone, weights, budget=None).exact
    monkeypatch.setattr(cliques, "EXACT_MAX_EDGES", 3)
    clique = maximum_clique(a, everyone, weights, budget=None)
    assert not clique.exact and clique.enumerated == 0
    assert clique.vertices.tolist() == greedy_clique(a, everyone, weights).tolist()
