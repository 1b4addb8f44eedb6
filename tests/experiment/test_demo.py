"""Demo task selection and the results table (the full demo runs in `make demo`)."""

from __future__ import annotations

import numpy as np
import pytest

from deformap.config import Config
from deformap.demo import covisible, select_tasks
from deformap.experiment.summary import prf_table
from deformap.testing.roads import road_pair


@pytest.fixture(scope="module")
def sessions():
    out = {}
    for i, name in enumerate(("01", "03", "08")):
        out[name] = road_pair(700.0, shape="l", seed=i).reference.replace(name=name)
    return out


def test_covisible_needs_position_and_heading() -> None:
    q = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, np.pi], [50.0, 0.0, 0.0]])
    r = np.array([[5.0, 0.0, 0.3], [5.0, 0.0, 0.0]])
    np.testing.assert_array_equal(covisible(q, r, 10.0), [[True, True], [False, False], [False, False]])


def test_select_tasks(sessions) -> None:
    config = Config()
    tasks = select_tasks(sessions, 3, seed=5, config=config, query_poses=200, reference_poses=300, min_covisible=50)
    assert len(tasks) == 3
    again = select_tasks(sessions, 3, seed=5, config=config, query_poses=200, reference_poses=300, min_covisible=50)
    assert [t.describe() for t in tasks] == [t.describe() for t in again]
    for t in tasks:
        d = t.describe()
        assert d["query"]["session"] != d["reference"]["session"]
        assert len(t.query) == 200 and len(t.reference) == 300
        np.testing.assert_allclose(t.query.poses[0], 0.0, atol=1e-12)  # each piece in its own frame
        seen = covisible(t.query.ground_truth, t.reference.ground_truth, config.match_radius_m).any(axis=1)
        assert seen.sum() == t.covisible_query_poses >= 50


def test_results_table() -> None:
    row = {"precision": {"1": 0.5, "2": 0.25}, "recall": {"1": 0.1, "2": 0.2}, "f_measure": {"1": 0.2, "2": 0.3},
           "hypotheses_per_task": 110.0, "seconds_per_task": 1.234}
    text = prf_table([("multiple", row)], (1, 2))
    lines = text.strip().splitlines()
    assert lines[0] == "| method | P@1 | P@2 | R@1 | R@2 | F@1 | F@2 | hyp./task | s/task |"
    assert lines[2] == "| multiple | 0.50 | 0.25 | 0.10 | 0.20 | 0.20 | 0.30 | 110 | 1.23 |"
