"""The whole matching pipeline in one call: retrieval, then one registered method.

``match(query, reference, "robust")`` is what ``deformap match`` runs by default.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from deformap.config import Config
from deformap.maps import Map
from deformap.methods import RankedHypotheses, get_method, run_method
from deformap.methods.robust_verdict import Verdict, judge
from deformap.retrieval import RetrievalResult, retrieve


@dataclass(frozen=True)
class MatchOutcome:
    """The retrieval result, the ranked hypotheses of one match, and the verdict on them
    (whether the two maps match at all: :mod:`deformap.methods.robust_verdict`, docs/verdict.md)."""

    retrieval: RetrievalResult
    ranked: RankedHypotheses
    verdict: Verdict | None = None


def match(query: Map, reference: Map, method: str = "robust", config: Config | None = None,
          brute_force: bool | None = None) -> MatchOutcome:
    """Retrieve image correspondences (docs/design.md, "Retrieval") with the front-end ``method``
    runs on (:attr:`deformap.methods.MethodSpec.front_end`: the configured ``retrieval`` for all
    but ``robust``, which takes ``robust_retrieval``) and rank hypotheses with ``method``."""
    config = config or Config()
    front_end = get_method(method).front_end(config)
    retrieval = retrieve(query, reference, config.replace(retrieval=front_end), brute_force=brute_force)
    ranked = run_method(method, query, reference, retrieval, config)
    verdict = judge(query.poses, reference.poses, ranked, retrieval.pairs, config.match_radius_m, config.whole_session)
    return MatchOutcome(retrieval=retrieval, ranked=ranked, verdict=verdict)


def retrieval_summary(retrieval: RetrievalResult) -> dict[str, Any]:
    """The facts of a retrieval result worth recording beside the hypotheses."""
    return dict(retrieval.to_dict())
