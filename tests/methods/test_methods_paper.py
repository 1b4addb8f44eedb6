"""The three methods: counts, ranking, the preemption rule, shared scoring, edge cases."""

from __future__ import annotations

import numpy as np
import pytest

import deformap.evaluation
from deformap import methods, scoring
from deformap.config import Config
from deformap.errors import InputError
from deformap.hypotheses import pair_codes
from deformap.testing.correspondences import Correspondences, brute_force, from_pairs
from deformap.testing.roads import road_pair


@pytest.fixture(scope="module")
def task():
    rp = road_pair(160.0, shape="l", query_range=(0.1, 0.8), query_shift_m=0.3, descriptor_noise=0.25, seed=11)
    return rp.query, rp.reference, brute_force(rp.query, rp.reference)


SMALL = Config().replace(seeds=4, keep=3, iterations=5)


def test_multiple_makes_k_plus_kprime_m_and_follows_preemption(task) -> None:
    query, reference, c = task
    res = methods.multiple(query, reference, c, SMALL)
    k, kp, m = SMALL.retrieval.seeds, SMALL.paper.keep, SMALL.paper.iterations
    assert len(res) == k + kp * m == 19
    assert res.solves == kp * m
    by_index = {h.index: h for h in res}
    assert sorted(by_index) == list(range(19))
    # Round j's parents are the best K' of the hypotheses made before it.
    for j in range(m):
        before = [by_index[i] for i in range(k + j * kp)]
        best = [h.index for h in sorted(before, key=lambda h: h.rank_key())][:kp]
        kids = [by_index[i] for i in range(k + j * kp, k + (j + 1) * kp)]
        assert [h.parent for h in kids] == best
    # A parent never re-tries a constraint; each added constraint is new and was inconsistent.
    added_by_parent: dict[int, list[int]] = {}
    for h in res:
        if h.parent is None:
            continue
        parent = by_index[h.parent]
        code = int(pair_codes([h.added], len(reference))[0])
        added_by_parent.setdefault(h.parent, []).append(code)
        assert code not in set(pair_codes(parent.constraints, len(reference)).tolist())
        q, r = h.added
        assert np.linalg.norm(parent.merged_query[q, :2] - parent.merged_reference[r, :2]) > SMALL.paper.inconsistency_m
        np.testing.assert_array_equal(h.constraints[:-1], parent.constraints)
    assert any(len(v) > 1 for v in added_by_parent.values())  # some parent was expanded twice
    for codes in added_by_parent.values():
        assert len(codes) == len(set(codes))
    # Ranked by score, ties by creation order.
    keys = [h.rank_key() for h in res]
    assert keys == sorted(keys)


def test_default_counts(task) -> None:
    query, reference, c = task
    assert len(methods.multiple(query, reference, c)) == 110
    assert len(methods.single(query, reference, c)) == 10
    assert len(methods.naive(query, reference, c)) == 10


def test_single_children_of_each_seed_ranked_by_score(task) -> None:
    query, reference, c = task
    res = methods.single(query, reference, c, SMALL)
    assert len(res) == SMALL.retrieval.seeds and res.solves == SMALL.retrieval.seeds
    assert sorted(h.parent for h in res) == list(range(SMALL.retrieval.seeds))
    assert all(h.origin == "child" and len(h.constraints) == 2 for h in res)
    scores = [h.score for h in res]
    assert scores == sorted(scores, reverse=True)


def test_naive_ranks_by_seed_l2_not_by_score(task) -> None:
    query, reference, c = task
    # Seeds in a shuffled order: naive must sort them by L2 itself.
    order = np.array([3, 0, 2, 1])
    shuffled = Correspondences(c.pairs, c.distances, c.seeds[:4][order], c.seed_distances[:4][order])
    res = methods.naive(query, reference, shuffled, SMALL)
    assert [h.seed_distance for h in res] == sorted(c.seed_distances[:4].tolist())
    assert res.solves == 0 and all(len(h.constraints) == 1 for h in res)
    # This task's seeds do not come out in score order, so ranking by score would differ.
    assert [h.score for h in res] != sorted([h.score for h in res], reverse=True)


def test_methods_share_the_scoring_function(task, monkeypatch) -> None:
    query, reference, c = task
    calls = {"n": 0}
    original = scoring.consistency_score

    def counting(*args, **kwargs):
        calls["n"] += 1
        return original(*args, **kwargs)

    monkeypatch.setattr(scoring, "consistency_score", counting)
    for name in ("naive", "single", "multiple"):
        calls["n"] = 0
        res = methods.run_method(name, query, reference, c, SMALL)
        made = SMALL.retrieval.seeds + {"naive": 0, "single": SMALL.retrieval.seeds, "multiple": SMALL.paper.keep * SMALL.paper.iterations}[name]
        assert calls["n"] == made
        for h in res:
            assert h.score == original(h.merged_query, h.merged_reference, c.pairs, SMALL.match_radius_m)
    # The evaluation's consistency is the same function.
    assert deformap.evaluation.consistent is scoring.consistent


def test_empty_correspondences_give_empty_result(task) -> None:
    query, reference, _ = task
    empty = from_pairs(np.zeros((0, 2), int), np.zeros(0))
    for name in ("naive", "single", "multiple"):
        res = methods.run_method(name, query, reference, empty)
        assert len(res) == 0 and res.solves == 0 and res.method == name and list(res) == []


def test_failed_solves_rank_last_and_never_parent(task) -> None:
    query, reference, c = task
    res = methods.multiple(query, reference, c, SMALL.replace(solver_max_iterations=1))
    failed = [h for h in res if not h.ok]
    assert failed and all("did not converge" in h.failed for h in failed)
    assert res.failed == len(failed)
    assert [h.ok for h in res] == sorted([h.ok for h in res], reverse=True)
    failed_ids = {h.index for h in failed}
    assert not any(h.parent in failed_ids for h in res)


def test_deterministic(task) -> None:
    query, reference, c = task
    a = methods.multiple(query, reference, c, SMALL)
    b = methods.multiple(query, reference, c, SMALL)
    assert [(h.index, h.score) for h in a] == [(h.index, h.score) for h in b]


def test_exhausted_seed_stands_for_its_child() -> None:
    rp = road_pair(40.0, query_noise=None, reference_noise=None, descriptor_noise=0.0, seed=2)
    # Every pair is consistent within T_p with the seed (0, 0): no candidate anywhere.
    pairs = np.column_stack([np.arange(41), np.arange(41)])
    c = from_pairs(pairs, np.linspace(0.0, 1.0, 41), seeds=2)
    single = methods.single(rp.query, rp.reference, c)
    assert len(single) == 2 and single.solves == 0 and single.exhausted == 2
    assert all(h.origin == "seed" for h in single)
    multiple = methods.multiple(rp.query, rp.reference, c)
    assert len(multiple) == 2 and multiple.solves == 0


def test_bad_input_rejected(task) -> None:
    query, reference, c = task
    bad = Correspondences(np.array([[0, len(reference)]]), np.array([0.1]), np.zeros((0, 2), int), np.zeros(0))
    with pytest.raises(InputError, match="out of range"):
        methods.single(query, reference, bad)
    with pytest.raises(InputError, match="method"):
        methods.run_method("best", query, reference, c)
