"""The one matching pipeline: choose the front-end, retrieve, run the method.

Every command that matches two maps calls :func:`match`: ``deformap match``, the benchmark's task
runner (:mod:`deformap.experiment.runner`) and the merge's pair job
(:mod:`deformap.multisession.pairjob`). docs/design.md, "The pipeline", draws its data flow::

    query, reference (Map), method name, Config
        -> front-end = the method's (MethodSpec.front_end(config)), resolved here only
        -> retrieval (IndexCache when given: one index fit per reference map and config)
        -> the method (query, reference, retrieval, config)
        -> MatchOutcome(retrieval, ranked hypotheses with their front-end, timings)

``match(query, reference)`` (:data:`DEFAULT_METHOD`, ``robust`` on its own front-end) is what
``deformap match`` and ``deformap merge`` run by default.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import MutableMapping
from dataclasses import dataclass
from typing import Any

from deformap import progress
from deformap.config import Config
from deformap.maps import Map, same_session
from deformap.methods import RankedHypotheses, get_method
from deformap.retrieval import RetrievalResult
from deformap.retrieval.cache import IndexCache
from deformap.methods.robust.verdict import Appearance, Verdict, VerdictRule, judge


@dataclass(frozen=True)
class MatchOutcome:
    """One run of the pipeline.

    Attributes:
        retrieval: the retrieval result the method ran on (image correspondences C and seeds).
        ranked: the method's ranked hypotheses; ``ranked.front_end`` names the front-end.
        front_end: the retrieval front-end's name (``"given"`` when the caller supplied C).
        retrieval_seconds: wall seconds of the retrieval in this call (0 when it was reused).
        method_seconds: wall seconds of the method alone.
        method_cpu_seconds: process CPU seconds of the method alone (one core).
        verdict: whether the two maps match at all (:mod:`deformap.methods.robust.verdict`,
            docs/verdict.md), judged on the ranked hypotheses.
    """

    retrieval: RetrievalResult
    ranked: RankedHypotheses
    front_end: str
    retrieval_seconds: float = 0.0
    method_seconds: float = 0.0
    method_cpu_seconds: float = 0.0
    verdict: Verdict | None = None


DEFAULT_METHOD = "robust"
"""The method :func:`match`, ``deformap match`` and ``deformap merge`` run unless told otherwise."""

GIVEN_FRONT_END = "given"
"""The front-end recorded when the caller hands :func:`match` its own C."""


def front_end_of(method: str, config: Config) -> str:
    """The retrieval front-end ``method`` runs on under ``config`` (:attr:`MethodSpec.front_end`)."""
    return get_method(method).front_end(config)


def run_retrieval(front_end: str, query: Map, reference: Map, config: Config,
                  cache: IndexCache | None = None) -> RetrievalResult:
    """C and the seeds between two maps with the named front-end; the reference map's index is
    taken from ``cache`` when one is given (fitted once per reference map and config; the same
    result either way)."""
    cfg = config.replace(retrieval=front_end)
    if cache is None:
        from deformap.retrieval import build_index

        return build_index(reference.descriptors, cfg, reference.name).search(query.descriptors, query.name)
    return cache.index(reference.descriptors, cfg, reference.name).search(query.descriptors, query.name)


def match(query: Map, reference: Map, method: str = DEFAULT_METHOD, config: Config | None = None, *,
          cache: IndexCache | None = None, retrievals: MutableMapping[str, RetrievalResult] | None = None,
          retrieval: RetrievalResult | None = None) -> MatchOutcome:
    """Retrieve image correspondences (docs/design.md, "Retrieval") with the front-end ``method``
    runs on and rank hypotheses with ``method`` (module docstring).

    Args:
        cache: fitted indexes to reuse across calls (:class:`~deformap.retrieval.cache.IndexCache`).
        retrievals: results by front-end name shared by calls on the same two maps: a front-end
            found there is not run again, one run here is added.
        retrieval: C to run the method on instead of any front-end's (recorded as ``"given"``).

    Two maps of one session (:func:`deformap.maps.same_session`) are matched on the session's
    revisits: each image's nearest images more than ``loop_travel_m`` away in travel (recorded
    as ``"revisits"``), so the hypotheses are its loop closures, not its neighbouring images.
    """
    config = config or Config()
    spec = get_method(method)
    retrieval_seconds = 0.0
    one_session = same_session(query, reference)
    if retrieval is not None:
        front_end = GIVEN_FRONT_END
    elif one_session:
        from deformap.retrieval.revisits import REVISITS, revisit_retrieval

        started = time.perf_counter()
        front_end, retrieval = REVISITS, revisit_retrieval(query, config)
        retrieval_seconds = time.perf_counter() - started
    else:
        front_end = spec.front_end(config)
        found = None if retrievals is None else retrievals.get(front_end)
        if found is None:
            started = time.perf_counter()
            found = run_retrieval(front_end, query, reference, config, cache)
            retrieval_seconds = time.perf_counter() - started
            if retrievals is not None:
                retrievals[front_end] = found
        retrieval = found
    progress.advance("retrieval", len(retrieval.pairs))
    progress.advance("seeds", len(retrieval.seeds))
    started, cpu_started = time.perf_counter(), time.process_time()
    ranked = spec.function(query, reference, retrieval, config)
    method_seconds, cpu_seconds = time.perf_counter() - started, time.process_time() - cpu_started
    ranked = dataclasses.replace(ranked, front_end=front_end)
    verdict = judge(query.poses, reference.poses, ranked, retrieval.pairs, VerdictRule.for_maps(query, reference, config),
                    Appearance.of(query, reference, getattr(retrieval, "l2_grid", None)))
    return MatchOutcome(retrieval, ranked, front_end, retrieval_seconds, method_seconds, cpu_seconds, verdict)


def retrieval_summary(retrieval: RetrievalResult) -> dict[str, Any]:
    """The facts of a retrieval result worth recording beside the hypotheses."""
    return dict(retrieval.to_dict())
