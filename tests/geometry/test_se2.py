"""SE(2) algebra: hand-checked values and group laws (hypothesis)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from deformap.geometry import se2

coord = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)
angle = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)
pose = st.tuples(coord, coord, angle).map(np.array)
pose_batch = st.integers(1, 8).flatmap(
    lambda n: st.tuples(
        arrays(np.float64, (n, 2), elements=coord), arrays(np.float64, (n, 1), elements=angle)
    ).map(lambda t: np.hstack(t))
)


def assert_pose_close(a: np.ndarray, b: np.ndarray, tol: float = 1e-6) -> None:
    a, b = np.asarray(a), np.asarray(b)
    np.testing.assert_allclose(a[..., :2], b[..., :2], atol=tol * (1 + np.abs(b[..., :2]).max()))
    np.testing.assert_allclose(se2.wrap_angle(a[..., 2] - b[..., 2]), 0.0, atol=1e-8)


def test_compose_hand_checked() -> None:
    # Pose at (1, 2) facing +90°; a step 3 m ahead lands at (1, 5), still facing +90°.
    out = se2.compose([1.0, 2.0, np.pi / 2], [3.0, 0.0, 0.0])
    np.testing.assert_allclose(out, [1.0, 5.0, np.pi / 2], atol=1e-12)
    # A step 1 m to the left (local +y) of a pose facing +90° goes to world -x.
    np.testing.assert_allclose(se2.compose([0, 0, np.pi / 2], [0, 1, 0])[:2], [-1, 0], atol=1e-12)


def test_between_hand_checked() -> None:
    # b = (2, 2) seen from a = (1, 1) facing +90°: 1 m ahead, 1 m to the right.
    np.testing.assert_allclose(se2.between([1, 1, np.pi / 2], [2, 2, np.pi / 2]), [1.0, -1.0, 0.0], atol=1e-12)


def test_inverse_hand_checked() -> None:
    # The inverse of a pure translation is the opposite translation.
    np.testing.assert_allclose(se2.inverse([3.0, -4.0, 0.0]), [-3.0, 4.0, 0.0], atol=1e-12)
    # Facing +90° at (0, 2): the world origin is 2 m straight behind the pose, i.e. local (-2, 0).
    np.testing.assert_allclose(se2.inverse([0.0, 2.0, np.pi / 2])[:2], [-2.0, 0.0], atol=1e-12)


def test_wrap_angle_range() -> None:
    np.testing.assert_allclose(se2.wrap_angle([np.pi, -np.pi, 3 * np.pi, 0.5]), [-np.pi, -np.pi, -np.pi, 0.5])


def test_transform_points_hand_checked() -> None:
    pts = se2.transform_points([1.0, 0.0, np.pi], [[1.0, 0.0], [0.0, 1.0]])
    np.testing.assert_allclose(pts, [[0.0, 0.0], [1.0, -1.0]], atol=1e-12)


def test_travel_distance_hand_checked() -> None:
    poses = np.array([[0, 0, 0], [3, 4, 0], [3, 10, 0]], dtype=float)
    np.testing.assert_allclose(se2.travel_distance(poses), [0, 5, 11])
    assert se2.travel_distance(np.zeros((0, 3))).shape == (0,)


def test_rigid_alignment_maps_query_pose_onto_reference_pose() -> None:
    t = se2.rigid_alignment([1, 2, 0.3], [-5, 7, 2.0])
    np.testing.assert_allclose(se2.compose(t, [1, 2, 0.3]), [-5, 7, 2.0], atol=1e-12)


def test_shape_errors() -> None:
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        se2.compose(np.zeros(2), np.zeros(3))
    with pytest.raises(ValueError, match="points"):
        se2.transform_points(np.zeros(3), np.zeros(3))


@given(pose, pose, pose)
def test_compose_is_associative(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> None:
    assert_pose_close(se2.compose(se2.compose(a, b), c), se2.compose(a, se2.compose(b, c)), tol=1e-9)


@given(pose)
def test_inverse_gives_identity(a: np.ndarray) -> None:
    assert_pose_close(se2.compose(a, se2.inverse(a)), np.zeros(3), tol=1e-9)
    assert_pose_close(se2.compose(se2.inverse(a), a), np.zeros(3), tol=1e-9)


@given(pose, pose)
def test_between_round_trip(a: np.ndarray, b: np.ndarray) -> None:
    assert_pose_close(se2.compose(a, se2.between(a, b)), b, tol=1e-9)


@given(pose, st.tuples(coord, coord).map(np.array))
def test_transform_points_matches_compose(a: np.ndarray, p: np.ndarray) -> None:
    np.testing.assert_allclose(
        se2.transform_points(a, p), se2.compose(a, np.array([p[0], p[1], 0.0]))[:2], atol=1e-6
    )


@settings(max_examples=50)
@given(pose_batch)
def test_integrate_inverts_relative_motions(poses: np.ndarray) -> None:
    back = se2.integrate(se2.relative_motions(poses), start=poses[0])
    assert_pose_close(back, poses, tol=1e-8)


@given(angle)
def test_wrap_angle_is_idempotent_and_equivalent(theta: float) -> None:
    w = se2.wrap_angle(theta)
    assert -np.pi <= w < np.pi
    assert se2.wrap_angle(w) == pytest.approx(w)
    assert np.cos(w) == pytest.approx(np.cos(theta), abs=1e-9)
    assert np.sin(w) == pytest.approx(np.sin(theta), abs=1e-9)


def test_adjoint_and_logmap_match_gtsam() -> None:
    import gtsam

    rng = np.random.default_rng(0)
    poses = np.column_stack([rng.uniform(-50, 50, (20, 2)), rng.uniform(-3.1, 3.1, 20)])
    poses[0] = [3.0, -2.0, 1e-9]  # the small-angle series
    for p, ad, log in zip(poses, se2.adjoint(poses), se2.logmap(poses)):
        np.testing.assert_allclose(ad, gtsam.Pose2(*p).AdjointMap(), atol=1e-12)
        np.testing.assert_allclose(log, gtsam.Pose2.Logmap(gtsam.Pose2(*p)), atol=1e-9)


def test_adjoint_moves_a_local_perturbation_to_the_parent_frame() -> None:
    # Pose at (2, 0) facing +90°: a local step 1 m ahead is +y in the parent frame, and a small
    # local turn ω seen from the parent origin also shifts the pose by ω·(0, -2).
    ad = se2.adjoint([2.0, 0.0, np.pi / 2])
    np.testing.assert_allclose(ad @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(ad @ [0.0, 0.0, 1.0], [0.0, -2.0, 1.0], atol=1e-12)
