"""The ``robust`` method: consistent loops per seed, residual gate, guided augmentation, ranking."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from deformap.config import FLAT_KEYS, Config
from deformap.errors import ConfigError
from deformap.hypotheses import pair_codes
from deformap.methods import get_method, method_names
from deformap.methods.robust import robust
from deformap.loopmodel import LoopModel
from deformap.methods.robust.loops import DescriptorDistances, gate, guided_pairs
from deformap.methods.robust.rank import outweighed, plausible, violated
from deformap.methods.robust.support import SupportTests, greedy_clique, seed_support, spectral_order, spread_first
from deformap.odometry import OdometryNoise
from deformap.testing.correspondences import from_pairs
from deformap.testing.maps import straight_road_map

NO_AUGMENT = Config().replace(robust_augment_rounds=0, robust_grow_rounds=0)
"""The consistent loops alone: neither guided augmentation nor growth along the aligned streets."""


def _road_pair(noise: OdometryNoise | None = None, length: int = 60):
    """Two passes of one straight road, both starting at x = 0 (pose i of each is at x = i m)."""
    return (straight_road_map("q", length=length, noise=noise, seed=1),
            straight_road_map("r", length=length, noise=noise, seed=2))


def _constraint_set(h) -> set[tuple[int, int]]:
    return {tuple(p) for p in np.asarray(h.constraints).tolist()}


def test_registered_after_the_paper_methods():
    assert method_names()[:3] == ("naive", "single", "multiple")
    assert "robust" in method_names()
    assert get_method("robust").function is robust


def test_robust_runs_on_its_own_front_end_and_robust_configured_on_the_configured_one():
    config = Config()
    assert config.robust.front_end == "sequence" and config.retrieval.front_end == "paper"
    assert get_method("robust").front_end(config) == "sequence"
    assert get_method("robust-configured").front_end(config) == "paper"
    assert get_method("robust").front_end(config.replace(robust_retrieval=None)) == "paper"
    assert get_method("multiple").front_end(config) == "paper"


def test_match_retrieves_with_the_methods_front_end():
    from deformap.matching import match
    from deformap.testing.roads import road_pair

    pair = road_pair(120.0, descriptor_dim=64, seed=4)
    query, reference = pair.query, pair.reference
    config = Config().replace(seeds=3, pca_dim=16, code_bits=12)
    assert match(query, reference, "robust", config).retrieval.front_end == "sequence"
    outcome = match(query, reference, "robust-configured", config)
    assert outcome.retrieval.front_end == "paper" and outcome.ranked.method == "robust-configured"


def test_false_candidate_of_equal_descriptor_distance_rejected_true_one_kept():
    # Seed (10, 10) is true. Candidates (40, 40) (true) and (40, 33) (false: 7 m off along the
    # road, so within D of the seed's rigid alignment) have the same descriptor distance; only
    # the odometry tells them apart: the cycle of (40, 33) with the seed is 7 m long.
    query, reference = _road_pair()
    c = from_pairs([[10, 10], [40, 40], [40, 33]], [1.0, 2.0, 2.0], seeds=1)
    ranked = robust(query, reference, c, NO_AUGMENT)
    top = _constraint_set(ranked[0])
    assert (40, 40) in top
    assert (40, 33) not in top
    assert top == {(10, 10), (40, 40)}
    assert ranked[0].score == 2
    # Without the consistency test (the paper's notion: within D), the gate and the stretch test
    # (the seed's map refutes (40, 33) too), it is taken.
    naive = robust(query, reference, c, NO_AUGMENT.replace(robust_consistency=False, robust_residual_gate=False,
                                                           robust={"standing_stretches": False}))
    assert (40, 33) in _constraint_set(naive[0])


def test_false_seed_ranks_below_the_true_hypothesis():
    query, reference = _road_pair()
    # Two true pairs and a false one; all three are seeds.
    c = from_pairs([[40, 33], [10, 10], [40, 40]], [1.0, 2.0, 2.0], seeds=3)
    ranked = robust(query, reference, c, NO_AUGMENT)
    assert _constraint_set(ranked[0]) == {(10, 10), (40, 40)}
    assert all((40, 33) not in _constraint_set(h) or len(h.constraints) == 1 for h in ranked)
    assert ranked[-1].score < ranked[0].score
    # Grown, the false seed's alignment (7 m off) brings both true pairs within D; its grown map
    # cannot satisfy the seed itself, which the gate then drops: every hypothesis left is the
    # true answer, and no loop of any is the false pair.
    grown = robust(query, reference, c, NO_AUGMENT.replace(robust={"grow_rounds": 20}))
    assert all(_constraint_set(h) == {(10, 10), (40, 40)} for h in grown)


@settings(max_examples=8, deadline=None)
@given(st.lists(st.integers(min_value=0, max_value=59), min_size=2, max_size=8, unique=True))
def test_consistent_constraints_are_never_gated_away(indices):
    # Every pair (i, i) is true on the two noisy passes: the hypothesis keeps all of them.
    noise = OdometryNoise(translation_noise=0.01, rotation_noise_per_m=0.001, rotation_noise_fraction=0.01)
    query, reference = _road_pair(noise)
    pairs = [[i, i] for i in indices]
    c = from_pairs(pairs, np.arange(len(pairs), dtype=float), seeds=len(pairs))
    ranked = robust(query, reference, c, NO_AUGMENT)
    assert _constraint_set(ranked[0]) == {(i, i) for i in indices}


def test_deterministic():
    noise = OdometryNoise(translation_noise=0.02, rotation_noise_per_m=0.002, rotation_noise_fraction=0.01)
    query, reference = _road_pair(noise)
    rng = np.random.default_rng(0)
    true = [[i, i] for i in range(0, 60, 7)]
    false = rng.integers(0, 60, size=(6, 2)).tolist()
    c = from_pairs(true + false, rng.random(len(true) + len(false)), seeds=8)
    a, b = robust(query, reference, c), robust(query, reference, c)
    assert len(a) == len(b)
    for x, y in zip(a, b):
        assert np.array_equal(x.constraints, y.constraints)
        assert np.array_equal(x.merged_query, y.merged_query)
        assert np.array_equal(x.merged_reference, y.merged_reference)
        assert x.score == y.score and x.seed_pair == y.seed_pair


def test_ranked_hypotheses_have_distinct_constraint_sets():
    query, reference = _road_pair()
    # Every seed is true and consistent with every other: all reach the same set, ranked once.
    c = from_pairs([[i, i] for i in range(5, 55, 5)], np.arange(10, dtype=float), seeds=10)
    ranked = robust(query, reference, c, NO_AUGMENT)
    keys = [tuple(sorted(pair_codes(h.constraints, len(reference)).tolist())) for h in ranked]
    assert len(keys) == len(set(keys)) == 1
    repeated = robust(query, reference, c, NO_AUGMENT.replace(robust_distinct=False))
    assert len(repeated) == 10


def test_guided_augmentation_adds_loops_beyond_c():
    query, reference = _road_pair()
    c = from_pairs([[10, 10], [20, 20]], [1.0, 2.0], seeds=2)
    ranked = robust(query, reference, c, Config().replace(robust_augment_rounds=1))
    held = _constraint_set(ranked[0])
    assert {(10, 10), (20, 20)} <= held
    # The road's descriptors are a function of position: the guided pairs are the true (i, i).
    assert len(held) > 2
    assert all(q == r for q, r in held)


def test_spectral_clique_of_a_hand_made_graph():
    # Vertices 0-3 form a clique, 4 is adjacent to 0 and 1 only, 5 to nobody.
    a = np.eye(6, dtype=bool)
    for i, j in [(0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3), (4, 0), (4, 1)]:
        a[i, j] = a[j, i] = True
    order = spectral_order(a)
    assert set(order[:4].tolist()) == {0, 1, 2, 3}
    assert greedy_clique(a, order, 0).tolist() == [0, 1, 2, 3]
    assert greedy_clique(a, order, 4).tolist() == [0, 1, 4]
    assert greedy_clique(a, order, 5).tolist() == [5]


def test_residual_gate_by_hand():
    mq = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    mr = np.array([[0.5, 0.0, 0.0], [10.0, 5.0, 0.0]])
    loops = np.array([[0, 0], [1, 1]])
    # Residuals: 0.5 m -> 0.25 whitened with sigma 1; 5 m -> 25.
    model = LoopModel(1.0, 0.5)
    assert model.whitened_sq(mq, mr, loops) == pytest.approx([0.25, 25.0])
    assert gate(mq, mr, loops, np.array([False, False]), model, 11.34).tolist() == [True, False]
    assert gate(mq, mr, loops, np.array([False, True]), model, 11.34).tolist() == [True, True]


def test_guided_pairs_by_hand():
    query, reference = _road_pair(length=5)
    dist = DescriptorDistances(query, reference)
    mq = np.column_stack([np.arange(5.0), np.zeros(5), np.zeros(5)])
    mr = mq.copy()
    mr[:, 1] = 100.0  # nothing within reach
    assert guided_pairs(mq, mr, dist, 2.0, 1e9).shape == (0, 2)
    got = guided_pairs(mq, mq, dist, 1.5, 1e9)
    assert got.tolist() == [[i, i] for i in range(5)]  # the nearest descriptor is the same place
    assert guided_pairs(mq, mq, dist, 1.5, -1.0).shape == (0, 2)  # every distance above the bound


def test_shared_support_tests_give_the_per_seed_results():
    # The task-level cache of pairwise tests must not change any seed's support.
    from deformap.consistency import chain_covariance, consistency_matrix

    noise = OdometryNoise(translation_noise=0.02, rotation_noise_per_m=0.002, rotation_noise_fraction=0.01)
    query, reference = _road_pair(noise)
    rng = np.random.default_rng(3)
    pairs = np.vstack([[[i, i] for i in range(0, 60, 3)], rng.integers(0, 60, size=(15, 2))]).astype(np.int64)
    chains = (chain_covariance(query), chain_covariance(reference))
    config = Config().replace(loop_sigma_xy_m=1.0)
    tests = SupportTests(chains, pairs, config)
    for seed_index in range(0, pairs.shape[0], 4):
        fresh = seed_support(query, reference, chains, pairs, seed_index, config, 12)
        shared = seed_support(query, reference, chains, pairs, seed_index, config, 12, tests)
        assert np.array_equal(fresh, shared)
    near = np.arange(0, pairs.shape[0], 2)
    assert np.array_equal(tests.matrix(near), consistency_matrix(query, reference, pairs[near], config))


@given(st.lists(st.integers(0, 6), min_size=0, max_size=40))
@settings(max_examples=100, deadline=None)
def test_spread_first_puts_each_query_poses_first_pair_before_any_second(poses: list[int]) -> None:
    ordered = np.arange(len(poses), dtype=np.int64)[::-1].copy()  # any order of pair indices
    query = np.asarray(poses, dtype=np.int64)
    out = spread_first(ordered, query)
    assert sorted(out.tolist()) == sorted(ordered.tolist())  # a permutation
    position = {int(v): i for i, v in enumerate(ordered.tolist())}
    pose_of = {int(v): int(q) for v, q in zip(ordered.tolist(), query.tolist())}
    # the k-th pair of a query pose (in the given order) is its k-th in the output too, and all
    # k-th pairs come before any (k + 1)-th, each round in the given order
    seen: dict[int, int] = {}
    rounds = []
    for v in out.tolist():
        rounds.append(seen.get(pose_of[v], 0))
        seen[pose_of[v]] = rounds[-1] + 1
    assert rounds == sorted(rounds)
    for k in set(rounds):
        members = [v for v, r in zip(out.tolist(), rounds) if r == k]
        assert [position[v] for v in members] == sorted(position[v] for v in members)


def test_a_spread_neighbourhood_covers_more_of_the_query_than_the_best_ranked_pairs():
    # One straight road driven twice; C holds, for each query pose k, the reference poses k - 2 ...
    # k + 2 (all within D of it: one street), ranked by |offset| so that the exact pair is best
    # and each pose's five pairs rank before the next pose's. With a cap of 20 the best-ranked
    # pairs are the first four query poses' five each; spread, the first 20 query poses' best.
    from deformap.consistency import chain_covariance

    query, reference = _road_pair(length=60)
    pairs = np.array([[k, k + o] for k in range(2, 58) for o in (0, -1, 1, -2, 2)], dtype=np.int64)
    rank = np.arange(pairs.shape[0], dtype=np.float64)
    chains = (chain_covariance(query), chain_covariance(reference))
    config = Config().replace(loop_sigma_xy_m=1.0)
    by_rank = seed_support(query, reference, chains, pairs, 0, config, 20, rank=rank)
    spread = seed_support(query, reference, chains, pairs, 0, config, 20, rank=rank, spread=True)
    assert set(pairs[by_rank, 0].tolist()) <= {2, 3, 4, 5}
    assert len(set(pairs[spread, 0].tolist())) > 10
    assert (pairs[spread, 0] == pairs[spread, 1]).all()  # each query pose's best: the exact pair


def _stretched_road_pair(scale: float = 1.1, sigma_step_m: float = 0.2, length: int = 60):
    """The straight road twice: the reference with exact odometry, the query with odometry that
    reads every 1 m step as ``scale`` m (a drift the covariance, ``sigma_step_m`` per step along
    and across, allows). Truth: query pose k and reference pose k are one place."""
    from deformap.maps import Map
    from deformap.odometry import covariances

    reference = straight_road_map("r", length=length, seed=2)
    odo = np.tile([scale, 0.0, 0.0], (length - 1, 1))
    cov = covariances(np.tile([sigma_step_m, sigma_step_m, 0.001], (length - 1, 1)))
    query = Map.from_odometry("q", odo, cov, np.asarray(reference.descriptors), ground_truth=reference.ground_truth)
    return query, reference


def test_capped_neighbourhood_keeps_the_best_ranked_pairs_not_the_smallest_cycle_errors():
    # Seed (0, 0). The query's odometry reads 1.1 m per metre, so the true pair (k, k) has a cycle
    # error of 0.1 k m with the seed (1 m at k = 10 ... 5.5 m at k = 55, all within the test's
    # bound under the drift's covariance), while the aliased pair (k, round(1.1 k)) cancels the
    # drift (error at most 0.5 m). Retrieval ranks the true pairs better (distance 1 vs 2).
    from deformap.consistency import chain_covariance

    query, reference = _stretched_road_pair(length=70)
    ks = list(range(10, 60, 5))
    true = [[k, k] for k in ks]
    alias = [[k, int(np.floor(1.1 * k + 0.5))] for k in ks]
    pairs = np.array([[0, 0]] + true + alias, dtype=np.int64)
    rank = np.array([0.0] + [1.0] * len(true) + [2.0] * len(alias))
    chains = (chain_covariance(query), chain_covariance(reference))
    config = Config().replace(loop_sigma_xy_m=1.0)
    # Uncapped, all 21 pairs pass the seed test; a cap of 11 must choose.
    everything = seed_support(query, reference, chains, pairs, 0, config, len(pairs), rank=rank)
    assert everything.size >= len(true)
    by_rank = seed_support(query, reference, chains, pairs, 0, config, 1 + len(true), rank=rank)
    assert {tuple(p) for p in pairs[by_rank].tolist()} == {(0, 0), *map(tuple, true)}
    by_cycle = seed_support(query, reference, chains, pairs, 0, config, 1 + len(true))
    assert not {tuple(p) for p in pairs[by_cycle].tolist()} & set(map(tuple, true))
    # The method reads the order from the config; C's distances are the rank.
    c = from_pairs(pairs.tolist(), rank + 1.0, seeds=1)
    capped = NO_AUGMENT.replace(robust_neighbourhood_cap=1 + len(true))
    assert _constraint_set(robust(query, reference, c, capped)[0]) == {(0, 0), *map(tuple, true)}
    old = robust(query, reference, c, capped.replace(robust_neighbourhood_order="cycle"))[0]
    assert not _constraint_set(old) & set(map(tuple, true))


def test_a_solve_stopped_by_the_iteration_cap_keeps_its_last_iterate():
    # True loops (k, k), k = 0, 5, ..., 55, on the stretched road: the seed's rigid alignment puts
    # query pose 55 at 60.5 m, 5.5 m from reference pose 55. One Gauss-Newton iteration (the cap)
    # almost solves this nearly linear graph, but convergence is only seen at the second.
    query, reference = _stretched_road_pair()
    loops = [[k, k] for k in range(0, 60, 5)]
    c = from_pairs(loops, np.arange(len(loops), dtype=float), seeds=1)
    capped = NO_AUGMENT.replace(robust_max_iterations=1)

    def gaps(h):
        mq, mr = np.asarray(h.merged_query), np.asarray(h.merged_reference)
        return np.array([np.linalg.norm(mq[k, :2] - mr[k, :2]) for k, _ in loops])

    kept = robust(query, reference, c, capped)[0]
    assert _constraint_set(kept) == set(map(tuple, loops))
    assert kept.generation == 1 and gaps(kept).max() < 1.0
    failed = robust(query, reference, c, capped.replace(robust_accept_capped=False))[0]
    assert failed.generation == 0  # the solve counted as failed: still the rigid alignment
    assert gaps(failed).max() == pytest.approx(5.5, abs=1e-6)
    # A solve that converges within the cap is not affected.
    converged = NO_AUGMENT.replace(robust_max_iterations=15)
    a = robust(query, reference, c, converged)[0]
    b = robust(query, reference, c, converged.replace(robust_accept_capped=False))[0]
    assert np.array_equal(a.merged_query, b.merged_query)


@pytest.mark.parametrize("line_search", [True, False])
def test_robust_solves_with_the_line_search_it_is_configured_with(monkeypatch, line_search):
    # robust.line_search reaches the chain solver of robust's own graph (the paper's methods keep
    # solver.line_search, off); either way the true loops are solved.
    from deformap.chainsolver import ChainSolver

    query, reference = _stretched_road_pair()
    loops = [[k, k] for k in range(0, 60, 5)]
    c = from_pairs(loops, np.arange(len(loops), dtype=float), seeds=1)
    original = ChainSolver._line_search
    searched: list[bool] = []

    def record(self, batch, x, c_, s_, d, status, core_err, starts):
        searched.append(starts is not None)
        return original(self, batch, x, c_, s_, d, status, core_err, starts)

    monkeypatch.setattr(ChainSolver, "_line_search", record)
    config = NO_AUGMENT.replace(robust=NO_AUGMENT.robust.replace(line_search=line_search))
    top = robust(query, reference, c, config)[0]
    assert searched and set(searched) == {line_search}
    mq, mr = np.asarray(top.merged_query), np.asarray(top.merged_reference)
    assert top.generation == 1 and max(np.linalg.norm(mq[k, :2] - mr[k, :2]) for k, _ in loops) < 1.0


def test_an_accepted_capped_iterate_holds_only_the_loops_it_satisfies():
    # Without the pairwise test every pair within D of the seed's rigid alignment is a loop, so
    # the false (30, 37) (7 m off in truth, 4 m in the rigid alignment) joins the true ones. Every
    # solve stops at the cap of 1 iteration; the hypothesis must not keep a loop its solution
    # violates (whitened residual over the chi-square bound), and the false one is dropped.
    from deformap.consistency import threshold
    from deformap.methods.robust import loop_model

    query, reference = _stretched_road_pair()
    loops = [[k, k] for k in range(0, 60, 5)] + [[30, 37]]
    c = from_pairs(loops, np.arange(len(loops), dtype=float), seeds=1)
    config = NO_AUGMENT.replace(robust_max_iterations=1, robust_consistency=False)
    top = robust(query, reference, c, config)[0]
    assert top.generation == 1
    assert (30, 37) not in _constraint_set(top)
    model = loop_model(config)
    res = model.loops.whitened_sq(np.asarray(top.merged_query), np.asarray(top.merged_reference),
                                         np.asarray(top.constraints))
    assert (res <= threshold(model)).all()


def test_a_failed_re_solve_leaves_only_the_loops_the_last_solution_satisfies():
    # A stand-in graph: the first solve stops at the cap with an improved iterate in which the
    # true loops (k, k) close and (30, 37) is 7 m open; the re-solve after the gate fails. The
    # hypothesis keeps that iterate, without (30, 37).
    from deformap.methods.robust.method import _State, _Task

    query, reference = _stretched_road_pair()
    loops = np.array([[k, k] for k in range(0, 60, 5)] + [[30, 37]], dtype=np.int64)
    c = from_pairs(loops.tolist(), np.arange(len(loops), dtype=float), seeds=1)
    task = _Task(query, reference, c, NO_AUGMENT)
    truth = np.asarray(reference.ground_truth, dtype=np.float64)
    outcomes = iter([SimpleNamespace(values=None, last=(truth, truth), initial_error=100.0, final_error=5.0,
                                     iterations=15, seconds=0.0),
                     SimpleNamespace(values=None, last=None, initial_error=5.0, final_error=9.0,
                                     iterations=3, seconds=0.0)])
    task.graph = SimpleNamespace(solve=lambda cons, initial: next(outcomes), poses_from_values=lambda v: v,
                                 values_from_poses=lambda q, r: (q, r))
    start = _State(loops, np.arange(len(loops)) == 0, truth, truth, None)
    state = task.solve(start, loops, start.keep)
    assert state.solved
    assert {tuple(p) for p in state.loops.tolist()} == {(k, k) for k in range(0, 60, 5)}
    # Without accepting the capped iterate the first solve fails: nothing changes.
    outcomes = iter([SimpleNamespace(values=None, last=(truth, truth), initial_error=100.0, final_error=5.0,
                                     iterations=15, seconds=0.0)])
    task.config = NO_AUGMENT.replace(robust_accept_capped=False)
    assert task.solve(start, loops, start.keep) is start


def _hyp(loops, shift_m: float = 0.0, length: int = 60):
    """A stand-in hypothesis on the straight road: the reference shifted by ``shift_m`` along it."""
    mq = np.column_stack([np.arange(float(length)), np.zeros(length), np.zeros(length)])
    mr = mq.copy()
    mr[:, 0] -= shift_m
    return SimpleNamespace(constraints=np.asarray(loops, dtype=np.int64).reshape(-1, 2), merged_query=mq,
                           merged_reference=mr)


def test_evidence_test_by_hand():
    assert violated(np.array([[0, 0], [5, 25]]), _hyp([]).merged_query, _hyp([]).merged_reference, 10.0) == 1
    assert outweighed(0, 10, 0.05) and not outweighed(9, 10, 0.05) and not outweighed(0, 0, 0.05)
    true = _hyp([[i, i] for i in range(0, 60, 2)])          # 30 loops, the road as it is
    alias = _hyp([[i, i + 20] for i in range(0, 40, 3)], 20.0)  # 14 loops, reference 20 m off
    same = _hyp([[i, i] for i in range(1, 50, 4)])          # 13 loops of the same answer
    even = _hyp([[i, i + 20] for i in range(0, 40, 1)][:29], 20.0)  # 29 loops against 30
    # The alias contradicts the best on all its loops and is contradicted on all of the best's.
    assert plausible([true, alias], 0.05, 10.0) == [0]
    # A second hypothesis of the same answer, and an even split of the evidence, are both kept.
    assert plausible([true, same, even], 0.05, 10.0) == [0, 1, 2]
    assert plausible([true, alias], 0.0, 10.0) == [0, 1]


def test_augmentation_bound_reads_l2_distances_not_order_scores():
    # A front-end whose distances are order scores (the sequence front-end's window means, here
    # negative) keeps the plain L2 in l2_distances: robust must give the same answer as with L2.
    query, reference = _road_pair()
    grid = DescriptorDistances(query, reference).grid
    pairs = [[10, 10], [20, 20], [30, 29]]
    plain = from_pairs(pairs, [grid[q, r] for q, r in pairs], seeds=3)
    scored = SimpleNamespace(pairs=plain.pairs, distances=plain.distances - 100.0, seeds=plain.seeds,
                             seed_distances=plain.seed_distances - 100.0, l2_distances=plain.distances)
    a, b = robust(query, reference, plain), robust(query, reference, scored)
    assert [_constraint_set(h) for h in a] == [_constraint_set(h) for h in b]
    # Reading the scores as L2 would reject every guided pair (all distances above a negative bound).
    wrong = SimpleNamespace(pairs=plain.pairs, distances=scored.distances, seeds=plain.seeds,
                            seed_distances=scored.seed_distances)
    assert len(a[0].constraints) > 3
    assert len(robust(query, reference, wrong)[0].constraints) <= 3


@pytest.mark.parametrize("field,value", [
    ("robust_augment_rounds", -1), ("robust_neighbourhood_cap", 0), ("robust_augment_quantile", 0.0),
    ("robust_augment_radius_m", 0.0), ("robust_loop_sigma_xy_m", -1.0), ("robust_score", "best"),
    ("robust_min_score_ratio", 1.5), ("robust_consistency", "yes"), ("robust_evidence_alpha", 1.0),
    ("robust_evidence_alpha", -0.1), ("robust_max_iterations", 0),
    ("robust_neighbourhood_order", "distance"), ("robust_accept_capped", 1),
])
def test_config_rejects_bad_robust_fields(field, value):
    with pytest.raises(ConfigError, match=FLAT_KEYS.get(field, field)):
        Config().replace(**{field: value})


def test_config_round_trip_with_robust_fields():
    c = Config().replace(robust={"loop_sigma_xy_m": 3.0, "score": "support", "augment_rounds": 2})
    assert Config.from_dict(c.to_dict()) == c
