"""Consistency, scores and pose correspondences on hand-placed poses."""

from __future__ import annotations

import numpy as np

from deformap.scoring import (
    NO_MATCH,
    consistency_score,
    consistent,
    correspondence_pairs,
    pair_distances,
    pose_correspondences,
)

# Reference poses at x = 0, 20, 40 on the x axis; query poses at x = 3, 25, 100.
REF = np.array([[0, 0, 0], [20, 0, 0], [40, 0, 0]], dtype=float)
QRY = np.array([[3, 0, 1], [25, 0, 0], [100, 0, 0]], dtype=float)


def test_pair_distances_and_consistency() -> None:
    pairs = [[0, 0], [1, 1], [2, 2], [0, 1]]
    np.testing.assert_allclose(pair_distances(QRY, REF, pairs), [3, 5, 60, 17])
    np.testing.assert_array_equal(consistent(QRY, REF, pairs, 10.0), [True, True, False, False])
    assert consistency_score(QRY, REF, pairs, 10.0) == 2
    # The radius is strict: a pair exactly D apart is not consistent.
    assert consistency_score(QRY, REF, [[1, 1]], 5.0) == 0


def test_empty_pairs() -> None:
    assert consistent(QRY, REF, np.zeros((0, 2), int), 10.0).shape == (0,)
    assert consistency_score(QRY, REF, [], 10.0) == 0


def test_pose_correspondences_nearest_within_radius() -> None:
    # q0 (x=3) -> r0 at 3 m; q1 (x=25) -> r1 at 5 m; q2 (x=100) has no reference within 10 m.
    np.testing.assert_array_equal(pose_correspondences(QRY, REF, 10.0), [0, 1, NO_MATCH])
    np.testing.assert_array_equal(pose_correspondences(QRY, REF, 4.0), [0, NO_MATCH, NO_MATCH])


def test_correspondence_pairs_drops_no_match() -> None:
    np.testing.assert_array_equal(correspondence_pairs([2, -1, 0]), [[0, 2], [2, 0]])
    assert correspondence_pairs([-1, -1]).shape == (0, 2)


def test_pose_correspondences_of_one_session_are_its_revisits() -> None:
    # 1.5 laps of a 40 m x 10 m rectangle, a pose a metre (100 m round): pose i and i + 100 are one
    # place. Without the travel rule every pose's nearest pose is itself or its twin; with it
    # (poses more than 50 m apart in travel) pose 0 is 100, 49 is 149, 120 is 20, and pose 60,
    # on the top side driven once and 10 m from the bottom one, has none within 5 m.
    from deformap.testing.bench import circuit_poses

    lapped = circuit_poses([(0, 0), (40, 0), (40, 10), (0, 10)], laps=1.5)
    c = pose_correspondences(lapped, lapped, 5.0, apart_in_travel_m=50.0)
    assert (c[0], c[49], c[120], c[149], c[60]) == (100, 149, 20, 49, -1)
    matched = np.flatnonzero(c >= 0)
    assert (np.abs(matched - c[matched]) > 50).all()  # a metre of travel a pose
    assert pose_correspondences(lapped, lapped, 5.0)[2] == 2
