"""Benchmark report: aggregation over tasks, the paper's findings, table layout, per-task figure."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from deformap.experiment.report import PAPER_RESULTS, aggregate, findings, task_pair_id, table_markdown
from deformap.plotting.bench import pick_gallery, plot_per_task_f1


def result(task_id: str, scenario: str, f: dict[str, float], pair: str = "qa_rb_00") -> dict[str, Any]:
    methods = {}
    for m, v in f.items():
        methods[m] = {
            "precision": {x: v for x in ("1", "2", "5", "10")},
            "recall": {x: v / 2 for x in ("1", "2", "5", "10")},
            "f_measure": {"1": v, "2": v, "5": v - 0.01, "10": v - 0.02},
            "hypotheses": {"naive": 10, "single": 10, "multiple": 110}[m],
            "seconds": 1.0,
        }
    return {"id": task_id, "task": {"id": task_id, "pair": pair, "scenario": scenario, "query_session": "a",
                                   "reference_session": pair[4]}, "methods": methods}


def test_aggregate_is_the_mean_over_tasks_per_scenario() -> None:
    rs = [result("t0", "uncertain", {"naive": 0.2, "single": 0.5, "multiple": 0.7}),
          result("t1", "uncertain", {"naive": 0.4, "single": 0.6, "multiple": 0.8}),
          result("t2", "precise", {"naive": 0.3, "single": 0.6, "multiple": 0.62})]
    sc = aggregate(rs)
    assert sc["uncertain"]["tasks"] == 2 and sc["precise"]["tasks"] == 1
    assert sc["uncertain"]["methods"]["naive"]["precision"]["1"] == pytest.approx(0.3)
    assert sc["uncertain"]["methods"]["multiple"]["recall"]["10"] == pytest.approx(0.375)
    assert sc["uncertain"]["methods"]["multiple"]["hypotheses_per_task"] == 110
    checks = findings(sc)
    assert checks["uncertain"]["multiple_gt_single_gt_naive"] is True
    assert checks["uncertain"]["multiple_insensitive_to_x"] is True  # F spread 0.02
    assert checks["precise"]["single_about_multiple_gt_naive"] is True
    assert checks["precise"]["paper_finding_holds"] is True


def test_findings_fail_when_the_order_breaks() -> None:
    sc = aggregate([result("t0", "uncertain", {"naive": 0.5, "single": 0.4, "multiple": 0.7}),
                    result("t1", "precise", {"naive": 0.3, "single": 0.4, "multiple": 0.6})])
    checks = findings(sc)
    assert checks["uncertain"]["multiple_gt_single_gt_naive"] is False
    assert checks["uncertain"]["multiple_gt_single_gt_naive_at"] == {"1": False, "2": False, "5": False, "10": False}
    assert checks["precise"]["single_about_multiple_gt_naive"] is False  # 0.2 apart


def test_table_has_the_paper_layout_with_the_paper_rows() -> None:
    sc = aggregate([result("t0", "uncertain", {"naive": 0.2, "single": 0.5, "multiple": 0.7})])
    text = table_markdown(sc["uncertain"]["methods"], PAPER_RESULTS["uncertain"])
    lines = text.splitlines()
    assert lines[0].startswith("| method | P@1 | P@2 | P@5 | P@10 | R@1 |")
    assert lines[2].startswith("| naive | 0.20 | 0.20 | 0.20 | 0.20 | 0.10 |")
    assert lines[7] == ("| multiple (paper) | 0.73 | 0.73 | 0.73 | 0.73 | 0.63 | 0.62 | 0.62 | 0.61 | 0.67 | 0.66 | 0.66 "
                        "| 0.66 |  |  |")
    # the table follows the config's X: a row the paper lacks at an X is blank there
    text = table_markdown(sc["uncertain"]["methods"], PAPER_RESULTS["uncertain"], top_x=(1, 3))
    assert text.splitlines()[0].startswith("| method | P@1 | P@3 | R@1 | R@3 |")
    assert text.splitlines()[3].startswith("| naive (paper) | 0.54 |  | 0.18 |  |")


def test_per_task_plot_and_gallery_choice(tmp_path: Path) -> None:
    rs = [result(f"t{k}", "uncertain", {"naive": 0.1 * k, "single": 0.5, "multiple": 0.7}, pair=f"qa_r{'bcd'[k % 3]}_0{k}")
          for k in range(6)]
    out = plot_per_task_f1(rs, "uncertain", tmp_path / "f1.png", ("naive", "single", "multiple"))
    assert out.stat().st_size > 1000
    chosen = pick_gallery(rs, count=4)
    assert [r["id"] for r in chosen] == ["t0", "t1", "t2", "t3"]  # one per session pair, then fill


def test_pair_of_a_task() -> None:
    assert task_pair_id({"id": "q01_r03_00_precise", "pair": "q01_r03_00", "scenario": "precise"}) == "q01_r03_00"
    assert task_pair_id({"id": "nordland-004-uncertain", "scenario": "uncertain"}) == "nordland-004"
    assert task_pair_id({"id": "x", "scenario": "precise"}) == "x"


def test_findings_per_x() -> None:
    # single beats naive at X = 1 but not deeper: naive's F stays flat, single's falls off
    rs = [result("t0", "uncertain", {"naive": 0.5, "single": 0.51, "multiple": 0.7})]
    rs[0]["methods"]["naive"]["f_measure"] = {"1": 0.5, "2": 0.5, "5": 0.5, "10": 0.5}
    checks = findings(aggregate(rs))
    assert checks["uncertain"]["multiple_gt_single_gt_naive_at"] == {"1": True, "2": True, "5": False, "10": False}
    assert checks["uncertain"]["paper_finding_holds"] is False
