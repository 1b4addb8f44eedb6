"""Each method against the ceiling on its own C (deformap.experiment.own_ceilings): per-task
ceilings per front-end, their means, each method's share, and the configured C kept under
``--methods X --resume``."""

from __future__ import annotations

import pytest

from deformap.config import Config
from deformap.experiment import own_ceilings
from deformap.experiment.run import merge_results
from deformap.experiment.runner import TaskInput, judge_task
from deformap.odometry import OdometryNoise
from deformap.testing.maps import straight_road_map


def _result(methods: dict[str, tuple[str, float]], ceilings: dict[str, float | None] | None) -> dict:
    diagnostics = {} if ceilings is None else {own_ceilings.BY_FRONT_END: ceilings}
    return {"methods": {m: {"front_end": fe, "f_measure": {"1": f}} for m, (fe, f) in methods.items()},
            "diagnostics": diagnostics}


def test_each_method_is_judged_on_its_own_front_ends_ceiling() -> None:
    # two tasks; robust on sequence (.8 and .6 against ceilings .9 and .7: .7 / .8 = .875), naive
    # on paper (.2 and .4 against .4 and .2: .3 / .3 = 1.0)
    a = _result({"robust": ("sequence", 0.8), "naive": ("paper", 0.2)}, {"sequence": 0.9, "paper": 0.4})
    b = _result({"robust": ("sequence", 0.6), "naive": ("paper", 0.4)}, {"sequence": 0.7, "paper": 0.2})
    agg = own_ceilings.own_ceilings([a, b], ["robust", "naive", "absent"])
    assert agg[own_ceilings.BY_FRONT_END] == pytest.approx({"paper": 0.3, "sequence": 0.8})
    own = agg[own_ceilings.OWN]
    assert set(own) == {"robust", "naive"}
    assert own["robust"]["front_end"] == "sequence" and own["robust"]["share"] == pytest.approx(0.875)
    assert own["naive"]["ceiling"] == pytest.approx(0.3) and own["naive"]["share"] == pytest.approx(1.0)
    text = own_ceilings.own_ceilings_markdown(agg)
    assert "| robust | sequence | 0.700 | 0.800 |" in text and "| naive | paper | 0.300 | 0.300 | 1.00 |" in text
    assert "paper **0.300**" in text


def test_a_task_without_its_front_ends_ceiling_leaves_the_share_out() -> None:
    a = _result({"robust": ("sequence", 0.8)}, {"sequence": 0.9})
    b = _result({"robust": ("sequence", 0.6)}, {"paper": 0.5})
    own = own_ceilings.own_ceilings([a, b], ["robust"])[own_ceilings.OWN]["robust"]
    assert own["ceiling"] is None and own["share"] is None and own["tasks_without_ceiling"] == 1
    assert own_ceilings.own_ceilings([_result({"robust": ("sequence", 0.8)}, None)], ["robust"]) == {}
    # a failed ceiling solve (None) leaves its task out of the share, counted: .8 / .9
    c = _result({"robust": ("sequence", 0.2)}, {"sequence": None})
    own = own_ceilings.own_ceilings([a, c], ["robust"])[own_ceilings.OWN]["robust"]
    assert own["share"] == pytest.approx(0.8 / 0.9) and own["tasks_without_ceiling"] == 1
    assert own["f_at_1"] == pytest.approx(0.5)


def test_methods_added_with_resume_keep_the_configured_ceiling() -> None:
    noise = OdometryNoise(0.01, 0.001, 0.01)
    query = straight_road_map("query", length=60, noise=noise, seed=1)
    reference = straight_road_map("reference", length=60, start_x_m=5.0, noise=noise, seed=2)
    # configured front-end "exact"; robust runs on "sequence"
    config = Config().replace(seeds=3, keep=2, iterations=2, retrieval="exact")
    first = judge_task(TaskInput("road", query, reference, config, ("naive",)))
    second = judge_task(TaskInput("road", query, reference, config, ("robust",)))
    assert set(first["diagnostics"][own_ceilings.BY_FRONT_END]) == {"exact"}
    assert set(second["diagnostics"][own_ceilings.BY_FRONT_END]) == {"sequence"}
    # ceiling_true_c is the configured front-end's C whichever methods ran
    assert second["diagnostics"]["ceiling_true_c"] == pytest.approx(first["diagnostics"]["ceiling_true_c"])
    merged = merge_results(first, second)
    assert set(merged["diagnostics"][own_ceilings.BY_FRONT_END]) == {"exact", "sequence"}
    assert merged["diagnostics"]["ceiling_true_c"] == pytest.approx(first["diagnostics"]["ceiling_true_c"])
