"""Rigid seeds, the next-constraint rule and children, on hand-placed roads."""

from __future__ import annotations

import numpy as np
import pytest

from deformap import scoring
from deformap.geometry import se2
from deformap.config import Config
from deformap.hypotheses import child, next_constraint, rigid_seed
from deformap.posegraph import MergedPoseGraph
from deformap.testing.correspondences import brute_force
from deformap.testing.roads import road_pair


def _exact_road(length: float = 49.0):
    return road_pair(length, query_noise=None, reference_noise=None, descriptor_noise=0.0, seed=3)


def test_rigid_seed_lands_query_pose_on_reference_pose() -> None:
    rp = road_pair(120.0, shape="l", seed=4)
    pairs = np.array([[30, 30], [40, 41], [5, 90]])
    h = rigid_seed(0, rp.query, rp.reference, (40, 41), 0.5, pairs, Config())
    np.testing.assert_allclose(h.merged_query[40], rp.reference.poses[41], atol=1e-9)
    np.testing.assert_allclose(h.merged_reference, rp.reference.poses)
    # The query keeps its shape: relative motions are unchanged by a rigid move.
    np.testing.assert_allclose(se2.relative_motions(h.merged_query), se2.relative_motions(rp.query.poses), atol=1e-9)
    np.testing.assert_array_equal(h.constraints, [[40, 41]])
    assert h.score == scoring.consistency_score(h.merged_query, h.merged_reference, pairs, 10.0)
    np.testing.assert_array_equal(h.correspondences, scoring.pose_correspondences(h.merged_query, h.merged_reference, 10.0))
    assert (h.parent, h.origin, h.generation, h.seed_pair) == (None, "seed", 0, (40, 41))


def test_next_constraint_rule() -> None:
    rp = _exact_road()
    config = Config()
    # The seed (0, 0) on exact maps puts every query pose on its reference twin.
    pairs = np.array([[0, 0], [5, 5], [10, 12], [20, 21], [30, 40], [8, 9]])
    dist = np.array([0.05, 0.1, 0.2, 0.25, 0.3, 0.2])
    h = rigid_seed(0, rp.query, rp.reference, (0, 0), 0.05, pairs, config)
    tried = np.zeros(len(pairs), bool)
    # (0, 0) is a constraint, (5, 5) is 0 m apart, (20, 21) and (8, 9) exactly T_p = 1 m apart
    # (not farther): the candidates are (10, 12) at 2 m and (30, 40) at 10 m; (10, 12) has the
    # smaller L2.
    assert next_constraint(h, pairs, dist, tried, len(rp.reference), config) == 2
    tried[2] = True
    assert next_constraint(h, pairs, dist, tried, len(rp.reference), config) == 4
    tried[4] = True
    assert next_constraint(h, pairs, dist, tried, len(rp.reference), config) is None
    # A smaller T_p admits (20, 21) and (8, 9); equal L2 (0.2) would go to the earlier pair.
    loose = config.replace(inconsistency_m=0.5)
    assert next_constraint(h, pairs, dist, np.zeros(len(pairs), bool), len(rp.reference), loose) == 2
    tried = np.zeros(len(pairs), bool)
    tried[2] = True
    assert next_constraint(h, pairs, dist, tried, len(rp.reference), loose) == 5


def test_false_constraint_scores_below_true_one() -> None:
    rp = road_pair(300.0, shape="l", query_range=(0.1, 0.9), descriptor_noise=0.1, seed=5)
    config = Config()
    c = brute_force(rp.query, rp.reference)
    offset = int(round(0.1 * 300))  # query pose i is reference pose i + offset in ground truth
    seed = rigid_seed(0, rp.query, rp.reference, (10, 10 + offset), 0.0, c.pairs, config)
    graph = MergedPoseGraph(rp.query, rp.reference, config)
    initial = graph.values_from_poses(seed.merged_query, seed.merged_reference)
    true_kid = child(1, seed, (220, 220 + offset), graph, initial, c.pairs, config)
    false_kid = child(2, seed, (220, 100), graph, initial, c.pairs, config)  # 120 m apart along the road
    assert true_kid.ok and false_kid.ok
    assert true_kid.score > false_kid.score
    assert true_kid.score >= seed.score
    np.testing.assert_array_equal(true_kid.constraints, [[10, 10 + offset], [220, 220 + offset]])
    assert (true_kid.parent, true_kid.added, true_kid.origin, true_kid.generation) == (0, (220, 220 + offset), "child", 1)
    assert true_kid.score == scoring.consistency_score(true_kid.merged_query, true_kid.merged_reference, c.pairs, 10.0)


def test_failed_child_has_reason_and_no_poses() -> None:
    rp = _exact_road()
    config = Config().replace(solver_max_iterations=1)
    pairs = np.array([[0, 0], [30, 40]])
    seed = rigid_seed(0, rp.query, rp.reference, (0, 0), 0.0, pairs, config)
    graph = MergedPoseGraph(rp.query, rp.reference, config)
    kid = child(1, seed, (30, 40), graph, graph.values_from_poses(seed.merged_query, seed.merged_reference), pairs, config)
    assert not kid.ok and kid.score is None and kid.merged_query is None
    assert "did not converge" in kid.failed
    assert (kid.correspondences == scoring.NO_MATCH).all()
    assert kid.rank_key() > seed.rank_key()


def test_rank_key_orders_score_then_creation() -> None:
    rp = _exact_road()
    pairs = np.array([[0, 0]])
    a = rigid_seed(0, rp.query, rp.reference, (0, 0), 0.0, pairs, Config())
    b = rigid_seed(1, rp.query, rp.reference, (0, 0), 0.0, pairs, Config())
    far = rigid_seed(2, rp.query, rp.reference, (0, 40), 0.0, pairs, Config())
    assert sorted([far, b, a], key=lambda h: h.rank_key()) == [a, b, far]
    with pytest.raises(AttributeError):
        a.score = 3  # type: ignore[misc]
