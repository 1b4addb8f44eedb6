"""Readable figures (issue 16): the benchmark gallery names its tasks, sessions and seed, has
axes in metres and a legend, and is paged; the per-task plot names its session pairs; the match
figure's legend explains the circles and the score. Figures are written as SVG with text kept as
text, so the words can be checked."""

from __future__ import annotations

import matplotlib
import numpy as np
import pytest

from deformap.plotting.bench import plot_gallery, plot_per_task_f1
from deformap.plotting.matching import plot_match
from deformap.testing.roads import road_pair


@pytest.fixture(autouse=True)
def svg_text():
    with matplotlib.rc_context({"svg.fonttype": "none"}):
        yield


def _result(k: int, q: int = 30) -> dict:
    poses = np.column_stack([np.arange(q, dtype=float), np.zeros(q), np.zeros(q)])
    top = {"merged_query": poses.tolist(), "merged_reference": poses.tolist(), "score": 17,
           "correspondences": list(range(q)), "constraints": [[3, 3], [20, 20]]}
    return {"id": f"t{k}", "config": {"match_radius_m": 10.0},
            "task": {"id": f"t{k}", "query_session": f"Q{k}", "reference_session": f"R{k}", "scenario": "uncertain",
                     "query_poses": q, "reference_poses": q},
            "methods": {"naive": {"f_measure": {"1": 0.5}, "top": top}, "multiple": {"f_measure": {"1": 0.75}, "top": top}}}


def test_gallery_is_paged_and_labelled(tmp_path) -> None:
    results = [_result(k) for k in range(7)]
    q = np.column_stack([np.arange(30, dtype=float), np.zeros(30), np.zeros(30)])
    gts = [(q, q, np.arange(30)) for _ in results]
    pages = plot_gallery(results, gts, tmp_path / "gallery.svg", ["naive", "multiple"], seed=4, tasks_per_page=3)
    assert [p.name for p in pages] == ["gallery.svg", "gallery_2.svg", "gallery_3.svg"]
    first = pages[0].read_text()
    for words in ("x [m]", "y [m]", "query map", "reference map", "seed constraint",
                  "constraints added by deformation", "query session Q0", "reference session R2", "build seed 4",
                  "multiple: F@1 0.75", "score 17, 1 added", "page 1 of 3", "score = "):
        assert words in first, words
    assert "query session Q6" in pages[2].read_text() and "query session Q6" not in first


def test_per_task_plot_names_its_session_pairs(tmp_path) -> None:
    results = [_result(0), _result(0), _result(1)]
    path = plot_per_task_f1(results, "uncertain", tmp_path / "f1.svg", ["naive", "multiple"])
    text = path.read_text()
    assert "Q0-&gt;R0" in text and "Q1-&gt;R1" in text and "query session -&gt; reference session" in text


def test_match_figure_legend_explains_circles_and_score(tmp_path) -> None:
    rp = road_pair(80.0, shape="l", query_range=(0.2, 0.9), descriptor_noise=0.2, seed=7)
    gt_q, gt_r = rp.query.ground_truth, rp.reference.ground_truth
    path = tmp_path / "m.svg"
    plot_match(path, rp.query, rp.reference, gt_q, gt_r, np.array([[5, 20], [30, 45]]), "multiple: best (score 12)")
    text = path.read_text()
    for words in ("seed constraint (large circles)", "constraints added by deformation (small circles)",
                  "reference map", "query map", "score = image correspondences", "within D = 10 m", "x [m]"):
        assert words in text, words
