"""Tests of the synthetic campus road network."""

from __future__ import annotations

import numpy as np
import pytest

from deformap.errors import ConfigError
from deformap.synthetic.roads import RoadParams, build_roads, resample_polyline


def _network(seed: int = 0, **kw):
    return build_roads(RoadParams(**kw), np.random.default_rng(seed))


def test_resample_polyline_hand_checked():
    pts = resample_polyline(np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 5.0]]), 1.0)
    assert len(pts) == 16  # 15 m of polyline at 1 m steps, both ends kept
    np.testing.assert_allclose(pts[0], [0.0, 0.0])
    np.testing.assert_allclose(pts[10], [10.0, 0.0])
    np.testing.assert_allclose(pts[-1], [10.0, 5.0])
    np.testing.assert_allclose(np.linalg.norm(np.diff(pts, axis=0), axis=1), 1.0)


def test_network_is_a_campus_of_about_one_km():
    net = _network()
    lo, hi = net.nodes.min(axis=0), net.nodes.max(axis=0)
    assert np.all(hi - lo > 850) and np.all(hi - lo < 1150)
    assert len(net.nodes) == 25
    assert 30 <= len(net.roads) <= 42
    assert 7000 < net.total_length_m() < 12000


def test_every_intersection_has_two_roads_and_some_have_more():
    net = _network()
    deg = net.degrees()
    assert deg.min() >= 2
    assert (deg >= 3).sum() >= 10
    assert (deg == 4).any()


def test_network_is_connected():
    net = _network(seed=3)
    reached, frontier = {0}, [0]
    while frontier:
        v = frontier.pop()
        for e in net.incident(v):
            r = net.roads[e]
            for w in (r.start, r.end):
                if w not in reached:
                    reached.add(w)
                    frontier.append(w)
    assert reached == set(range(len(net.nodes)))


def test_roads_end_at_their_intersections_with_metre_spacing():
    net = _network()
    for r in net.roads:
        np.testing.assert_allclose(r.points[0], net.nodes[r.start])
        np.testing.assert_allclose(r.points[-1], net.nodes[r.end])
        step = np.linalg.norm(np.diff(r.points, axis=0), axis=1)
        assert step.min() > 0.95 and step.max() < 1.05


def test_some_roads_are_curved_and_some_straight():
    net = _network()
    ratio = np.array([r.length_m / np.linalg.norm(r.points[-1] - r.points[0]) for r in net.roads])
    assert (ratio > 1.01).sum() >= 5
    assert (ratio < 1.0001).sum() >= 5


def test_polyline_reverses_for_backward_driving():
    net = _network()
    np.testing.assert_array_equal(net.polyline(0, forward=False), net.roads[0].points[::-1])


def test_same_seed_same_network_other_seed_differs():
    a, b, c = _network(5), _network(5), _network(6)
    np.testing.assert_array_equal(a.nodes, b.nodes)
    assert all(np.array_equal(x.points, y.points) for x, y in zip(a.roads, b.roads))
    assert not np.allclose(a.nodes, c.nodes)


@pytest.mark.parametrize("bad", [{"grid_size": 2}, {"extent_m": 0.0}, {"removed_fraction": 1.5}, {"jitter_m": -1.0}])
def test_bad_parameters_raise(bad):
    with pytest.raises(ConfigError):
        RoadParams(**bad)
