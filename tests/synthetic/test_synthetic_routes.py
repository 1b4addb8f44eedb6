"""Tests of the sessions' routes through the synthetic campus."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree

from deformap.errors import ConfigError
from deformap.geometry.se2 import wrap_angle
from deformap.synthetic.roads import Road, RoadNetwork, RoadParams, build_roads, resample_polyline
from deformap.synthetic.routes import RouteParams, build_routes, shared_streets, trace


def _routes(seed: int = 0):
    rng = np.random.default_rng(seed)
    net = build_roads(RoadParams(), rng)
    return net, build_routes(net, RouteParams(), rng)


@pytest.fixture(scope="module")
def campus():
    return _routes(0)


def _near(a: np.ndarray, b: np.ndarray, radius: float = 6.0) -> tuple[int, int]:
    """(poses of a with a pose of b within radius in the same direction, in the opposite direction)."""
    tree = cKDTree(b[:, :2])
    same = opp = 0
    for i, nbrs in enumerate(tree.query_ball_point(a[:, :2], radius)):
        if not nbrs:
            continue
        dth = np.abs(wrap_angle(b[nbrs, 2] - a[i, 2]))
        same += bool((dth < np.pi / 4).any())
        opp += bool((dth > 3 * np.pi / 4).any())
    return same, opp


def test_pose_counts_are_the_papers_and_spacing_is_one_metre(campus):
    _, routes = campus
    assert [r.name for r in routes] == ["01", "03", "08", "11"]
    assert [r.season for r in routes] == [0, 1, 2, 3]
    assert [len(r.poses) for r in routes] == [2618, 2632, 2410, 2450]
    for r in routes:
        step = np.linalg.norm(np.diff(r.poses[:, :2], axis=0), axis=1)
        assert step.min() > 0.95 and step.max() < 1.02
        assert 2400 < r.length_m() < 2700


def test_heading_follows_the_path_and_turns_smoothly(campus):
    _, routes = campus
    for r in routes:
        step = np.diff(r.poses[:, :2], axis=0)
        direction = np.arctan2(step[:, 1], step[:, 0])
        assert np.abs(wrap_angle(direction - r.poses[:-1, 2])).max() < 0.3
        turn = np.abs(wrap_angle(np.diff(r.poses[:, 2])))
        assert turn.max() < 0.3  # rad per metre: no jumps, corners are rounded
        assert turn.sum() > 2 * np.pi  # but it does turn: curves and intersections


def test_routes_stay_on_the_roads(campus):
    net, routes = campus
    tree = cKDTree(np.concatenate([r.points for r in net.roads]))
    for r in routes:
        dist, _ = tree.query(r.poses[:, :2])
        assert dist.max() < 6.0  # right-hand lane 2 m off the centre, corners cut a little


def test_routes_share_streets_in_both_directions(campus):
    _, routes = campus
    same_pairs = opp_pairs = 0
    for i in range(len(routes)):
        for j in range(i + 1, len(routes)):
            same, opp = _near(routes[i].poses, routes[j].poses)
            same_pairs += same > 100
            opp_pairs += opp > 100
    assert same_pairs >= 2
    assert opp_pairs >= 1
    # Streets agree with the pose-level check.
    s, o = shared_streets(routes[0].streets, routes[1].streets)
    assert s or o


def test_each_route_revisits_some_of_its_own_streets(campus):
    _, routes = campus
    for r in routes:
        tree = cKDTree(r.poses[:, :2])
        revisited = 0
        for i, nbrs in enumerate(tree.query_ball_point(r.poses[:, :2], 6.0)):
            revisited += any(abs(j - i) > 150 for j in nbrs)
        assert revisited >= 50, r.name


def test_same_seed_same_routes_other_seed_differs():
    _, a = _routes(3)
    _, b = _routes(3)
    _, c = _routes(4)
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x.poses, y.poses)
        assert x.streets == y.streets
    assert not np.allclose(a[0].poses[:100], c[0].poses[:100])


def test_shared_streets_hand_checked():
    same, opp = shared_streets([(1, True), (2, True), (3, False)], [(2, True), (3, True), (4, True)])
    assert same == {2}
    assert opp == {3}


def test_trace_drives_on_the_right_lane():
    nodes = np.array([[0.0, 0.0], [100.0, 0.0], [200.0, 0.0]])
    roads = (Road(0, 1, resample_polyline(nodes[:2], 1.0)), Road(1, 2, resample_polyline(nodes[1:], 1.0)))
    net = RoadNetwork(nodes=nodes, roads=roads)
    east = trace(net, [(0, True), (1, True)], 150, RouteParams())
    np.testing.assert_allclose(east[20:130, 1], -2.0, atol=1e-6)  # right of travel when heading east
    np.testing.assert_allclose(east[20:130, 2], 0.0, atol=1e-6)
    west = trace(net, [(1, False), (0, False)], 150, RouteParams())
    np.testing.assert_allclose(west[20:130, 1], 2.0, atol=1e-6)
    np.testing.assert_allclose(np.abs(west[20:130, 2]), np.pi, atol=1e-6)
    with pytest.raises(ConfigError):
        trace(net, [(0, True)], 500, RouteParams())


def test_bad_parameters_raise():
    with pytest.raises(ConfigError):
        RouteParams(names=("a", "b"), poses=(100,))
    with pytest.raises(ConfigError):
        RouteParams(poses=(1, 2000, 2000, 2000))
    with pytest.raises(ConfigError):
        RouteParams(names=("a", "a", "b", "c"))
