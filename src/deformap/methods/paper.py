"""The three map-matching methods of the paper: ``naive``, ``single``, ``multiple``.

- naive: the K rigid seeds ranked by their seed pair's L2 distance (ascending).
- single: each seed makes one child (one new constraint, solve, score); the K children ranked by
  score. A seed left with no candidate constraint stands in for its child, as is.
- multiple: the K seeds, then M times: the best K' hypotheses generated so far (all generations,
  seeds included) each make one child; all K + K'M hypotheses ranked by score. A hypothesis with
  no candidate left is passed over and the next best takes its turn, so the count stays K + K'M
  while any hypothesis can still make a child.

Ranking ties go to creation order; hypotheses whose solve failed are kept, ranked last, with
their reason. Every method scores with :func:`deformap.hypotheses.score_merged`, i.e. with
:mod:`deformap.scoring`, the evaluation's own notion of consistency. docs/design.md describes
the algorithm and its parameters.
"""

from __future__ import annotations

from deformap.config import Config
from deformap.hypotheses import CorrespondenceSet, Hypothesis
from deformap.maps import Map
from deformap.methods.registry import register_method
from deformap.methods.result import RankedHypotheses
from deformap.methods.run_state import MethodRun, rank_by_score


@register_method("naive", "rigid seeds ranked by descriptor L2 distance (no deformation)")
def naive(query: Map, reference: Map, retrieval: CorrespondenceSet, config: Config | None = None) -> RankedHypotheses:
    """The K rigid seeds ranked by their seed pair's descriptor L2 distance, smallest first."""
    run = MethodRun(query, reference, retrieval, config or Config())
    seeds = run.make_seeds()
    ranked = sorted(seeds, key=lambda h: (h.seed_distance, h.index))
    return run.result("naive", ranked)


@register_method("single", "one deformation (one added loop constraint) per seed, ranked by score")
def single(query: Map, reference: Map, retrieval: CorrespondenceSet, config: Config | None = None) -> RankedHypotheses:
    """Each seed makes one child with one new constraint; the K children ranked by score."""
    run = MethodRun(query, reference, retrieval, config or Config())
    out: list[Hypothesis | None] = []
    expansions = []
    for seed in run.make_seeds():
        constraint = run.candidate(seed)
        if constraint is None:
            out.append(seed)  # nothing inconsistent left to add: the seed is its own best deformation
        else:
            out.append(None)
            expansions.append((seed, constraint))
    children = iter(run.expand_many(expansions))  # independent children: one batch of solves
    ranked = [h if h is not None else next(children) for h in out]
    return run.result("single", rank_by_score(ranked))


@register_method("multiple", "preemptive re-ranking of seeds and their deformations (the paper's method)")
def multiple(query: Map, reference: Map, retrieval: CorrespondenceSet,
             config: Config | None = None) -> RankedHypotheses:
    """The preemption scheme: K seeds, then M rounds in which the best K' hypotheses so far each
    make one child; all K + K'M hypotheses ranked by score."""
    config = config or Config()
    run = MethodRun(query, reference, retrieval, config)
    run.make_seeds()
    for _ in range(config.paper.iterations):
        parents: list[tuple[Hypothesis, int]] = []
        # The pool is ranked once per round, before any child of the round exists.
        for h in rank_by_score(run.hypotheses):
            if len(parents) == config.paper.keep or not h.ok:
                break  # failed hypotheses rank last: none after this can be a parent
            constraint = run.candidate(h)
            if constraint is None:
                continue
            parents.append((h, constraint))
        if not parents:
            break
        # The round's children are independent: their solves run as one batch.
        run.expand_many(parents)
    return run.result("multiple", rank_by_score(run.hypotheses))
