"""Down-sampling, co-visibility, loop-less extraction, view overlap and pair selection."""

from __future__ import annotations

import numpy as np
import pytest

from deformap.experiment.tasks import (
    CoVisibility,
    downsample_by_distance,
    first_loop_partner,
    has_large_loop,
    loopless_segments,
    maximal_loopless_stops,
    select_pairs,
    separated_in_travel,
    view_overlaps,
)
from deformap.testing.bench import circuit_poses

RECT = [(0, 0), (100, 0), (100, 50), (0, 50)]  # 300 m perimeter, driven anticlockwise from (0, 0)


def line(x0: float, n: int, heading: float = 0.0, step: float = 1.0) -> np.ndarray:
    x = x0 + step * np.arange(n) * (1 if heading == 0.0 else -1)
    return np.column_stack([x, np.zeros(n), np.full(n, heading)])


def test_downsample_keeps_one_pose_per_metre() -> None:
    poses = line(0.0, 41, step=0.25)  # 10 m in 0.25 m steps
    assert downsample_by_distance(poses, 1.0).tolist() == list(range(0, 41, 4))


def test_downsample_collapses_a_stop() -> None:
    poses = np.vstack([line(0.0, 3), np.tile([[2.0, 0.0, 0.0]], (5, 1)), line(3.0, 2)])
    assert downsample_by_distance(poses, 1.0).tolist() == [0, 1, 2, 8, 9]
    with pytest.raises(ValueError):
        downsample_by_distance(poses, 0.0)


def test_covisibility_rule_distance_and_heading() -> None:
    a = np.array([[0.0, 0.0, 0.0]])
    b = np.array([[9.0, 0.0, 0.0], [11.0, 0.0, 0.0], [0.0, 0.0, np.pi], [0.0, 1.0, np.radians(40)],
                  [0.0, 1.0, np.radians(50)]])
    assert CoVisibility(10.0, np.radians(45)).pairs(a, b).tolist() == [[0, 0], [0, 3]]
    with pytest.raises(ValueError):
        CoVisibility(0.0)


def test_first_lap_of_a_rectangle_is_the_maximal_loopless_map() -> None:
    poses = circuit_poses(RECT, laps=1.5)
    covis = CoVisibility(10.0, np.radians(45))
    # pose 0 at (0, 0) facing east first sees its own place again a lap (300 m) later
    assert first_loop_partner(poses, covis, 100.0)[0] == 300
    assert maximal_loopless_stops(poses, covis, 100.0)[0] == 300
    assert not has_large_loop(poses[:300], covis, 100.0)
    assert has_large_loop(poses[:301], covis, 100.0)
    # a revisit closer than the loop travel is no large loop
    assert not has_large_loop(poses[:301], covis, 350.0)


def test_loopless_segments_are_loopless_and_maximal() -> None:
    poses = circuit_poses(RECT, laps=2.0)
    covis = CoVisibility(10.0, np.radians(45))
    segs = loopless_segments(poses, covis, 100.0, stride_m=50.0, min_length_m=100.0, max_length_m=1000.0)
    assert segs.shape[0] >= 4
    assert segs[0].tolist() == [0, 300]
    for start, stop in segs:
        assert not has_large_loop(poses[start:stop], covis, 100.0)
        assert stop == len(poses) or has_large_loop(poses[start:stop + 1], covis, 100.0)
    capped = loopless_segments(poses, covis, 100.0, stride_m=50.0, min_length_m=100.0, max_length_m=120.0)
    assert np.all(capped[:, 1] - capped[:, 0] <= 121)


def test_segments_never_span_two_runs() -> None:
    poses = line(0.0, 300)
    run = np.repeat([0, 1], [120, 180])
    segs = loopless_segments(poses, CoVisibility(), 100.0, 50.0, 10.0, 1000.0, run=run)
    # starts every 50 m; those cut by the same run end or the track end are nested repeats
    assert segs.tolist() == [[0, 120], [150, 300]]


def test_view_overlap_of_a_shared_stretch() -> None:
    reference = line(0.0, 100)
    query = line(20.0, 40)  # x = 20..59, same direction
    covis = CoVisibility(10.0, np.radians(45))
    travel = np.arange(100.0)
    ov = view_overlaps(np.array([[0, 40]]), np.array([[0, 100], [0, 30], [80, 100]]), covis.pairs(query, reference), travel)
    # reference poses 11..68 see the query (|dx| < 10): 57 m; restricted to 0..29: 11..29; none in 80..99
    assert ov.tolist() == [[57.0, 18.0, 0.0]]
    opposite = np.column_stack([query[:, 0], query[:, 1], np.full(40, np.pi)])
    assert view_overlaps(np.array([[0, 40]]), np.array([[0, 100]]), covis.pairs(opposite, reference), travel)[0, 0] == 0.0


def test_select_pairs_orders_excludes_zero_and_skips_repeats() -> None:
    q = np.array([[0, 100], [5, 100], [200, 300]])
    r = np.array([[0, 100], [300, 400]])
    overlaps = np.array([[50.0, 0.0], [49.0, 10.0], [20.0, 30.0]])
    chosen = select_pairs(q, r, overlaps, count=10)
    # (1, 0) repeats (0, 0): both its maps share > 50 % of their poses with the chosen pair
    assert chosen == [(0, 0, 50.0), (2, 1, 30.0), (2, 0, 20.0), (1, 1, 10.0)]
    assert select_pairs(q, r, overlaps, count=2) == [(0, 0, 50.0), (2, 1, 30.0)]
    allowed = np.array([[False, True], [True, True], [True, True]])
    assert select_pairs(q, r, overlaps, count=1, allowed=allowed) == [(1, 0, 49.0)]


def test_separated_in_travel() -> None:
    travel = np.arange(1000.0)
    q = np.array([[0, 100], [500, 600]])
    r = np.array([[150, 250], [250, 350]])
    assert separated_in_travel(q, r, travel, 100.0).tolist() == [[False, True], [True, True]]
