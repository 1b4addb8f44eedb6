"""The contract every registered method keeps, checked on small generated maps. Parametrised over
the registry, so a method registered in ``deformap.methods`` is covered without editing this file.

- its result is a RankedHypotheses under its own name, best first in the sense that solvable
  hypotheses come before failed ones, with unique creation indices;
- every hypothesis's poses, correspondences and constraints fit the two maps;
- it is deterministic: the same inputs give the same ranking, scores and correspondences;
- an empty correspondence set gives an empty, well-formed result.
"""

from __future__ import annotations

import numpy as np
import pytest

from deformap.config import Config
from deformap.methods import RankedHypotheses, method_names, run_method
from deformap.testing.correspondences import brute_force, from_pairs
from deformap.testing.roads import road_pair

SMALL = Config().replace(seeds=4, keep=3, iterations=3)
"""Small and quick: 4 seeds, 3 rounds of 3."""


@pytest.fixture(scope="module")
def task():
    rp = road_pair(120.0, shape="l", query_range=(0.1, 0.8), query_shift_m=0.3, descriptor_noise=0.25, seed=11)
    return rp.query, rp.reference, brute_force(rp.query, rp.reference, seeds=SMALL.retrieval.seeds)


_FIRST_RUNS: dict[str, RankedHypotheses] = {}


def _first_run(task, name: str) -> RankedHypotheses:
    """Each method's run on the task, made once and shared by the tests below."""
    if name not in _FIRST_RUNS:
        query, reference, c = task
        _FIRST_RUNS[name] = run_method(name, query, reference, c, SMALL)
    return _FIRST_RUNS[name]


def _fingerprint(ranked: RankedHypotheses) -> list[tuple]:
    return [(h.index, h.score, h.failed, tuple(map(tuple, np.asarray(h.constraints).reshape(-1, 2).tolist())),
             None if h.correspondences is None else np.asarray(h.correspondences).tobytes()) for h in ranked]


@pytest.mark.parametrize("name", method_names())
def test_ranked_output_that_fits_the_maps(task, name: str) -> None:
    query, reference, c = task
    ranked = _first_run(task, name)
    assert isinstance(ranked, RankedHypotheses) and ranked.method == name
    assert len(ranked) > 0, "a task with correspondences gives hypotheses"
    oks = [h.ok for h in ranked]
    assert oks == sorted(oks, reverse=True), "failed hypotheses rank after every solvable one"
    assert len({h.index for h in ranked}) == len(ranked)
    assert ranked.solves >= 0 and ranked.solve_seconds >= 0.0 and ranked.seconds >= 0.0
    assert ranked.failed == sum(1 for h in ranked if not h.ok)
    for h in ranked:
        constraints = np.asarray(h.constraints, dtype=np.int64).reshape(-1, 2)
        assert constraints.shape[0] >= 1
        assert (constraints[:, 0] >= 0).all() and (constraints[:, 0] < len(query)).all()
        assert (constraints[:, 1] >= 0).all() and (constraints[:, 1] < len(reference)).all()
        corr = np.asarray(h.correspondences)
        assert corr.shape == (len(query),) and corr.dtype.kind == "i"
        assert ((corr >= -1) & (corr < len(reference))).all()
        if h.ok:
            assert h.merged_query.shape == (len(query), 3) and h.merged_reference.shape == (len(reference), 3)
            assert np.isfinite(h.merged_query).all() and np.isfinite(h.merged_reference).all()
            assert h.score is not None and 0 <= h.score <= c.pairs.shape[0]
        else:
            assert h.merged_query is None and h.score is None and (corr == -1).all()


@pytest.mark.parametrize("name", method_names())
def test_deterministic_for_the_same_inputs(task, name: str) -> None:
    query, reference, c = task
    again = run_method(name, query, reference, c, SMALL)
    assert _fingerprint(_first_run(task, name)) == _fingerprint(again)


@pytest.mark.parametrize("name", method_names())
def test_empty_correspondences_give_an_empty_well_formed_result(task, name: str) -> None:
    query, reference, _ = task
    ranked = run_method(name, query, reference, from_pairs(np.zeros((0, 2), int), np.zeros(0)), SMALL)
    assert isinstance(ranked, RankedHypotheses) and ranked.method == name
    assert len(ranked) == 0 and list(ranked) == [] and ranked.failed == 0 and ranked.solves == 0
