"""Judging whole-session matches (deformap.session_evaluation): street sharing, verdict truth, the
verdict fallback, the ATE of each map aligned alone and the shape ceiling, on hand-made poses."""

from __future__ import annotations

import math

import numpy as np
import pytest

from deformap.geometry import se2
from deformap.config import Config
from deformap.maps import Map
from deformap.odometry import exact_odometry, simulate_odometry
from deformap.session_evaluation import (
    MATCH,
    NO_MATCH,
    PARTIAL,
    SHARES_A_STREET,
    SHARES_NO_STREET,
    aligned_alone,
    ground_truth_loops,
    same_way_loops,
    judge_verdict,
    map_shape_errors,
    match_verdict,
    seeing_poses,
    solve_with_loops,
    street_sharing,
)


def line(x0: float, n: int, y: float = 0.0, heading: float = 0.0, step: float = 1.0) -> np.ndarray:
    """n poses 1 m apart along +x (or -x with heading pi) from (x0, y)."""
    sign = 1.0 if abs(heading) < 1 else -1.0
    return np.column_stack([x0 + sign * step * np.arange(n), np.full(n, y), np.full(n, heading)])


def test_seeing_needs_distance_below_d_and_the_same_way() -> None:
    q = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [100.0, 0.0, 0.0]])
    r = np.array([[9.9, 0.0, math.radians(44.0)]])
    assert seeing_poses(q, r, 10.0).tolist() == [True, True, True, False]
    # exactly D away does not count (the match radius is strict); 46 degrees is not the same way
    assert not seeing_poses([[0.0, 0.0, 0.0]], [[10.0, 0.0, 0.0]], 10.0)[0]
    assert not seeing_poses([[0.0, 0.0, 0.0]], [[1.0, 0.0, math.radians(46.0)]], 10.0)[0]
    # headings wrap: 179 deg and -179 deg are 2 deg apart
    assert seeing_poses([[0.0, 0.0, math.radians(179.0)]], [[1.0, 0.0, math.radians(-179.0)]], 10.0)[0]


def test_street_sharing_kinds_by_hand() -> None:
    # query x = 0..299 along +x; reference x = 150..400 along +x: query poses 141..299 are within
    # 10 m of a reference pose (x > 140), 159 poses; their steps 141->142 ... 298->299: 158 m
    query = line(0.0, 300)
    s = street_sharing(query, line(150.0, 251), 10.0)
    assert s.seeing.sum() == 159 and s.shared_m == pytest.approx(158.0) and s.kind == SHARES_A_STREET
    assert s.query_length_m == pytest.approx(299.0)
    # the same street driven the other way is not shared
    opposite = street_sharing(query, line(400.0, 251, heading=math.pi), 10.0)
    assert opposite.shared_m == 0.0 and opposite.kind == SHARES_NO_STREET
    # a reference ending at x = 239 (reference x 150..239): query 141..248 see it, 108 poses, each
    # counting its step to the next pose (none is the query's last): 108 m shared
    assert street_sharing(query, line(150.0, 90), 10.0).shared_m == pytest.approx(108.0)
    # 50 m of shared street is partial
    short = street_sharing(query, line(259.0, 41), 10.0)
    assert 0 < short.shared_m < 100 and short.kind == PARTIAL
    # a parallel street 30 m away shares nothing
    assert street_sharing(query, line(0.0, 300, y=30.0), 10.0).kind == SHARES_NO_STREET


def test_same_way_loops_take_the_nearest_reference_pose_facing_the_same_way() -> None:
    q = np.array([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0], [50.0, 0.0, 0.0]])
    # reference 0 faces the other way 0.5 m from query 0; reference 1 the same way 3 m from it and
    # 2 m from query 1; reference 2 the same way 4 m from query 1
    r = np.array([[0.5, 0.0, math.pi], [3.0, 0.0, 0.1], [9.0, 0.0, -0.1]])
    assert same_way_loops(q, r, 10.0).tolist() == [[1, 1], [0, 1]]  # closest pair first (2 m, 3 m)
    assert same_way_loops(q, r, 1.0).shape == (0, 2)


def test_verdict_truth() -> None:
    assert judge_verdict(MATCH, SHARES_A_STREET, 0.9).right is True
    wrong = judge_verdict(MATCH, SHARES_A_STREET, 0.49)
    assert wrong.wrong_match and wrong.right is False
    assert judge_verdict(MATCH, SHARES_NO_STREET, 1.0).wrong_match  # any match between strangers
    assert judge_verdict(MATCH, PARTIAL, 0.5).right is True
    missed = judge_verdict(NO_MATCH, SHARES_A_STREET, None)
    assert missed.missed_match and not missed.wrong_match and missed.right is False
    assert judge_verdict(NO_MATCH, SHARES_NO_STREET, None).right is True
    assert judge_verdict(NO_MATCH, PARTIAL, None).right is None
    with pytest.raises(ValueError):
        judge_verdict("maybe", SHARES_A_STREET, 1.0)


def test_match_verdict_reads_the_key_and_falls_back_on_the_hypotheses() -> None:
    assert match_verdict({"verdict": "no match", "hypotheses": [{"rank": 1}]}) == NO_MATCH
    assert match_verdict({"hypotheses": [{"rank": 1}]}) == MATCH  # an older match file: the fallback
    assert match_verdict({"hypotheses": []}) == NO_MATCH

    class Outcome:
        def __init__(self, verdict: object, ranked: list) -> None:
            self.verdict, self.ranked = verdict, ranked

    class Verdict:
        verdict = "match"

    assert match_verdict(Outcome(None, [])) == NO_MATCH
    assert match_verdict(Outcome(None, [object()])) == MATCH
    assert match_verdict(Outcome(Verdict(), [])) == MATCH
    with pytest.raises(ValueError):
        match_verdict({"verdict": "yes"})


def test_aligned_alone_ignores_a_rigid_motion_and_measures_a_bend() -> None:
    truth = line(0.0, 11)
    moved = se2.compose(np.array([5.0, -3.0, 0.7]), truth)
    assert aligned_alone(moved, truth, truth, truth) == pytest.approx({"query": 0.0, "reference": 0.0}, abs=1e-9)
    # poses 0..10 along x, the last one pushed 11 m sideways: the best rigid fit of the 11 points
    # (centroid (5, 1), rotation by the covariance) leaves an RMS error computed by hand below
    bent = truth.copy()
    bent[10, 1] = 11.0
    err = aligned_alone(bent, truth, truth, truth)["query"]
    src = bent[:, :2] - bent[:, :2].mean(axis=0)
    dst = truth[:, :2] - truth[:, :2].mean(axis=0)
    angle = math.atan2(np.sum(src[:, 0] * dst[:, 1] - src[:, 1] * dst[:, 0]), np.sum(src * dst))
    rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    expected = math.sqrt(np.mean(np.sum((src @ rot.T - dst) ** 2, axis=1)))
    assert err == pytest.approx(expected) and 2.0 < err < 3.5


def _map(name: str, truth: np.ndarray, drift_rad_per_step: float) -> Map:
    """A map whose odometry turns ``drift_rad_per_step`` more per 1 m step than the truth, with the
    default noise model's covariance (a loop can bend it back)."""
    odo, _ = exact_odometry(truth)
    _, cov = simulate_odometry(truth, Config().odometry, np.random.default_rng(0))
    odo = odo.copy()
    odo[:, 2] += drift_rad_per_step
    desc = np.random.default_rng(0).standard_normal((truth.shape[0], 8)).astype(np.float32)
    return Map.from_odometry(name, odo, cov, desc, ground_truth=truth)


def test_shape_errors_dead_reckoning_after_and_ceiling() -> None:
    # two drives of the same 120 m street bending opposite ways by dead reckoning (1.09 m ATE
    # each); the ceiling's ground-truth loops pull them onto each other, so both straighten
    # (0.19 m each when this test was written)
    truth = line(0.0, 121)
    query, reference = _map("q", truth, 0.002), _map("r", truth, -0.002)
    config = Config()
    loops = ground_truth_loops(truth, truth, config.match_radius_m)
    assert loops.shape == (121, 2) and (loops[:, 0] == loops[:, 1]).all()
    shape = map_shape_errors(query, reference, config, merged=(truth, truth))
    assert shape.after == pytest.approx({"query": 0.0, "reference": 0.0}, abs=1e-9)
    assert shape.dead_reckoning["query"] > 0.5 and shape.dead_reckoning["reference"] > 0.5
    assert shape.ceiling is not None
    for role in ("query", "reference"):
        assert shape.ceiling[role] < 0.5 * shape.dead_reckoning[role]
    # the straightened drives lie on each other: every pose finds its partner within D
    assert shape.ceiling_f_at_1 == pytest.approx(1.0) and shape.ceiling_p_at_1 == pytest.approx(1.0)
    # no ground-truth correspondence: no ceiling
    far = _map("far", line(0.0, 121, y=500.0), 0.0)
    assert map_shape_errors(query, far, config).ceiling is None
    assert map_shape_errors(query, far, config).ceiling_f_at_1 is None
    assert map_shape_errors(query, far, config).ceiling_p_at_1 is None


def test_precision_and_f_of_a_merged_map_by_hand() -> None:
    # One 120 m street driven by both, the reference 2 m to the side; the merged map puts the
    # query's last 60 poses 50 m off (D is 10 m). The first 61 poses find their true partner
    # (TP 61, no false ones), the other 60 ground-truth correspondences are missed: P 1,
    # R 61/121, F = 2PR / (P + R) = 122/182.
    from deformap.session_evaluation import merged_map_quality

    truth, beside = line(0.0, 121), line(0.0, 121, y=2.0)
    # (the reference's odometry drifts by 1e-6 rad a step so that the two are not one session,
    # whose F would count its revisits only; the merged poses below are given, not solved)
    query, reference = _map("q", truth, 0.0), _map("r", beside, 1e-6)
    merged_query = truth.copy()
    merged_query[61:, 1] += 50.0
    assert Config().match_radius_m == 10.0
    off = merged_map_quality(query, reference, merged_query, beside, Config())
    assert off.precision == pytest.approx(1.0) and off.recall == pytest.approx(61 / 121)
    assert off.f_measure == pytest.approx(122 / 182)
    assert merged_map_quality(query, reference, truth, beside, Config()).f_measure == pytest.approx(1.0)


def test_made_worse_than_dead_reckoning_and_than_both_it_and_the_ceiling_by_hand():
    from deformap.session_evaluation import made_worse

    # Hand-checked, 1 m tolerance: 12 m after 10 m dead reckoning is worse by 2 m, but not than a
    # 15 m ceiling; 17 m is worse than both by 2 m; 11 m is worse by exactly 1 m (not counted);
    # with no ceiling the second answer is the first.
    assert made_worse(12.0, 10.0, 15.0) == (True, False)
    assert made_worse(17.0, 10.0, 15.0) == (True, True)
    assert made_worse(11.0, 10.0, 4.0) == (False, False)
    assert made_worse(12.0, 10.0) == (True, True)
    assert made_worse(12.0, 10.0, 4.0, by_m=3.0) == (False, False)


def test_shape_ceiling_keeps_the_better_of_the_rigid_fit_and_the_partner_start() -> None:
    # Two drives of one straight 600 m street whose odometry curls 0.01 or 0.03 rad per 1 m step
    # against the truth, opposite ways (0.3 m ATE or less once the true loops pull them
    # straight). From the rigid fit Gauss-Newton diverges at 0.01 rad and settles folded at
    # 0.03 rad (87 m ATE when this test was written); from every query pose on its partner it
    # converges to 0.39 and 1.15 m. The shape ceiling keeps the lower final error.
    truth = line(0.0, 601)
    config = Config()
    loops = ground_truth_loops(truth, truth, config.match_radius_m)
    for curl, bound in ((0.01, 1.0), (0.03, 2.0)):
        query, reference = _map("q", truth, curl), _map("r", truth, -curl)
        from_fit = solve_with_loops(query, reference, loops, config, start="fit")
        from_partners = solve_with_loops(query, reference, loops, config, start="partners")
        assert from_partners is not None
        partners_ate = aligned_alone(*from_partners, truth, truth)
        assert max(partners_ate.values()) < bound
        assert from_fit is None or min(aligned_alone(*from_fit, truth, truth).values()) > 10 * bound
        shape = map_shape_errors(query, reference, config)
        assert shape.ceiling == pytest.approx(partners_ate, abs=1e-6)
