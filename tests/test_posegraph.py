"""The merged pose graph: a hand-derived solution on a straight road, and the failure paths."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from deformap.geometry import se2
from deformap.config import Config
from deformap.posegraph import MergedPoseGraph
from deformap.testing.roads import road_poses, scaled_copy


def _scaled_pair(n_steps: int, epsilon: float, sigma_step: float):
    """Reference: exact odometry; query: the same straight road measured (1 + epsilon) too long."""
    truth = road_poses(float(n_steps), 1.0, "straight")
    desc = np.eye(n_steps + 1, 4, dtype=np.float32)
    reference = scaled_copy(truth, 1.0, sigma_step, 1e-3, "reference", desc)
    query = scaled_copy(truth, 1.0 + epsilon, sigma_step, 1e-3, "query", desc)
    return query, reference


def _pull_bound(n_steps: int, epsilon: float, sigma_step: float, sigma_loop: float) -> float:
    """Largest query-reference offset left after the two end constraints, derived by hand.

    Along a straight road with zero headings the graph is linear in x. The rigid seed at pose 0
    leaves a misclosure d = N·epsilon at the far end. The loop q0-q_N-r_N-r0 carries one tension t
    (residual/variance is the same in every factor of the cycle), so d = t·C with compliance
    C = 2σ_l² + N·σ_q² + N·σ_r². Each loop factor keeps a residual t·σ_l², and the offset between
    q_i and r_i runs linearly from -t·σ_l² at i = 0 to +t·σ_l² at i = N: its largest value is
    d·σ_l² / C, reached at both ends.
    """
    d = n_steps * abs(epsilon)
    compliance = 2 * sigma_loop**2 + 2 * n_steps * sigma_step**2
    return d * sigma_loop**2 / compliance


def _solve_two_constraints(n_steps, epsilon, sigma_step, sigma_loop, optimizer="gauss-newton"):
    query, reference = _scaled_pair(n_steps, epsilon, sigma_step)
    config = Config().replace(loop_sigma_xy_m=sigma_loop, solver_optimizer=optimizer)
    graph = MergedPoseGraph(query, reference, config)
    seed_query = se2.compose(se2.rigid_alignment(query.poses[0], reference.poses[0]), query.poses)
    initial = graph.values_from_poses(seed_query, reference.poses)
    outcome = graph.solve([[0, 0], [n_steps, n_steps]], initial)
    assert outcome.failed is None, outcome.failed
    mq, mr = graph.poses_from_values(outcome.values)
    return seed_query, mq, mr, reference


@pytest.mark.parametrize("optimizer", ["gauss-newton", "levenberg-marquardt"])
def test_two_true_constraints_pull_query_onto_reference(optimizer: str) -> None:
    n, eps, s_step, s_loop = 100, 0.02, 0.05, 0.2
    seed_query, mq, mr, reference = _solve_two_constraints(n, eps, s_step, s_loop, optimizer)
    bound = _pull_bound(n, eps, s_step, s_loop)  # 2 m * 0.04 / 0.58 = 0.138 m
    assert bound == pytest.approx(0.13793, abs=1e-4)
    before = np.linalg.norm(seed_query[:, :2] - reference.poses[:, :2], axis=1)
    after = np.linalg.norm(mq[:, :2] - mr[:, :2], axis=1)
    assert before.max() == pytest.approx(2.0)  # the rigid seed's end-point error N·epsilon
    assert after.max() <= bound + 1e-3
    assert after.max() == pytest.approx(bound, rel=1e-2)  # the derived bound is attained
    # The offset is linear along the road: zero in the middle.
    assert after[n // 2] < 1e-3
    # The gauge: the first reference pose stays at its estimate.
    np.testing.assert_allclose(mr[0], reference.poses[0], atol=1e-6)


@settings(max_examples=8, deadline=None)
@given(
    eps=st.floats(-0.05, 0.05).filter(lambda e: abs(e) > 1e-3),
    s_step=st.floats(0.01, 0.2),
    s_loop=st.floats(0.05, 2.0),
)
def test_pull_matches_derivation(eps: float, s_step: float, s_loop: float) -> None:
    n = 40
    _, mq, mr, _ = _solve_two_constraints(n, eps, s_step, s_loop)
    after = np.linalg.norm(mq[:, :2] - mr[:, :2], axis=1)
    bound = _pull_bound(n, eps, s_step, s_loop)
    assert after.max() == pytest.approx(bound, rel=2e-2, abs=1e-4)


def test_one_constraint_from_its_rigid_seed_is_already_solved() -> None:
    query, reference = _scaled_pair(30, 0.03, 0.05)
    graph = MergedPoseGraph(query, reference, Config())
    seed_query = se2.compose(se2.rigid_alignment(query.poses[10], reference.poses[12]), query.poses)
    outcome = graph.solve([[10, 12]], graph.values_from_poses(seed_query, reference.poses))
    assert outcome.failed is None
    assert outcome.initial_error < 1e-6  # the rigid alignment satisfies every factor
    mq, _ = graph.poses_from_values(outcome.values)
    np.testing.assert_allclose(mq, seed_query, atol=1e-6)


def test_no_constraint_is_an_indeterminate_system_not_a_crash() -> None:
    query, reference = _scaled_pair(10, 0.0, 0.05)
    graph = MergedPoseGraph(query, reference, Config())
    outcome = graph.solve(np.zeros((0, 2), int), graph.values_from_poses(query.poses, reference.poses))
    assert outcome.values is None
    assert outcome.failed.startswith("indeterminate linear system")


def test_iteration_cap_marks_failure() -> None:
    # Start the query 30 m and 1 rad away from where its constraints put it: one iteration is
    # not enough to settle.
    query, reference = _scaled_pair(50, 0.02, 0.05)
    graph = MergedPoseGraph(query, reference, Config().replace(solver_max_iterations=1))
    far = se2.compose(np.array([30.0, -20.0, 1.0]), query.poses)
    outcome = graph.solve([[0, 0], [50, 50]], graph.values_from_poses(far, reference.poses))
    assert outcome.values is None
    assert "did not converge within 1 iterations" in outcome.failed
    assert graph.solves == 1


def test_values_shape_checked() -> None:
    query, reference = _scaled_pair(10, 0.0, 0.05)
    graph = MergedPoseGraph(query, reference, Config())
    with pytest.raises(ValueError, match="expected"):
        graph.values_from_poses(query.poses[:-1], reference.poses)


def test_long_free_tail_solves() -> None:
    """A query with 500 poses past its constraints: Cholesky's pivots can drown in roundoff on
    the tail's soft bending mode (seen on this very case); the solve must still succeed, and agree
    with a QR solve."""
    from deformap.testing.roads import road_pair

    rp = road_pair(900.0, shape="straight", query_range=(0.1, 0.8), query_shift_m=0.3, descriptor_noise=0.2, seed=1)
    config = Config()
    seed_query = se2.compose(se2.rigid_alignment(rp.query.poses[578], rp.reference.poses[668]), rp.query.poses)
    results = []
    for linear in ("MULTIFRONTAL_CHOLESKY", "MULTIFRONTAL_QR"):
        graph = MergedPoseGraph(rp.query, rp.reference, config, linear_solver=linear)
        outcome = graph.solve([[578, 668], [506, 596]], graph.values_from_poses(seed_query, rp.reference.poses))
        assert outcome.failed is None, outcome.failed
        assert graph.qr_retries <= 1
        results.append(graph.poses_from_values(outcome.values)[0])
    np.testing.assert_allclose(results[0], results[1], atol=1e-3)


def test_values_round_trip() -> None:
    query, reference = _scaled_pair(10, 0.01, 0.05)
    graph = MergedPoseGraph(query, reference, Config())
    moved = se2.compose(np.array([3.0, -2.0, 0.4]), query.poses)
    for ref in (reference.poses, reference.poses + 0.5):  # the cached reference part, and another
        for _ in range(2):
            q, r = graph.poses_from_values(graph.values_from_poses(moved, ref))
            np.testing.assert_allclose(q, moved, atol=1e-12)
            np.testing.assert_allclose(r, se2.compose(np.zeros(3), ref), atol=1e-12)
