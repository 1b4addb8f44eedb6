"""The whole matching pipeline in one call: retrieval, then one registered method.

``match(query, reference, "robust")`` is what ``deformap match`` runs by default.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from deformap.config import Config
from deformap.maps import Map
from deformap.methods import RankedHypotheses, run_method


@dataclass(frozen=True)
class MatchOutcome:
    """The retrieval result and the ranked hypotheses of one match."""

    retrieval: Any
    ranked: RankedHypotheses


def match(query: Map, reference: Map, method: str = "robust", config: Config | None = None,
          brute_force: bool | None = None) -> MatchOutcome:
    """Retrieve image correspondences (SPEC section 2) and rank hypotheses with ``method``."""
    from deformap.retrieval import retrieve

    config = config or Config()
    retrieval = retrieve(query, reference, config, brute_force=brute_force)
    return MatchOutcome(retrieval=retrieval, ranked=run_method(method, query, reference, retrieval, config))


def retrieval_summary(retrieval: Any) -> dict[str, Any]:
    """The facts of a retrieval result worth recording beside the hypotheses."""
    if hasattr(retrieval, "to_dict"):
        return dict(retrieval.to_dict())
    out: dict[str, Any] = {
        "correspondences": int(len(retrieval.pairs)),
        "seeds": [[int(q), int(r), float(d)] for (q, r), d in zip(retrieval.seeds.tolist(), retrieval.seed_distances.tolist())],
    }
    for name in ("queries", "queries_with_candidates", "buckets_probed", "candidates_compared", "buckets_dropped"):
        value = getattr(retrieval, name, None)
        if isinstance(value, (int, float)):
            out[name] = value
    return out
