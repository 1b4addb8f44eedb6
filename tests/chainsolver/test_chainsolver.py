"""The chain solver against gtsam: the Lie-group pieces, full solves on generated maps with 1 to
20 loops (and long free tails), and the handover to gtsam."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from deformap.geometry import lie2, se2
from deformap.chainsolver import ChainSolver, ChainValues
from deformap.config import Config
from deformap.maps import Map
from deformap.odometry import OdometryNoise, simulate_odometry
from deformap.posegraph import MergedPoseGraph

finite = st.floats(-50.0, 50.0, allow_nan=False)
angle = st.floats(-3.1, 3.1, allow_nan=False)


@settings(max_examples=40, deadline=None)
@given(vx=finite, vy=finite, w=st.one_of(angle, st.floats(-1e-3, 1e-3)))
def test_exp_log_and_jacobians_are_gtsams(vx: float, vy: float, w: float) -> None:
    xi = np.array([[vx, vy, w]])
    pose = gtsam.Pose2.Expmap(xi[0])
    # (gtsam rounds Exp to the identity's Jacobian below |w| ~ 1e-5: agreement to ~|v|·|w|/2.)
    # and its Expmap, like its Logmap, loses digits to cancellation for tiny nonzero w (|v|·eps/|w|).
    size = abs(vx) + abs(vy)
    tiny = 1e-15 * size / abs(w) if w else 0.0
    np.testing.assert_allclose(lie2.exp(xi)[0], [pose.x(), pose.y(), pose.theta()], atol=1e-8 * (1 + size) + tiny)
    # gtsam's Logmap loses digits to cancellation for tiny nonzero w (|v|·eps/|w|); ours does not.
    log_tol = 1e-8 * (1 + size) + tiny
    np.testing.assert_allclose(lie2.log(lie2.exp(xi))[0], gtsam.Pose2.Logmap(pose), atol=log_tol)
    np.testing.assert_allclose(lie2.log(lie2.exp(xi))[0], xi[0], atol=1e-9 * (1 + size))
    np.testing.assert_allclose(lie2.adjoint(xi)[0], gtsam.Pose2(vx, vy, w).AdjointMap(), atol=1e-12)
    jr = lie2.right_jacobian(xi)[0]
    np.testing.assert_allclose(jr @ lie2.right_jacobian_inverse(xi)[0], np.eye(3), atol=1e-9)
    # J_r by central differences: Exp(xi)⁻¹ ⊕ Exp(xi + d) ≈ Exp(J_r d).
    h = 1e-6
    numeric = np.column_stack([
        (lie2.log(lie2.between(lie2.exp(xi), lie2.exp(xi + h * e)))[0]
         - lie2.log(lie2.between(lie2.exp(xi), lie2.exp(xi - h * e)))[0]) / (2 * h)
        for e in np.eye(3)[:, None, :]
    ])
    np.testing.assert_allclose(numeric, jr, atol=1e-5 * max(1.0, abs(vx) + abs(vy)))


def test_right_jacobian_by_hand() -> None:
    # omega = pi/2, v = (2, 0): a = 2/pi, b = 2/pi; f = (pi/2 - 1)/(pi²/4), g = 1/(pi²/4).
    jr = lie2.right_jacobian(np.array([[2.0, 0.0, np.pi / 2]]))[0]
    a = 2 / np.pi
    f, g = (np.pi / 2 - 1) * 4 / np.pi**2, 4 / np.pi**2
    np.testing.assert_allclose(jr, [[a, a, 2 * f], [-a, a, 2 * g], [0, 0, 1]], atol=1e-12)


def _wiggly_truth(n: int, rng: np.random.Generator, start: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """A smooth random drive of n poses, 1 m apart, turning up to ~0.1 rad per metre."""
    turn = np.convolve(rng.normal(0.0, 0.08, n + 20), np.ones(20) / 20 ** 0.5, mode="same")[:n - 1]
    motions = np.column_stack([np.ones(n - 1), np.zeros(n - 1), turn])
    return se2.integrate(motions, np.array(start))


def _task(seed: int, loops: int, q_len: int = 300, r_len: int = 380, tail: float = 0.6):
    """Two noisy maps of one drive and ``loops`` true constraints in the query's first part,
    leaving the last ``tail`` of the query (and the reference's end) as free tails."""
    rng = np.random.default_rng(seed)
    truth = _wiggly_truth(r_len, rng)
    offset = int(rng.integers(10, 40))
    q_truth = truth[offset : offset + q_len] + np.array([0.3, -0.2, 0.01])
    noise = OdometryNoise(0.03, 0.02, 0.02)  # 3x the paper's: the loops bend the maps
    maps = []
    for name, t in (("query", q_truth), ("reference", truth)):
        odo, cov = simulate_odometry(t, noise, rng)
        desc = np.zeros((t.shape[0], 4), dtype=np.float32)
        maps.append(Map.from_odometry(name, odo, cov, desc, ground_truth=t))
    query, reference = maps
    span = int(q_len * (1 - tail))
    q_idx = np.sort(rng.choice(np.arange(5, span), size=loops, replace=False))
    constraints = np.column_stack([q_idx, q_idx + offset]).astype(np.int64)
    return query, reference, constraints


def _tight_gtsam(graph: MergedPoseGraph, constraints: np.ndarray, initial: gtsam.Values):
    """gtsam's Gauss-Newton run to a far tighter tolerance than the solver's: the true optimum."""
    params = gtsam.GaussNewtonParams()
    params.setRelativeErrorTol(1e-15)
    params.setAbsoluteErrorTol(1e-15)
    params.setMaxIterations(200)
    params.setLinearSolverType("MULTIFRONTAL_QR")
    result = gtsam.GaussNewtonOptimizer(graph.graph_with(constraints), initial, params).optimize()
    return graph.poses_from_values(result)


@pytest.mark.parametrize("loops", [1, 2, 3, 5, 8, 13, 20])
def test_chain_solve_equals_gtsam_optimum(loops: int) -> None:
    query, reference, constraints = _task(100 + loops, loops)
    config = Config()
    graph = MergedPoseGraph(query, reference, config)
    assert graph.use_chain
    # Start from the rigid alignment of the first constraint, as a seed's child does.
    q0, r0 = constraints[0]
    start = se2.compose(se2.rigid_alignment(query.poses[q0], reference.poses[r0]), query.poses)
    start = se2.compose(np.array([0.5, -0.3, 0.02]), start)  # not at the optimum of one loop either
    outcome = graph.solve(constraints, graph.values_from_poses(start, reference.poses))
    assert outcome.failed is None, outcome.failed
    assert outcome.solver == "chain"
    assert isinstance(outcome.values, ChainValues)
    mq, mr = graph.poses_from_values(outcome.values)
    tq, tr = _tight_gtsam(graph, constraints, graph.gtsam_values(start, reference.poses))
    assert np.abs(mq[:, :2] - tq[:, :2]).max() < 1e-3
    assert np.abs(mr[:, :2] - tr[:, :2]).max() < 1e-3
    assert np.abs(se2.wrap_angle(mq[:, 2] - tq[:, 2])).max() < 1e-5
    # The solve moved the query (its start is 0.5 m off), and the gauge holds.
    assert np.abs(mq[:, :2] - start[:, :2]).max() > 0.2
    np.testing.assert_allclose(mr[0], reference.poses[0], atol=1e-6)
    # The same error as gtsam's graph at the chain solver's poses.
    gtsam_error = graph.graph_with(constraints).error(graph.gtsam_values(mq, mr))
    assert outcome.final_error == pytest.approx(gtsam_error, rel=1e-6, abs=1e-6)


def test_chain_iterates_like_gtsam() -> None:
    """Same iterations and errors as gtsam's Gauss-Newton loop on the same graph."""
    query, reference, constraints = _task(7, 6, tail=0.3)
    start = se2.compose(se2.rigid_alignment(query.poses[constraints[0, 0]], reference.poses[constraints[0, 1]]),
                        query.poses)
    chain = MergedPoseGraph(query, reference, Config())
    ref = MergedPoseGraph(query, reference, Config().replace(solver="gtsam"))
    a = chain.solve(constraints, chain.values_from_poses(start, reference.poses))
    b = ref.solve(constraints, ref.values_from_poses(start, reference.poses))
    assert (a.solver, b.solver) == ("chain", "gtsam")
    assert a.iterations == b.iterations
    assert a.initial_error == pytest.approx(b.initial_error, rel=1e-9)
    assert a.final_error == pytest.approx(b.final_error, rel=1e-6)


def test_free_ends_and_initial_values_off_the_odometry() -> None:
    """Initial poses that do not follow the odometry (an estimate from elsewhere): the free ends
    still end at zero odometry residual, as gtsam's optimum has them."""
    query, reference, constraints = _task(11, 4, tail=0.7)
    rng = np.random.default_rng(3)
    start = se2.compose(se2.rigid_alignment(query.poses[constraints[0, 0]], reference.poses[constraints[0, 1]]),
                        query.poses)
    start = start + rng.normal(0, [0.2, 0.2, 0.005], start.shape)
    ref_start = reference.poses + rng.normal(0, [0.2, 0.2, 0.005], reference.poses.shape)
    ref_start[0] = reference.poses[0]
    graph = MergedPoseGraph(query, reference, Config())
    outcome = graph.solve(constraints, graph.values_from_poses(start, ref_start))
    assert outcome.failed is None and outcome.solver == "chain"
    mq, mr = graph.poses_from_values(outcome.values)
    tq, tr = _tight_gtsam(graph, constraints, graph.gtsam_values(start, ref_start))
    assert np.abs(mq[:, :2] - tq[:, :2]).max() < 1e-3
    assert np.abs(mr[:, :2] - tr[:, :2]).max() < 1e-3
    np.testing.assert_allclose(se2.relative_motions(mq[-50:]), query.odometry[-49:], atol=1e-9)


def test_failure_hands_over_to_gtsam(monkeypatch) -> None:
    query, reference, constraints = _task(5, 3)
    start = se2.compose(se2.rigid_alignment(query.poses[constraints[0, 0]], reference.poses[constraints[0, 1]]),
                        query.poses)
    graph = MergedPoseGraph(query, reference, Config())
    monkeypatch.setattr(ChainSolver, "_step", lambda self, plan, x, *a: (x, ["indeterminate"] * len(plan.plans)))
    outcome = graph.solve(constraints, graph.values_from_poses(start, reference.poses))
    assert outcome.solver == "gtsam" and outcome.failed is None
    assert graph.handovers == 1
    assert isinstance(outcome.values, gtsam.Values)
    # Values of either kind are accepted downstream.
    mq, mr = graph.poses_from_values(outcome.values)
    monkeypatch.undo()
    again = graph.solve(np.vstack([constraints, [[200, 200 + 0]]]), outcome.values)
    assert again.solver == "chain"
    tq, _ = _tight_gtsam(graph, constraints, graph.gtsam_values(start, reference.poses))
    assert np.abs(mq[:, :2] - tq[:, :2]).max() < 1e-3


@pytest.mark.parametrize("handover", [("max-iterations",), ()])
def test_iteration_cap_handover_is_selectable(handover) -> None:
    query, reference, constraints = _task(5, 3)
    far = se2.compose(np.array([30.0, -20.0, 1.0]), query.poses)
    graph = MergedPoseGraph(query, reference, Config().replace(solver_max_iterations=1, solver_handover=handover))
    outcome = graph.solve(constraints, graph.values_from_poses(far, reference.poses))
    assert outcome.values is None
    assert "did not converge within 1 iterations" in outcome.failed
    assert outcome.solver == ("gtsam" if handover else "chain")
    assert graph.handovers == (1 if handover else 0)


def test_gtsam_solver_selectable_and_config_checked() -> None:
    query, reference, _ = _task(5, 3)
    graph = MergedPoseGraph(query, reference, Config().replace(solver="gtsam"))
    assert not graph.use_chain
    assert isinstance(graph.values_from_poses(query.poses, reference.poses), gtsam.Values)
    lm = MergedPoseGraph(query, reference, Config().replace(solver_optimizer="levenberg-marquardt"))
    assert not lm.use_chain  # Levenberg-Marquardt stays gtsam's
    from deformap.errors import ConfigError

    with pytest.raises(ConfigError, match="'solver.kind'"):
        Config().replace(solver="ceres")
    with pytest.raises(ConfigError, match="'solver.handover'"):
        Config().replace(solver_handover=("always",))
    assert Config.from_dict(Config().to_dict()) == Config()


def test_large_reduced_system_takes_the_sparse_path(monkeypatch) -> None:
    """Many loops (a method that adds hundreds) solve through the sparse path to gtsam's optimum."""
    import deformap.chainsolver.banded as bd
    import deformap.chainsolver.reduced as cs

    query, reference, constraints = _task(21, 20)
    monkeypatch.setattr(cs, "DENSE_MAX_UNKNOWNS", 30)  # 20 loops: 3·(2·20 - 1) = 117 unknowns
    start = se2.compose(se2.rigid_alignment(query.poses[constraints[0, 0]], reference.poses[constraints[0, 1]]),
                        query.poses)
    graph = MergedPoseGraph(query, reference, Config())
    outcome = graph.solve(constraints, graph.values_from_poses(start, reference.poses))
    assert outcome.failed is None and outcome.solver == "chain"
    mq, mr = graph.poses_from_values(outcome.values)
    tq, tr = _tight_gtsam(graph, constraints, graph.gtsam_values(start, reference.poses))
    assert np.abs(mq[:, :2] - tq[:, :2]).max() < 1e-3 and np.abs(mr[:, :2] - tr[:, :2]).max() < 1e-3


def test_banded_solve_equals_the_sparse_lu(monkeypatch) -> None:
    """The banded Cholesky of a large reduced system (after its reverse Cuthill-McKee ordering)
    gives the general sparse LU's steps: the same iterations and optimum."""
    import deformap.chainsolver.banded as bd
    import deformap.chainsolver.reduced as cs

    query, reference, constraints = _task(21, 20)
    monkeypatch.setattr(cs, "DENSE_MAX_UNKNOWNS", 30)
    start = se2.compose(se2.rigid_alignment(query.poses[constraints[0, 0]], reference.poses[constraints[0, 1]]),
                        query.poses)
    graph = MergedPoseGraph(query, reference, Config())
    initial = graph.values_from_poses(start, reference.poses)
    plan = cs.Plan(constraints, graph.chain.query, graph.chain.reference, graph.chain.loop_info,
                    graph.chain.loop_cov, graph.chain.loop_diagonal)
    assert plan.dim > 30 and plan.band is not None  # the band path is taken
    banded = graph.chain.solve(constraints, initial)
    monkeypatch.setattr(bd, "BAND_MAX_WIDTH", -1)  # every band too wide: the sparse LU
    lu = graph.chain.solve(constraints, initial)
    assert banded.kind == lu.kind == "ok" and banded.iterations == lu.iterations
    assert abs(banded.final_error - lu.final_error) <= 1e-9 * max(1.0, lu.final_error)
    assert np.abs(banded.values.query - lu.values.query).max() < 1e-9
    assert np.abs(banded.values.reference - lu.values.reference).max() < 1e-9


def test_symmetric_inverse_matches_numpy() -> None:
    import deformap.chainsolver.reduced as cs

    rng = np.random.default_rng(4)
    a = rng.normal(size=(50, 3, 3))
    m = a @ a.transpose(0, 2, 1) + 0.1 * np.eye(3)
    assert np.allclose(cs.inverse_sym3(m), np.linalg.inv(m), rtol=1e-9, atol=1e-12)
    m[3] = 0.0
    assert cs.inverse_sym3(m) is None


@pytest.mark.parametrize("line_search", [True, False])
def test_line_search_halves_a_step_that_raises_the_error(monkeypatch, line_search) -> None:
    # Every Gauss-Newton step made 3x too long (the overshoot of a step taken far from the
    # optimum): plain Gauss-Newton's error goes up again and the chain solver gives up; the line search
    # halves each step until it lowers the error, so the error falls at every iteration and the
    # solve ends where gtsam's (unscaled) Gauss-Newton does.
    query, reference, constraints = _task(7, 6, tail=0.3)
    start = se2.compose(se2.rigid_alignment(query.poses[constraints[0, 0]], reference.poses[constraints[0, 1]]),
                        query.poses)
    start = se2.compose(np.array([2.0, -1.0, 0.05]), start)
    config = Config().replace(solver=Config().solver.replace(line_search=line_search, max_iterations=30))
    graph = MergedPoseGraph(query, reference, config)
    step = ChainSolver._step
    errors: list[float] = []
    original = ChainSolver._line_search

    def overshoot(self, *args):
        d, status = step(self, *args)
        return 3.0 * d, status

    def record(self, *args):
        out = original(self, *args)
        errors.append(float(out.error[0]))
        return out

    monkeypatch.setattr(ChainSolver, "_step", overshoot)
    monkeypatch.setattr(ChainSolver, "_line_search", record)
    outcome = graph.solve(constraints, graph.values_from_poses(start, reference.poses))
    if not line_search:
        # The chain solver's iterations went up again and it gave up (failed, or handed over to gtsam).
        assert max(errors[1:]) > min(errors)
        assert outcome.values is None or (outcome.solver == "gtsam" and graph.handovers == 1)
        return
    assert outcome.failed is None and outcome.solver == "chain"
    assert all(b <= a for a, b in zip(errors, errors[1:]))
    # Settled (by the solver's relative tolerance) within a few centimetres of the optimum.
    mq, mr = graph.poses_from_values(outcome.values)
    tq, tr = _tight_gtsam(graph, constraints, graph.gtsam_values(start, reference.poses))
    assert np.abs(mq[:, :2] - tq[:, :2]).max() < 0.05
    assert np.abs(mr[:, :2] - tr[:, :2]).max() < 0.05
    optimum = graph.graph_with(constraints).error(graph.gtsam_values(tq, tr))
    assert optimum <= outcome.final_error <= 1.01 * optimum


def test_line_search_takes_the_whole_step_near_the_optimum() -> None:
    # Where Gauss-Newton lowers the error at every step (a start near the optimum), the line
    # search changes nothing: the same iterations and error as without it.
    query, reference, constraints = _task(7, 6, tail=0.3)
    start = se2.compose(se2.rigid_alignment(query.poses[constraints[0, 0]], reference.poses[constraints[0, 1]]),
                        query.poses)
    outcomes = []
    for line_search in (True, False):
        config = Config().replace(solver=Config().solver.replace(line_search=line_search))
        graph = MergedPoseGraph(query, reference, config)
        outcomes.append(graph.solve(constraints, graph.values_from_poses(start, reference.poses)))
    assert outcomes[0].iterations == outcomes[1].iterations
    assert outcomes[0].final_error == outcomes[1].final_error
