"""Whole-session matching (issue 23): the verdict, seeds from along the whole query, and deformation
that a false loop does not bend (deformap.methods.robust.verdict and robust.seeds; docs/verdict.md)."""

from __future__ import annotations

import numpy as np
import pytest

from deformap.config import Config
from deformap.errors import ConfigError
from deformap.evaluation import evaluate_hypothesis
from deformap.geometry import se2
from deformap.maps import Map
from deformap.matching import match
from deformap.methods.robust import robust
from deformap.methods.robust.seeds import covering_seeds, local_support
from deformap.retrieval.revisits import revisit_retrieval
from deformap.methods.robust.verdict import MATCH, NO_MATCH, VerdictRule, facing_same_way, judge, supported_stretch_m
from deformap.odometry import OdometryNoise
from deformap.scoring import consistent
from deformap.testing.bench import circuit_poses, grid_appearance
from deformap.testing.correspondences import from_pairs
from deformap.testing.maps import straight_road_map
from deformap.testing.roads import road_pair
from deformap.trajectory_error import single_map_error
from deformap.whole_params import WholeSessionParams


def test_maps_sharing_no_street_get_no_match_and_two_passes_of_one_street_a_match():
    # Both maps drive 300 m along +x; the second pair's reference is 1 km away with other places.
    noise = OdometryNoise()
    query = straight_road_map("q", length=300, noise=noise, seed=1)
    same = straight_road_map("r", length=300, noise=noise, seed=2)
    elsewhere = straight_road_map("far", length=300, start_x_m=-1000.0, y_m=500.0, noise=noise, seed=3)
    config = Config()
    matched = match(query, same, "robust", config).verdict
    assert matched is not None and matched.verdict == MATCH and 0.0 <= matched.confidence <= 1.0
    assert matched.evidence["extent_m"][0] >= config.whole_session.min_overlap_m
    unmatched = match(query, elsewhere, "robust", config).verdict
    assert unmatched is not None and unmatched.verdict == NO_MATCH and 0.0 <= unmatched.confidence <= 1.0
    assert unmatched.reason.startswith("no match")


def test_a_true_seed_is_found_where_the_best_scored_pairs_are_all_look_alikes():
    # Two 800 m maps (more 50 m stretches than K = 10 seeds) share only query poses 500-629 (true
    # pairs (i, i)); every query pose also has an aliased pair to a reference pose at least 50 m
    # off, and those score best.
    noise = OdometryNoise()
    query = straight_road_map("q", length=800, noise=noise, seed=1)
    reference = straight_road_map("r", length=800, noise=noise, seed=2)
    rng = np.random.default_rng(7)
    aliases = np.column_stack([np.arange(800), (np.arange(800) + rng.integers(50, 751, 800)) % 800])
    true = np.array([[i, i] for i in range(500, 630)])
    c = from_pairs(np.vstack([aliases, true]), np.r_[rng.uniform(0.1, 0.5, 800), rng.uniform(1.0, 2.0, 130)], seeds=10)
    gt_true = consistent(query.ground_truth, reference.ground_truth, c.pairs, 10.0)
    assert not gt_true[:10].any()  # the paper's seeds: the 10 best-scored pairs, all false
    params = Config().whole_session
    seeds = covering_seeds(query.poses, reference.poses, c.pairs, np.arange(10), 10, params.seed_stretch_m,
                           params.seed_window_m, 10.0)
    assert gt_true[seeds].any()
    # The true seeds are the best supported: a window of true pairs against chance pairs.
    support = local_support(query.poses, reference.poses, c.pairs, seeds, params.seed_window_m, 10.0)
    assert support[gt_true[seeds]].min() > support[~gt_true[seeds]].max()
    # A 400 m query (8 stretches, fewer than K) keeps the retrieval's seeds as they are.
    short = straight_road_map("q", length=400, noise=noise, seed=1)
    assert covering_seeds(short.poses, reference.poses, c.pairs[c.pairs[:, 0] < 400], np.arange(10), 10,
                          params.seed_stretch_m, params.seed_window_m, 10.0).tolist() == list(range(10))
    # And the method, given those seeds, ranks the true alignment first.
    ranked = robust(query, reference, c, Config())
    top = np.asarray(ranked[0].constraints)
    assert consistent(query.ground_truth, reference.ground_truth, top, 10.0).mean() > 0.9
    assert ranked.seeds is not None and ranked.seeds.shape[0] > 10


def test_one_false_loop_among_true_ones_does_not_bend_the_query():
    # An L-shaped road; the reference is exact, so true loops can only improve the noisy query.
    # The false loop joins query pose 100 (at the corner, facing +x) to reference pose 101 (1 m
    # further, facing +y) and has the best descriptor distance: it is the first seed.
    for seed in range(3):
        pair = road_pair(200.0, shape="l", seed=seed, query_noise=OdometryNoise(), reference_noise=None)
        query, reference = pair.query, pair.reference
        true = np.array([[i, i] for i in range(0, 201, 4)])
        false = np.array([[100, 101]])
        c = from_pairs(np.vstack([true, false]), np.r_[np.linspace(1.0, 2.0, len(true)), [0.5]], seeds=3)
        best = robust(query, reference, c, Config().replace(robust_augment_rounds=0))[0]
        assert [100, 101] not in np.asarray(best.constraints).tolist()
        before = single_map_error(query.poses, query.ground_truth)
        after = single_map_error(best.merged_query, query.ground_truth)
        assert after <= before


def test_loops_facing_different_ways_by_hand():
    mq = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.1]])
    mr = np.array([[0.0, 0.5, 0.05], [1.0, 0.0, np.pi / 2], [0.0, 0.0, 2 * np.pi - 0.05]])
    loops = np.array([[0, 0], [1, 1], [0, 2]])
    assert facing_same_way(mq, mr, loops, 0.15).tolist() == [True, False, True]


def _constant_odometry_map(name: str, steps: int, step_m: float, heading_sd_rad: float):
    """A straight map of ``steps`` odometry steps of ``step_m`` metres, each with heading sd
    ``heading_sd_rad`` (and 0.01 m in position)."""
    from deformap.maps import Map

    odometry = np.tile([step_m, 0.0, 0.0], (steps, 1))
    cov = np.tile(np.diag([1e-4, 1e-4, heading_sd_rad**2]), (steps, 1, 1))
    return Map.from_odometry(name, odometry, cov, np.zeros((steps + 1, 4), dtype=np.float32))


def test_loop_heading_tolerance_from_the_odometry_by_hand():
    # Heading variance per metre: (0.01 rad)² per 1 m step = 1e-4; (0.06 rad)² per 6 m step = 6e-4.
    # Tolerance sqrt(chi2_3(0.99) * D * (h_q + h_r)), chi2_3(0.99) = 11.3449, D = 10 m:
    # two 1 m maps sqrt(11.3449 * 10 * 2e-4) = 0.1506 rad; two 6 m maps sqrt(11.3449 * 10 * 1.2e-3) = 0.3690.
    from deformap.methods.robust.verdict import heading_variance_per_metre, loop_heading_tolerance

    fine_q, fine_r = _constant_odometry_map("a", 200, 1.0, 0.01), _constant_odometry_map("b", 300, 1.0, 0.01)
    coarse_q, coarse_r = _constant_odometry_map("c", 50, 6.0, 0.06), _constant_odometry_map("d", 40, 6.0, 0.06)
    assert heading_variance_per_metre(fine_q.odometry, fine_q.odometry_cov) == pytest.approx(1e-4)
    assert heading_variance_per_metre(coarse_q.odometry, coarse_q.odometry_cov) == pytest.approx(6e-4)
    config = Config()
    assert loop_heading_tolerance(fine_q, fine_r, config) == pytest.approx(0.1506, abs=1e-4)
    assert loop_heading_tolerance(coarse_q, coarse_r, config) == pytest.approx(0.3690, abs=1e-4)
    # A number in the config fixes it for every pair.
    fixed = config.replace(whole_session=WholeSessionParams(max_loop_heading_rad=0.2))
    assert loop_heading_tolerance(coarse_q, coarse_r, fixed) == 0.2
    with pytest.raises(ConfigError, match="whole_session.max_loop_heading_rad"):
        WholeSessionParams(max_loop_heading_rad=-1.0)


def test_supported_stretch_by_hand():
    line = np.column_stack([np.arange(100.0), np.zeros(100), np.zeros(100)])
    idx = np.array([1, 2, 3, 11, 12, 13, 21, 22, 35, 36, 37, 55, 56, 57])
    assert supported_stretch_m(line, idx, 10.0, 3, 0.0) == 20.0
    assert supported_stretch_m(line, idx, 10.0, 3, 10.0) == 60.0
    assert supported_stretch_m(line, np.zeros(0, dtype=np.int64), 10.0, 3, 10.0) == 0.0


def test_verdict_without_hypotheses_is_no_match():
    v = judge(np.zeros((3, 3)), np.zeros((3, 3)), [], np.zeros((0, 2), dtype=np.int64), VerdictRule(10.0, WholeSessionParams()))
    assert v.verdict == NO_MATCH and v.evidence["support"] == 0


def test_whole_session_params_round_trip_and_checks():
    config = Config(whole_session=WholeSessionParams(min_overlap_m=80.0))
    again = Config.from_dict(config.to_dict())
    assert again == config and again.whole_session.min_overlap_m == 80.0
    with pytest.raises(ConfigError, match="whole_session.bin_loops"):
        Config.from_dict({**Config().to_dict(), "whole_session": {"bin_loops": 0}})
    with pytest.raises(ConfigError, match="unknown"):
        Config.from_dict({**Config().to_dict(), "whole_session": {"nonsense": 1}})


def test_match_command_writes_and_prints_the_verdict(tmp_path, capsys):
    import json

    from deformap.cli.app import main
    from deformap.io.map import write_map

    noise = OdometryNoise()
    write_map(tmp_path / "q.npz", straight_road_map("q", length=300, noise=noise, seed=1))
    write_map(tmp_path / "r.npz", straight_road_map("r", length=300, start_x_m=-1000.0, y_m=500.0, noise=noise, seed=3))
    with pytest.raises(SystemExit) as info:
        main(["match", str(tmp_path / "q.npz"), str(tmp_path / "r.npz"), "-o", str(tmp_path / "m.json")])
    assert info.value.code == 0
    payload = json.loads((tmp_path / "m.json").read_text())
    assert payload["verdict"] == NO_MATCH and 0.0 <= payload["confidence"] <= 1.0
    assert payload["reason"].startswith("no match") and "\n" not in payload["reason"]
    assert payload["verdict_evidence"]["support"] >= 0 and payload["hypotheses"]
    assert payload["config"]["whole_session"]["min_overlap_m"] == 100.0
    printed = capsys.readouterr()
    assert "verdict: no match" in printed.out + printed.err


def test_a_session_with_frames_metres_apart_still_reaches_its_extent() -> None:
    # A pose every 6 m (Nordland's train): a 10 m bin holds one or two poses, never the three
    # distinct poses a densely sampled session gives; a loop at each of them is full support.
    sparse = np.column_stack([6.0 * np.arange(60), np.zeros(60), np.zeros(60)])
    assert supported_stretch_m(sparse, np.arange(10, 40), 10.0, 3, 20.0) == 180.0
    # Half the poses with a loop in each bin is not full support: the bins with one of two fail.
    assert supported_stretch_m(sparse, np.arange(10, 40, 2), 10.0, 3, 0.0) < 180.0
    # Frames 25 m apart leave empty bins: they are gaps, not support.
    far = np.column_stack([25.0 * np.arange(20), np.zeros(20), np.zeros(20)])
    assert supported_stretch_m(far, np.array([3]), 10.0, 3, 0.0) == 10.0


def test_growth_spreads_the_alignment_along_the_whole_shared_street():
    # Two 600 m passes of one street with a strong heading random walk (0.03 rad per metre), the
    # true pairs (i, i) as C, scored best near pose 300: a 60-pair neighbourhood is then 60 m of
    # street, and with augmentation off the consistent loops align only that part (the far ends
    # drift tens of metres apart). Growth joins, round after round, each query pose's pair of C
    # that the solved map puts within D: the alignment reaches along the street.
    noise = OdometryNoise(rotation_noise_per_m=0.03)
    local = {"augment_rounds": 0, "neighbourhood_cap": 60}
    grown_rounds = Config().robust.grow_rounds
    gains, reached = [], []
    for seed in (1, 3, 5, 7, 9):
        query = straight_road_map("q", length=600, noise=noise, seed=seed)
        reference = straight_road_map("r", length=600, noise=noise, seed=seed + 1)
        c = from_pairs(np.column_stack([np.arange(600), np.arange(600)]), 1.0 + np.abs(np.arange(600) - 300) / 600.0,
                       seeds=3)
        recall = {}
        for rounds in (0, grown_rounds):
            best = robust(query, reference, c, Config().replace(robust={**local, "grow_rounds": rounds}))[0]
            quality = evaluate_hypothesis(query.ground_truth, reference.ground_truth, best.merged_query,
                                          best.merged_reference, best.correspondences, 10.0)
            recall[rounds] = quality.recall
            # The evidence is the consistent loops before growth: at most the 60-pair neighbourhood
            # and the seed, a part of the hypothesis's loops once grown.
            assert len(best.evidence) <= 61 and len(best.evidence) <= len(best.constraints)
        gains.append(recall[grown_rounds] - recall[0])
        reached.append(recall[grown_rounds])
        assert recall[0] < 0.7, (seed, recall)  # the neighbourhood alone leaves much of the street apart
    # Growth stops where the next poses are still farther than D apart (one of the five streets
    # drifts so fast that it reaches three quarters of it); on average it aligns nearly all.
    assert min(gains) > 0.3 and float(np.mean(reached)) > 0.9, (gains, reached)


def test_a_grown_hypothesis_is_a_solution_of_exactly_its_loops():
    # The 600 m street of the test above, with every tenth query pose (45, 55, ...) also paired in C with the
    # reference pose 6 m behind (within D, a false pair scored better than its true one): growth
    # joins it and the gate drops it, round after round. Growth's rounds
    # solve once each and leave the loops their gate drops to the next round's solve, so the end
    # state must still be what a solve of its own loops gives, and every loop must pass the gate.
    from deformap.consistency import threshold
    from deformap.methods.robust.loops import gate
    from deformap.methods.robust.method import loop_model
    from deformap.posegraph import MergedPoseGraph

    noise = OdometryNoise(rotation_noise_per_m=0.03)
    query = straight_road_map("q", length=600, noise=noise, seed=3)
    reference = straight_road_map("r", length=600, noise=noise, seed=4)
    true = np.column_stack([np.arange(600), np.arange(600)])
    false = np.column_stack([np.arange(45, 600, 10), np.arange(45, 600, 10) - 6])
    true_scores = 1.0 + np.abs(np.arange(600) - 300) / 600.0
    pairs = np.vstack([true, false])
    scores = np.concatenate([true_scores, true_scores[false[:, 0]] - 0.001])
    config = Config().replace(robust={"augment_rounds": 0, "neighbourhood_cap": 60})
    model = loop_model(config)
    graph = MergedPoseGraph(query, reference, model)
    best = robust(query, reference, from_pairs(pairs, scores, seeds=3), config)[0]
    loops = np.asarray(best.constraints)
    assert len(loops) > 300  # grown well beyond its 60-pair neighbourhood
    assert gate(best.merged_query, best.merged_reference, loops, np.zeros(len(loops), dtype=bool),
                model.loops, threshold(model)).all()
    again = graph.solve(loops, graph.values_from_poses(best.merged_query, best.merged_reference))
    assert again.values is not None
    mq, mr = graph.poses_from_values(again.values)
    assert np.abs(mq[:, :2] - best.merged_query[:, :2]).max() < 0.05  # metres: already the optimum
    assert np.abs(mr[:, :2] - best.merged_reference[:, :2]).max() < 0.05


def test_a_stretch_the_main_ones_map_refutes_is_dropped_before_growth():
    # Two 1,200 m passes of one street (odometry from the default noise). A hypothesis holds three
    # stretches of loops: the main one (query and reference poses 800-1099, 300 m), a second true
    # one (300-449) and a look-alike (query 50-99 tied to reference 500-549: 450 m apart along
    # the street, far beyond what the odometry's drift over 350-750 m admits). The look-alike's
    # loops go, the two others stay, and the graph is solved again without it. The stretches by
    # hand: stretch_labels.
    from deformap.methods.robust.method import _State, _Task
    from deformap.methods.robust.stretches import stretch_labels

    noise = OdometryNoise()
    query = straight_road_map("q", length=1200, noise=noise, seed=1)
    reference = straight_road_map("r", length=1200, noise=noise, seed=2)

    def kept_after(*stretches):
        loops = np.vstack(stretches)
        task = _Task(query, reference, from_pairs(loops, np.ones(len(loops)), seeds=1), Config())
        state = _State(loops, np.zeros(len(loops), dtype=bool), np.asarray(query.ground_truth),
                       np.asarray(reference.ground_truth), None)
        out = task.standing_stretches(state)
        return out, state, {tuple(p) for p in out.loops.tolist()}

    def street(q0, r0, n):
        return np.column_stack([np.arange(q0, q0 + n), np.arange(r0, r0 + n)])

    main, second, look_alike = street(800, 800, 300), street(300, 300, 150), street(50, 500, 50)
    loops = np.vstack([look_alike, second, main])
    travel = np.arange(1200.0)
    labels = stretch_labels(travel[loops[:, 0]], travel[loops[:, 1]], 20.0)
    assert labels.tolist() == [1] * 50 + [2] * 150 + [0] * 300  # main first, then by query travel
    out, _, kept = kept_after(look_alike, second, main)
    assert kept == {tuple(p) for p in np.vstack([second, main]).tolist()} and out.solved
    # Only the geometry decides, not the length: a 110 m look-alike goes as well.
    _, _, kept = kept_after(street(50, 500, 110), main)
    assert kept == {tuple(p) for p in main.tolist()}
    # True stretches all stay: nothing to drop, the state as it was. Sparse loops 30 m apart are
    # each a stretch of their own, all true.
    out, state, _ = kept_after(second, main)
    assert out is state
    out, state, _ = kept_after(np.column_stack([np.arange(0, 1200, 30), np.arange(0, 1200, 30)]))
    assert out is state


def test_the_verdict_counts_the_evidence_not_the_grown_loops():
    # One hypothesis on a 300 m street whose merged map puts every pose on its counterpart: its
    # loops hold all 300 pairs (i, i), its evidence only poses 0-49 (50 m, below the 100 m of
    # shared street a match needs). Grown loops are found given the alignment, so they are not
    # evidence for it: "no match". The same hypothesis without a record of its evidence: "match".
    from types import SimpleNamespace

    poses = np.column_stack([np.arange(300.0), np.zeros(300), np.zeros(300)])
    pairs = np.column_stack([np.arange(300), np.arange(300)])
    grown = SimpleNamespace(constraints=pairs, evidence=pairs[:50], merged_query=poses, merged_reference=poses)
    params = WholeSessionParams()
    verdict = judge(poses, poses, [grown], pairs, VerdictRule(10.0, params, 0.15))
    assert verdict.verdict == NO_MATCH and verdict.evidence["support"] == 50
    # The loops the merge takes are all those the merged map satisfies, grown ones included.
    assert verdict.support.shape == (300, 2)
    plain = SimpleNamespace(constraints=pairs, evidence=None, merged_query=poses, merged_reference=poses)
    assert judge(poses, poses, [plain], pairs, VerdictRule(10.0, params, 0.15)).verdict == MATCH


def _lapped_session(laps: float, seed: int) -> Map:
    """A session driving a 150 m x 60 m rectangle (420 m round) ``laps`` times at 1 m a pose, its
    odometry the true steps plus noise (0.02 m, 0.002 rad per step), its descriptors the grid
    appearance (one per 2 m cell and heading quadrant, plus per-image noise): from 420 m of
    travel on it drives its own first lap again, the same way round."""
    truth = circuit_poses([(0, 0), (150, 0), (150, 60), (0, 60)], laps=laps)
    rng = np.random.default_rng(seed)
    sigma = np.array([0.02, 0.02, 0.002])
    steps = se2.relative_motions(truth) + sigma * rng.standard_normal((truth.shape[0] - 1, 3))
    cov = np.broadcast_to(np.diag(sigma**2), (steps.shape[0], 3, 3)).copy()
    describe = grid_appearance(dim=32, seed=seed)
    return Map.from_odometry("lapped", steps, cov, describe(truth, 0, rng), ground_truth=truth)


def test_a_session_against_itself_finds_its_revisit_and_never_its_neighbours():
    # 1.6 laps: the last 250 m drive the first 250 m again. Matched against itself (here a copy
    # read back apart: equal arrays, another object), match runs on its revisit correspondences
    # (never its neighbouring images) and the loops join the two passes only; a map laid onto
    # itself near the identity puts every pose next to its neighbours, which must not become
    # loops (they once made such a hypothesis rank first and the verdict say no match).
    session = _lapped_session(1.6, seed=4)
    config = Config()
    outcome = match(session, session.replace(name="copy"), "robust", config)
    assert outcome.front_end == "revisits"
    np.testing.assert_array_equal(outcome.retrieval.pairs, revisit_retrieval(session, config).pairs)
    verdict = outcome.verdict
    assert verdict is not None and verdict.verdict == MATCH, verdict.reason
    travel = se2.travel_distance(session.poses)
    for h in outcome.ranked:
        loops = np.asarray(h.constraints, dtype=np.int64).reshape(-1, 2)
        assert (np.abs(travel[loops[:, 0]] - travel[loops[:, 1]]) > config.loop_travel_m).all()
    support = np.asarray(verdict.support, dtype=np.int64)
    assert consistent(session.ground_truth, session.ground_truth, support, config.match_radius_m).mean() >= 0.95
    # The same revisit found from its other pass is no runner-up: the loops (i, j) are (j, i).
    assert verdict.evidence["margin"] == 1.0
    # One lap and a little: no revisit of 100 m, no match.
    short = _lapped_session(1.1, seed=4)
    alone = match(short, short, "robust", config).verdict
    assert alone is not None and alone.verdict == NO_MATCH, alone.reason


def test_descriptor_distances_of_a_session_against_itself_skip_its_neighbours():
    # Five poses 1 m apart: with neighbours within 2 m of travel skipped, only pairs 3 m or more
    # apart along the travel keep their distance.
    from deformap.methods.robust.loops import DescriptorDistances

    line = straight_road_map("line", length=5, noise=OdometryNoise(), seed=0)
    grid = DescriptorDistances(line, line, neighbours_within_m=2.0).grid
    travel = se2.travel_distance(line.poses)
    near = np.abs(travel[:, None] - travel[None, :]) <= 2.0
    assert np.isinf(grid[near]).all() and np.isfinite(grid[~near]).all()
    np.testing.assert_allclose(grid[0, 4], np.linalg.norm(line.descriptors[0] - line.descriptors[4]), rtol=1e-5)
    assert np.isfinite(DescriptorDistances(line, line).grid).all()
    # A grid handed over by retrieval is read, never written: the neighbours are skipped in a copy.
    given = DescriptorDistances(line, line).grid.copy()
    kept = given.copy()
    skipped = DescriptorDistances(line, line, neighbours_within_m=2.0, grid=given).grid
    np.testing.assert_array_equal(skipped, grid)
    np.testing.assert_array_equal(given, kept)
    assert DescriptorDistances(line, line, grid=given).grid is given


def test_match_command_on_one_session_runs_on_its_revisits_and_evaluate_judges_them(tmp_path, capsys):
    import json

    from deformap.cli.app import main
    from deformap.io.map import write_map

    write_map(tmp_path / "s.npz", _lapped_session(1.6, seed=4))
    with pytest.raises(SystemExit) as info:
        main(["match", str(tmp_path / "s.npz"), str(tmp_path / "s.npz"), "-o", str(tmp_path / "m.json"), "-q"])
    assert info.value.code == 0
    payload = json.loads((tmp_path / "m.json").read_text())
    assert payload["front_end"] == "revisits" and payload["verdict"] == MATCH
    capsys.readouterr()
    with pytest.raises(SystemExit) as info:
        main(["evaluate", str(tmp_path / "m.json"), str(tmp_path / "s.npz"), str(tmp_path / "s.npz"),
              "--json", str(tmp_path / "e.json")])
    assert info.value.code == 0
    printed = " ".join((lambda c: c.out + c.err)(capsys.readouterr()).split())
    assert "one session: judged on its revisits" in printed
    # Its street shared with itself is the street it drives twice: 252 m, on each of its passes
    # (the whole 672 m session would count if its own neighbourhood did).
    truth = json.loads((tmp_path / "e.json").read_text())["verdict_truth"]
    assert truth["street"] == "shares a street" and 480.0 <= truth["shared_street_m"] <= 540.0


def test_a_revisit_of_one_session_needs_the_extent_on_both_passes():
    # A 300 m session whose hypothesis ties poses 0-119 (120 m) to poses 200-239 (40 m, three
    # loops a pose): between two sessions the query's 120 m decide, "match"; for one session
    # against itself there is no query, and a revisit claimed over 120 m of one pass but 40 m of
    # the other is "no match" (the smaller extent decides).
    from types import SimpleNamespace

    poses = np.column_stack([np.arange(300.0), np.zeros(300), np.zeros(300)])
    loops = np.column_stack([np.arange(120), 200 + np.arange(120) // 3])
    placed = poses.copy()
    placed[200:240, 0] = np.arange(0.0, 120.0, 3.0)  # the merged map lays pose 200 + k onto pose 3k
    h = SimpleNamespace(constraints=loops, evidence=None, merged_query=poses, merged_reference=placed)
    params = WholeSessionParams()
    across = judge(poses, poses, [h], loops, VerdictRule(10.0, params, 0.15))
    assert across.verdict == MATCH and across.evidence["extent_m"] == [120.0, 40.0]
    alone = judge(poses, poses, [h], loops, VerdictRule(10.0, params, 0.15, self_pair=True))
    assert alone.verdict == NO_MATCH and "both passes" in alone.reason


def test_near_copies_of_a_settled_seed_are_not_grown_again_on_a_whole_session_and_are_on_a_task(monkeypatch):
    # Two 800 m passes of one street (more 50 m stretches than K = 10 seeds), C the true pairs
    # (i, i) scored best around pose 400: the 10 seeds are poses 395-404, one stretch. Grown from
    # the first, the hypothesis reaches its fixed point along the whole street and its map puts
    # the other nine within D: they are not grown (one growth instead of ten), and the rank 1 is
    # the one the ten growths give. A 400 m query (8 stretches, a task) grows every seed. (Here
    # every seed has the same consistent set, which ``robust.distinct`` would skip before growth
    # anyway; it is off so that only the near-copy rule decides. On whole sessions the near-copies'
    # sets differ by a few pairs, docs/sessions.md.)
    import importlib

    from deformap.methods.robust.seeds import seeds_along_query

    method = importlib.import_module("deformap.methods.robust.method")

    noise = OdometryNoise()
    grown: list[int] = []
    real_grow = method._Task.grow

    def counting_grow(self, seed_index, rigid, support):
        grown.append(seed_index)
        return real_grow(self, seed_index, rigid, support)

    monkeypatch.setattr(method._Task, "grow", counting_grow)
    for length, whole in ((800, True), (400, False)):
        query = straight_road_map("q", length=length, noise=noise, seed=1)
        reference = straight_road_map("r", length=length, noise=noise, seed=2)
        assert seeds_along_query(query.poses, 10, 50.0) is whole
        half = length // 2
        c = from_pairs(np.column_stack([np.arange(length), np.arange(length)]),
                       1.0 + np.abs(np.arange(length) - half) / length, seeds=10)
        config = Config().replace(robust={"distinct": False})
        grown.clear()
        ranked = robust(query, reference, c, config)
        skipping = len(grown)
        monkeypatch.setattr(method, "seeds_along_query", lambda *args: False)
        grown.clear()
        every = robust(query, reference, c, config)
        monkeypatch.undo()
        monkeypatch.setattr(method._Task, "grow", counting_grow)
        assert len(grown) == 10
        assert skipping == (1 if whole else 10)
        assert np.array_equal(np.asarray(ranked[0].constraints), np.asarray(every[0].constraints))
        assert consistent(query.ground_truth, reference.ground_truth, np.asarray(ranked[0].constraints), 10.0).all()


def test_a_matched_whole_session_grows_beyond_c_where_c_holds_no_pair_and_a_task_does_not():
    # Two passes of one street with a strong heading random walk (0.03 rad per metre); C holds the
    # true pairs (i, i) of the first half of the street only (retrieval found nothing on the
    # rest). Growth along C aligns that half and stops, the second half drifting apart (recall
    # .60-.84 on these draws). Growth beyond C (``robust.fill_rounds``) takes, per query pose
    # holding no loop, the reference pose within D facing the same way whose descriptor is
    # nearest: on the 900-pose whole session the alignment reaches along the whole street, every
    # loop true. A 400-pose task (fewer 50 m stretches than seeds) is left as it was.
    noise = OdometryNoise(rotation_noise_per_m=0.03)
    for length, whole in ((900, True), (400, False)):
        for seed in (1, 5):
            query = straight_road_map("q", length=length, noise=noise, seed=seed)
            reference = straight_road_map("r", length=length, noise=noise, seed=seed + 1)
            half = length // 2
            c = from_pairs(np.column_stack([np.arange(half), np.arange(half)]),
                           1.0 + np.abs(np.arange(half) - half / 2) / length, seeds=3)
            recall, loops, evidence = {}, {}, {}
            for rounds in (0, 20):
                best = robust(query, reference, c, Config().replace(robust={"fill_rounds": rounds}))[0]
                recall[rounds] = evaluate_hypothesis(query.ground_truth, reference.ground_truth, best.merged_query,
                                                     best.merged_reference, best.correspondences, 10.0).recall
                loops[rounds], evidence[rounds] = np.asarray(best.constraints), np.asarray(best.evidence)
            # the evidence the verdict reads is the same with or without growth beyond C
            assert np.array_equal(evidence[0], evidence[20])
            if whole:
                assert recall[0] < 0.9 and recall[20] > 0.99, (seed, recall)
                assert len(loops[20]) > len(loops[0])
                assert consistent(query.ground_truth, reference.ground_truth, loops[20], 10.0).all()
            else:
                assert np.array_equal(loops[0], loops[20]) and recall[0] == recall[20]


def test_growth_beyond_c_waits_for_the_verdict(monkeypatch):
    # The 900-pose street of the test above with C holding the first 60 true pairs only: its
    # evidence covers less than the verdict's 100 m of the query, so "no match", and the rank 1 is
    # left as it was; forced to count as a match (the verdict patched), it would have grown.
    import importlib

    method = importlib.import_module("deformap.methods.robust.method")
    noise = OdometryNoise(rotation_noise_per_m=0.03)
    query = straight_road_map("q", length=900, noise=noise, seed=1)
    reference = straight_road_map("r", length=900, noise=noise, seed=2)
    c = from_pairs(np.column_stack([np.arange(60), np.arange(60)]), 1.0 + np.abs(np.arange(60) - 30) / 900, seeds=3)
    filling = Config().replace(robust={"fill_rounds": 20})
    ranked = robust(query, reference, c, filling)
    assert judge(query.poses, reference.poses, ranked, c.pairs,
                 VerdictRule.for_maps(query, reference, filling)).verdict == NO_MATCH
    plain = robust(query, reference, c, Config().replace(robust={"fill_rounds": 0}))
    assert np.array_equal(np.asarray(ranked[0].constraints), np.asarray(plain[0].constraints))
    monkeypatch.setattr(method, "_matched", lambda *args: True)
    forced = robust(query, reference, c, filling)
    assert len(forced[0].constraints) > len(plain[0].constraints)


def test_appearance_agreement_by_hand():
    # Five reference poses 1 m apart along +x with one-number descriptors 0..4; the query's one
    # pose sits on reference pose 2 facing the same way and looks exactly like it: distances to
    # the five are 2, 1, 0, 1, 2 (mean 1.2, standard deviation sqrt(0.56)), so its z-score is
    # 1.2 / sqrt(0.56) = 1.6036. The same pose facing the other way is joined to nothing.
    from deformap.methods.robust.verdict import Appearance, appearance_agreement

    reference = np.column_stack([np.arange(5.0), np.zeros(5), np.zeros(5)])
    descriptors = np.arange(5.0, dtype=np.float32)[:, None]
    look = Appearance(np.array([[2.0]], dtype=np.float32), descriptors)
    z, scored = appearance_agreement(np.array([[2.0, 0.5, 0.0]]), reference, np.array([0]), look, 10.0, 0.15)
    assert scored == 1 and z == pytest.approx(1.2 / np.sqrt(0.56), abs=1e-5)
    # the same from a precomputed grid
    grid = Appearance(look.query, descriptors, np.array([[2.0, 1.0, 0.0, 1.0, 2.0]], dtype=np.float32))
    on_pose_2 = np.array([[2.0, 0.5, 0.0]])
    assert appearance_agreement(on_pose_2, reference, np.array([0]), grid, 10.0, 0.15)[0] == pytest.approx(z)
    # looking like reference pose 0 while sitting on pose 2: distances 0, 1, 2, 3, 4, z = (2 - 2) / sd = 0
    unlike = Appearance(np.array([[0.0]], dtype=np.float32), descriptors)
    assert appearance_agreement(on_pose_2, reference, np.array([0]), unlike, 10.0, 0.15)[0] == pytest.approx(0.0)
    turned = np.array([[2.0, 0.5, np.pi]])
    assert appearance_agreement(turned, reference, np.array([0]), look, 10.0, 0.15) == (None, 0)


def _street_hypothesis(looks_alike: bool):
    """Two maps of one 200 m street, 1 m per pose, and a hypothesis whose merged map puts every
    query pose on its counterpart; its evidence: the loops (i, i) at 4 of every 10 poses, 200 m
    of consistent loops. The reference's descriptors are a place code along the street (16
    Gaussian numbers per pose, averaged over 5 m); the query's looks like the reference at its
    own place (plus image noise) or, for a look-alike alignment, at the places the loops join and
    unlike them everywhere else (the code negated: farther from the reference image the merged
    map puts it on than from an arbitrary one)."""
    from types import SimpleNamespace

    rng = np.random.default_rng(5)
    n = 200
    poses = np.column_stack([np.arange(float(n)), np.zeros(n), np.zeros(n)])
    raw = rng.standard_normal((n + 4, 16))
    place = np.mean([raw[k : k + n] for k in range(5)], axis=0).astype(np.float32)
    loops = np.flatnonzero(np.arange(n) % 10 < 4)
    query = place + 0.3 * rng.standard_normal((n, 16)).astype(np.float32)
    if not looks_alike:
        others = np.setdiff1d(np.arange(n), loops)
        query[others] = -query[others]
    pairs = np.column_stack([loops, loops])
    h = SimpleNamespace(constraints=pairs, evidence=pairs, merged_query=poses, merged_reference=poses)
    return poses, h, pairs, query, place


def test_a_stretch_whose_other_joined_poses_look_unrelated_is_no_match():
    # The same 200 m of consistent loops: "match" when the stretch's other poses look like the
    # reference poses the merged map puts them on, "no match" when they look unlike them (a
    # look-alike alignment: the places its loops join look alike, the rest do not).
    from deformap.methods.robust.verdict import Appearance

    params = WholeSessionParams()
    for alike, expected in ((True, MATCH), (False, NO_MATCH)):
        poses, h, pairs, query, reference = _street_hypothesis(alike)
        verdict = judge(poses, poses, [h], pairs, VerdictRule(10.0, params, 0.15), Appearance(query, reference))
        assert verdict.verdict == expected, verdict.reason
        assert verdict.evidence["extent_m"][0] >= params.min_overlap_m
        assert verdict.evidence["appearance_poses"] == 120
        assert (verdict.evidence["appearance_z"] > 0) == alike
        assert 0.0 <= verdict.confidence <= 1.0
        # without descriptors the extent alone decides
        assert judge(poses, poses, [h], pairs, VerdictRule(10.0, params, 0.15)).verdict == MATCH


def test_a_far_stretch_the_main_ones_map_cannot_place_must_cover_the_overlap_on_its_own():
    # Two 1,200 m passes of one street (odometry from the default noise), every stretch true: the
    # main one (poses 800-1099), a short one just before it (720-769: its middle 55 m of travel
    # from the main one's first loop, which the main one's map places within D), a short one far
    # away (50-99, 50 m of travel some 700 m off) and a long one far away (150-299, 150 m). With
    # robust.far_stretches_stand_alone the far short one goes (a separate claim the main one
    # cannot check, shorter than the 100 m a match needs); without it every stretch stays. (The
    # main one's map places the three middle loops to 165, 119 and 5.6 m, loop noise left out,
    # when this test was written.)
    from deformap.methods.robust.method import _State, _Task

    noise = OdometryNoise()
    query = straight_road_map("q", length=1200, noise=noise, seed=1)
    reference = straight_road_map("r", length=1200, noise=noise, seed=2)

    def street(q0, n):
        return np.column_stack([np.arange(q0, q0 + n), np.arange(q0, q0 + n)])

    main, near, far_short, far_long = street(800, 300), street(720, 50), street(50, 50), street(150, 150)
    loops = np.vstack([far_short, far_long, near, main])
    state = _State(loops, np.zeros(len(loops), dtype=bool), np.asarray(query.ground_truth),
                   np.asarray(reference.ground_truth), None)
    for alone, dropped in ((False, set()), (True, {tuple(p) for p in far_short.tolist()})):
        config = Config().replace(robust={"far_stretches_stand_alone": alone})
        task = _Task(query, reference, from_pairs(loops, np.ones(len(loops)), seeds=1), config)
        kept = {tuple(p) for p in task.standing_stretches(state).loops.tolist()}
        assert kept == {tuple(p) for p in loops.tolist()} - dropped
