"""The baselines pcm and gnc: a far-off loop rejected on two noisy copies of a road, the ranked
output's shape, determinism, and the registry."""

from __future__ import annotations

import numpy as np
import pytest

from deformap import scoring
from deformap.config import Config
from deformap.methods import get_method, method_names
from deformap.methods import gnc as gnc_module
from deformap.methods.gnc import candidates_for_seed, covering_run, gnc
from deformap.methods.pcm import pcm
from deformap.methods.run_state import MethodRun
from deformap.odometry import OdometryNoise
from deformap.testing.correspondences import from_pairs
from deformap.testing.maps import straight_road_map

FAR_OFF = (60, 20)
"""A false correspondence: query pose 60 with reference pose 20, 40 m away along the road."""


@pytest.fixture(scope="module")
def road_task():
    """Two noisy passes over one 100 m road; C: true pairs (i, i) every 8 m plus FAR_OFF, whose
    descriptor distance is the smallest so it is the first seed."""
    noise = OdometryNoise(0.01, 0.001, 0.01)
    query = straight_road_map("query", length=100, noise=noise, seed=1)
    reference = straight_road_map("reference", length=100, noise=noise, seed=2)
    true = [(i, i) for i in range(4, 100, 8)]
    pairs = [FAR_OFF, *true]
    distances = [0.1] + [1.0 + 0.01 * k for k in range(len(true))]
    return query, reference, from_pairs(pairs, distances, seeds=3)


def _has(constraints: np.ndarray, pair: tuple[int, int]) -> bool:
    return bool((np.asarray(constraints) == np.asarray(pair)).all(axis=1).any())


def test_gnc_rejects_the_far_off_loop(road_task) -> None:
    query, reference, c = road_task
    res = gnc(query, reference, c, Config().replace(seeds=3))
    assert len(res) == 3 and res.method == "gnc"
    top = res[0]
    assert top.ok and top.origin == "gnc"
    assert not _has(top.constraints, FAR_OFF)
    assert top.constraints.shape[0] == c.pairs.shape[0] - 1  # every true pair accepted
    # The merged map puts query pose i on reference pose i (within a metre).
    gap = scoring.pair_distances(top.merged_query, top.merged_reference, np.array([[i, i] for i in range(100)]))
    assert gap.max() < 1.0
    # Ranked by inlier count: the seed started at the far-off pair ends with fewer inliers, or
    # GNC rejects the far-off pair from there too.
    counts = [h.constraints.shape[0] for h in res]
    assert counts == sorted(counts, reverse=True)


def test_pcm_rejects_the_far_off_loop_and_ranks_cliques(road_task) -> None:
    query, reference, c = road_task
    res = pcm(query, reference, c, Config())
    top = res[0]
    assert top.origin == "clique" and top.ok
    assert not _has(top.constraints, FAR_OFF)
    assert top.constraints.shape[0] == c.pairs.shape[0] - 1
    assert top.seed_pair == (4, 4)  # the clique's most similar pair
    # Peeling: the next hypothesis is the far-off pair alone (the only vertex left), a rigid alignment.
    assert len(res) == 2
    assert res[1].constraints.tolist() == [list(FAR_OFF)] and res[1].solve_iterations == 0


def test_pcm_flags_greedy_cliques_when_the_work_cap_is_hit(road_task) -> None:
    query, reference, c = road_task
    res = pcm(query, reference, c, Config().replace(pcm_clique_budget=0))
    assert {h.origin for h in res} == {"greedy clique"}
    assert not _has(res[0].constraints, FAR_OFF)


def test_gnc_candidate_cap_keeps_the_pairs_closest_in_the_seed_alignment(road_task) -> None:
    query, reference, c = road_task
    seed = pcm(query, reference, c, Config())[0]
    chosen = candidates_for_seed(seed, c.pairs, 5)
    apart = scoring.pair_distances(seed.merged_query, seed.merged_reference, c.pairs)
    assert chosen.size == 5 and np.all(np.diff(chosen) > 0)
    assert apart[chosen].max() <= np.delete(apart, chosen).min()
    assert candidates_for_seed(seed, c.pairs, 100).tolist() == list(range(c.pairs.shape[0]))
    res = gnc(query, reference, c, Config().replace(seeds=1, gnc_max_candidates=5))
    assert res[0].constraints.shape[0] <= 5


def test_gnc_runs_once_per_basin(road_task, monkeypatch) -> None:
    """Seeds (4, 4) and (12, 12) are true pairs the first run accepts, so with the skip on only the
    first seed runs GNC and the others take its answer; with it off every seed runs, to the same
    top answer here."""
    query, reference, c = road_task
    runs = []
    real = gnc_module.run_gnc
    monkeypatch.setattr(gnc_module, "run_gnc", lambda run, seed, i: runs.append(seed.seed_pair) or real(run, seed, i))
    every = gnc(query, reference, c, Config().replace(seeds=3, gnc_skip_covered_seeds=False))
    assert runs == [FAR_OFF, (4, 4), (12, 12)]
    runs.clear()
    once = gnc(query, reference, c, Config().replace(seeds=3))
    assert runs == [FAR_OFF]
    assert sorted(h.seed_pair for h in once) == sorted([FAR_OFF, (4, 4), (12, 12)])
    first = next(h for h in once if h.seed_pair == FAR_OFF)
    for h in once:
        assert h.constraints.tolist() == first.constraints.tolist()
        np.testing.assert_array_equal(h.merged_query, first.merged_query)
    assert once[0].constraints.tolist() == every[0].constraints.tolist()
    # With no earlier run a seed has no basin; nor beyond gnc_max_candidates, where each seed's
    # run sees its own candidates.
    seed = next(s for s in MethodRun(query, reference, c, Config().replace(seeds=3)).make_seeds() if s.seed_pair == (4, 4))
    assert covering_run(seed, [first], c.pairs, Config()) is first
    assert covering_run(seed, [], c.pairs, Config()) is None
    assert covering_run(seed, [first], c.pairs, Config().replace(gnc_max_candidates=c.pairs.shape[0] - 1)) is None


def test_deterministic(road_task) -> None:
    query, reference, c = road_task
    for fn in (pcm, gnc):
        a, b = fn(query, reference, c, Config().replace(seeds=2)), fn(query, reference, c, Config().replace(seeds=2))
        assert [h.constraints.tolist() for h in a] == [h.constraints.tolist() for h in b]
        np.testing.assert_array_equal(a[0].merged_query, b[0].merged_query)


def test_registered() -> None:
    assert {"pcm", "gnc"} <= set(method_names())
    assert get_method("pcm").function is pcm and get_method("gnc").function is gnc
