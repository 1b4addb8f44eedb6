"""Where accuracy is lost: per-task diagnostics from ground truth (never seen by a method), and
their means over a benchmark's tasks.

Per task (registered with :mod:`deformap.experiment.diagnostics`, so every task result carries
them under ``diagnostics``):

- ``correspondences``: per retrieval front-end, |C| (``pairs``), the pairs of C within D in
  ground truth (``true_pairs``), the query poses with at least one true pair (``covered_query_poses``,
  of ``query_poses``), the true seeds and the seed precision;
- ``oracle``: per method, the best F among all the hypotheses it produced;
- ``ceiling_true_c``: F of the merged graph solved with every true pair of C (configured
  front-end) as a loop, from the rigid alignment of the most similar true pair; 0 when C holds
  no true pair;
- ``ceiling_ground_truth``: F of the merged graph solved with every ground-truth correspondence
  (each query pose's nearest reference pose within D in ground truth) as a loop, from the rigid
  alignment of the closest one;
- ``loss``: per method, its ``1 - F@1`` attributed to one cause, checked in this order:
  ``retrieval`` (its front-end's C holds no true seed, or fewer than :data:`MIN_TRUE_PAIRS`
  true pairs), ``generation`` (oracle below :data:`GOOD_ORACLE_F`), ``ranking`` (oracle minus F@1
  above :data:`RANKING_GAP`), else ``other``. The four values of a task sum to ``1 - F@1``; the
  means over tasks sum to ``1 - mean F@1``.

A ceiling whose solve fails is recorded as None and left out of the means (their count is kept).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from deformap import scoring, session_evaluation
from deformap.assessment import ranked_qualities
from deformap.config import Config
from deformap.evaluation import evaluate_hypothesis
from deformap.experiment.diagnostics import register_diagnostic
from deformap.maps import Map
from deformap.methods.registry import configured_front_end
from deformap.session_evaluation import solve_with_loops

if TYPE_CHECKING:
    from deformap.experiment.judged import JudgedTask

MIN_TRUE_PAIRS = 5
"""Fewer true pairs of C than this: retrieval left too little to match on."""
GOOD_ORACLE_F = 0.9
"""An oracle F below this: the method never generated a good hypothesis."""
RANKING_GAP = 0.1
"""An oracle F above F@1 by more than this: a good hypothesis was made but not ranked first."""
CAUSES = ("retrieval", "generation", "ranking", "other")


def true_pairs(query: Map, reference: Map, pairs: np.ndarray, config: Config) -> np.ndarray:
    """(n,) bool: the pairs of C within D in ground truth."""
    return scoring.consistent(query.ground_truth, reference.ground_truth, pairs, config.match_radius_m)


def correspondence_facts(query: Map, reference: Map, pairs: np.ndarray, seeds: np.ndarray,
                         config: Config) -> dict[str, Any]:
    """|C|, its true pairs, the query poses they cover, the true seeds and the seed precision."""
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    seeds = np.asarray(seeds, dtype=np.int64).reshape(-1, 2)
    true = true_pairs(query, reference, pairs, config)
    true_seeds = int(true_pairs(query, reference, seeds, config).sum())
    return {
        "pairs": int(pairs.shape[0]),
        "true_pairs": int(true.sum()),
        "covered_query_poses": int(np.unique(pairs[true, 0]).size),
        "query_poses": len(query),
        "seeds": int(seeds.shape[0]),
        "true_seeds": true_seeds,
        "seed_precision": true_seeds / seeds.shape[0] if seeds.shape[0] else 0.0,
    }


def ceiling_f(query: Map, reference: Map, loops: np.ndarray, config: Config) -> float | None:
    """F of the merged graph solved with ``loops`` (k, 2) as loop constraints, started from the
    rigid alignment of ``loops[0]`` (:func:`deformap.session_evaluation.solve_with_loops`); 0.0
    without loops, None when the solve fails."""
    loops = np.asarray(loops, dtype=np.int64).reshape(-1, 2)
    if loops.shape[0] == 0:
        return 0.0
    solved = solve_with_loops(query, reference, loops, config)
    if solved is None:
        return None
    mq, mr = solved
    corr = scoring.pose_correspondences(mq, mr, config.match_radius_m)
    return evaluate_hypothesis(query.ground_truth, reference.ground_truth, mq, mr, corr,
                               config.match_radius_m).f_measure


def ground_truth_loops(query: Map, reference: Map, config: Config) -> np.ndarray:
    """(k, 2) the ground-truth correspondences (q, r), the closest pair (in ground truth) first."""
    return session_evaluation.ground_truth_loops(query.ground_truth, reference.ground_truth, config.match_radius_m)


def loss_attribution(f_at_1: float, oracle: float, retrieval_failed: bool) -> dict[str, float]:
    """``1 - f_at_1`` under the one cause that applies (module docstring), 0 under the others."""
    loss = {cause: 0.0 for cause in CAUSES}
    if retrieval_failed:
        cause = "retrieval"
    elif oracle < GOOD_ORACLE_F:
        cause = "generation"
    elif oracle - f_at_1 > RANKING_GAP:
        cause = "ranking"
    else:
        cause = "other"
    loss[cause] = 1.0 - f_at_1
    return loss


# -- the per-task diagnostics ----------------------------------------------------------------


@register_diagnostic("correspondences")
def correspondences(judged: JudgedTask) -> dict[str, dict[str, Any]]:
    """Per front-end: |C|, true pairs, covered query poses, true seeds, seed precision."""
    task = judged.input
    return {name: correspondence_facts(task.query, task.reference, r.pairs, r.seeds, task.config)
            for name, r in judged.retrievals.items()}


_last_oracle: list[Any] = [None, None]
"""(judged task, its oracles): ``loss`` reuses what ``oracle`` just computed for the same task."""


@register_diagnostic("oracle")
def oracle(judged: JudgedTask) -> dict[str, float]:
    """Per method: the best F among all its hypotheses."""
    if _last_oracle[0] is judged:
        return dict(_last_oracle[1])
    task = judged.input
    out = {}
    for name, ranked in judged.ranked.items():
        qualities = ranked_qualities(task.query, task.reference, ranked, task.config)
        out[name] = max((q.f_measure for q in qualities), default=0.0)
    _last_oracle[:] = [judged, out]
    return dict(out)


@register_diagnostic("ceiling_true_c")
def ceiling_true_c(judged: JudgedTask) -> float | None:
    """F with every true pair of the configured front-end's C as a loop. When no method of the run
    used that front-end (``--methods robust``), its C is retrieved here: the key always means the
    configured front-end's C (each front-end's own ceiling: ``ceiling_true_c_by_front_end``,
    :mod:`deformap.experiment.own_ceilings`)."""
    task = judged.input
    front_end = configured_front_end(task.config)
    retrieval = judged.retrievals.get(front_end)
    if retrieval is None:
        from deformap.retrieval import retrieve

        retrieval = retrieve(task.query, task.reference, task.config.replace(retrieval=front_end))
    pairs = np.asarray(retrieval.pairs, dtype=np.int64).reshape(-1, 2)  # sorted by descriptor distance
    return ceiling_f(task.query, task.reference, pairs[true_pairs(task.query, task.reference, pairs, task.config)],
                     task.config)


@register_diagnostic("ceiling_ground_truth")
def ceiling_ground_truth(judged: JudgedTask) -> float | None:
    """F with every ground-truth correspondence as a loop."""
    task = judged.input
    return ceiling_f(task.query, task.reference, ground_truth_loops(task.query, task.reference, task.config),
                     task.config)


@register_diagnostic("loss")
def loss(judged: JudgedTask) -> dict[str, dict[str, float]]:
    """Per method: its 1 - F@1 attributed to retrieval, generation, ranking or other."""
    task = judged.input
    oracles = oracle(judged)
    out = {}
    for name, qualities in judged.qualities.items():
        retrieval = judged.retrievals[judged.ranked[name].front_end]
        facts = correspondence_facts(task.query, task.reference, retrieval.pairs, retrieval.seeds, task.config)
        failed = facts["true_seeds"] == 0 or facts["true_pairs"] < MIN_TRUE_PAIRS
        f1 = qualities[0].f_measure if qualities else 0.0
        out[name] = loss_attribution(f1, oracles[name], failed)
    return out


# -- means over tasks ------------------------------------------------------------------------


def _mean(values: Sequence[float | None]) -> float | None:
    kept = [v for v in values if v is not None]
    return float(np.mean(kept)) if kept else None


def aggregate_diagnostics(results: Sequence[Mapping[str, Any]], methods: Sequence[str]) -> dict[str, Any]:
    """Means over task results (one scenario) of the diagnostics above; ``{}`` when the results
    lack them (a run before they existed). Keys: ``ceiling_true_c``, ``ceiling_ground_truth``,
    ``ceiling_failed`` (ceilings whose solve failed), ``oracle`` and ``f_at_1`` per method,
    ``loss`` per method and cause, ``correspondences`` per front-end (means)."""
    diags = [r.get("diagnostics") or {} for r in results]
    if not diags or not all("oracle" in d and "loss" in d for d in diags):
        return {}
    out: dict[str, Any] = {
        "ceiling_true_c": _mean([d.get("ceiling_true_c") for d in diags]),
        "ceiling_ground_truth": _mean([d.get("ceiling_ground_truth") for d in diags]),
        "ceiling_failed": sum(d.get(k) is None for d in diags for k in ("ceiling_true_c", "ceiling_ground_truth")),
        "oracle": {}, "f_at_1": {}, "loss": {},
    }
    for m in methods:
        if not all(m in d["oracle"] and m in d["loss"] for d in diags):
            continue
        out["oracle"][m] = _mean([d["oracle"][m] for d in diags])
        out["f_at_1"][m] = _mean([r["methods"][m]["f_measure"]["1"] for r in results])
        out["loss"][m] = {c: _mean([d["loss"][m][c] for d in diags]) for c in CAUSES}
    front_ends = set.intersection(*(set(d.get("correspondences", {})) for d in diags))
    out["correspondences"] = {
        fe: {k: _mean([d["correspondences"][fe][k] for d in diags])
             for k in ("pairs", "true_pairs", "covered_query_poses", "query_poses", "seed_precision")}
        for fe in sorted(front_ends)
    }
    return out


def diagnostics_markdown(diag: Mapping[str, Any]) -> str:
    """One scenario's diagnostics as Markdown: the ceilings, C's facts, and per method F@1, its
    oracle and the loss table (empty string without diagnostics)."""
    if not diag:
        return ""

    def f(v: float | None) -> str:
        return "" if v is None else f"{v:.3f}"

    lines = [f"Ceilings (mean F): all true pairs of C as loops **{f(diag['ceiling_true_c'])}**, "
             f"all ground-truth correspondences as loops **{f(diag['ceiling_ground_truth'])}**"
             + (f" ({diag['ceiling_failed']} ceiling solve(s) failed, left out)" if diag.get("ceiling_failed") else "")
             + ".", ""]
    for fe, c in diag.get("correspondences", {}).items():
        lines.append(f"C ({fe} retrieval), mean per task: {c['pairs']:.0f} pairs, {c['true_pairs']:.0f} true, "
                     f"{c['covered_query_poses']:.0f} of {c['query_poses']:.0f} query poses covered by a true pair, "
                     f"seed precision {c['seed_precision']:.2f}.")
    lines += ["", "| method | F@1 | oracle F | loss: retrieval | generation | ranking | other |", "|---|---|---|---|---|---|---|"]
    for m, lo in diag["loss"].items():
        lines.append(f"| {m} | {f(diag['f_at_1'][m])} | {f(diag['oracle'][m])} | "
                     + " | ".join(f(lo[c]) for c in CAUSES) + " |")
    return "\n".join(lines) + "\n"
