"""Where accuracy is lost: loss attribution, correspondence facts, ceilings and their means
(deformap.experiment.accuracy), on hand-made cases and one judged road task."""

from __future__ import annotations

import numpy as np
import pytest

from deformap.config import Config
from deformap.experiment import accuracy
from deformap.experiment.runner import TaskInput, judge_task
from deformap.odometry import OdometryNoise
from deformap.testing.maps import straight_road_map


def test_loss_goes_to_the_first_cause_that_applies() -> None:
    assert accuracy.loss_attribution(0.2, 1.0, retrieval_failed=True) == pytest.approx(
        {"retrieval": 0.8, "generation": 0.0, "ranking": 0.0, "other": 0.0})
    assert accuracy.loss_attribution(0.5, 0.85, retrieval_failed=False)["generation"] == pytest.approx(0.5)
    assert accuracy.loss_attribution(0.7, 0.95, retrieval_failed=False)["ranking"] == pytest.approx(0.3)
    # oracle - F@1 = 0.05 <= 0.1 and oracle >= 0.9: nothing to blame but the rest
    assert accuracy.loss_attribution(0.9, 0.95, retrieval_failed=False)["other"] == pytest.approx(0.1)


@pytest.fixture(scope="module")
def roads():
    noise = OdometryNoise(0.01, 0.001, 0.01)
    return (straight_road_map("query", length=60, noise=noise, seed=1),
            straight_road_map("reference", length=60, start_x_m=5.0, noise=noise, seed=2))


def test_correspondence_facts_by_hand(roads) -> None:
    query, reference = roads  # reference pose r lies at x = r + 5, query pose q at x = q
    pairs = np.array([[10, 5], [12, 7], [12, 6], [40, 20], [50, 45]])  # the fourth is 20 m off
    facts = accuracy.correspondence_facts(query, reference, pairs, pairs[[3, 0]], Config())
    assert facts == {"pairs": 5, "true_pairs": 4, "covered_query_poses": 3, "query_poses": 60, "seeds": 2,
                     "true_seeds": 1, "seed_precision": 0.5}


def test_ceilings(roads) -> None:
    query, reference = roads
    config = Config()
    loops = accuracy.ground_truth_loops(query, reference, config)
    assert loops.shape[0] == 60 and (loops[:2] == [[5, 0], [6, 1]]).all()  # exact matches (0 m) first
    assert accuracy.ceiling_f(query, reference, loops, config) == pytest.approx(1.0)
    assert accuracy.ceiling_f(query, reference, np.zeros((0, 2)), config) == 0.0
    # One 20 m false loop alone: the merged map is shifted by 20 m; few of G survive.
    assert accuracy.ceiling_f(query, reference, [[40, 15]], config) < 0.5


def test_judged_task_carries_the_diagnostics(roads) -> None:
    query, reference = roads
    config = Config().replace(seeds=3, keep=2, iterations=2, retrieval="exact")
    result = judge_task(TaskInput("road", query, reference, config, ("naive", "pcm")))
    d = result["diagnostics"]
    assert {"correspondences", "oracle", "ceiling_true_c", "ceiling_ground_truth", "loss"} <= set(d)
    for m in ("naive", "pcm"):
        f1 = result["methods"][m]["f_measure"]["1"]
        assert d["oracle"][m] >= f1 - 1e-12
        assert sum(d["loss"][m].values()) == pytest.approx(1.0 - f1)
    facts = d["correspondences"]["exact"]
    assert facts["pairs"] == result["retrieval"]["correspondences"] and facts["true_pairs"] <= facts["pairs"]
    assert d["ceiling_ground_truth"] == pytest.approx(1.0)


def _result(f1: dict[str, float], oracle: dict[str, float], loss: dict[str, dict[str, float]],
            ceilings: tuple[float | None, float | None]) -> dict:
    facts = {"pairs": 10, "true_pairs": 8, "covered_query_poses": 7, "query_poses": 20, "seed_precision": 0.5}
    return {"methods": {m: {"f_measure": {"1": v}} for m, v in f1.items()},
            "diagnostics": {"oracle": oracle, "loss": loss, "ceiling_true_c": ceilings[0],
                            "ceiling_ground_truth": ceilings[1], "correspondences": {"paper": facts}}}


def test_means_over_tasks() -> None:
    zero = dict.fromkeys(accuracy.CAUSES, 0.0)
    a = _result({"pcm": 0.5}, {"pcm": 1.0}, {"pcm": {**zero, "ranking": 0.5}}, (0.9, 1.0))
    b = _result({"pcm": 1.0}, {"pcm": 1.0}, {"pcm": zero}, (None, 0.8))
    agg = accuracy.aggregate_diagnostics([a, b], ["pcm", "absent"])
    assert agg["ceiling_true_c"] == pytest.approx(0.9) and agg["ceiling_failed"] == 1
    assert agg["ceiling_ground_truth"] == pytest.approx(0.9)
    assert agg["f_at_1"] == {"pcm": 0.75} and agg["oracle"] == {"pcm": 1.0}
    assert agg["loss"]["pcm"]["ranking"] == pytest.approx(0.25)
    assert sum(agg["loss"]["pcm"].values()) == pytest.approx(1.0 - agg["f_at_1"]["pcm"])
    assert agg["correspondences"]["paper"]["true_pairs"] == 8
    assert "| pcm | 0.750 | 1.000 |" in accuracy.diagnostics_markdown(agg)
    assert accuracy.aggregate_diagnostics([{"methods": {}}], ["pcm"]) == {}
