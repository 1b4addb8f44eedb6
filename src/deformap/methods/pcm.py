"""``pcm``: pairwise consistent measurement set maximisation (Mangelson, Dominic, Eustice,
Vasudevan, ICRA 2018) on deformap's tasks.

1. The consistency graph of the correspondences C: one vertex per pair of C, an edge where two
   pairs pass the pairwise test of :mod:`deformap.consistency` (SE(2) cycle through both maps'
   odometry and both loops, chi-square 3 dof at ``config.pcm.probability``).
2. Its maximum clique (:mod:`deformap.methods.cliques`: exact, networkx, within
   ``config.pcm.clique_budget`` enumerated maximal cliques per task; a greedy clique, flagged,
   once the cap is hit).
3. The merged pose graph solved with the clique's pairs as loops, from the rigid alignment of the
   clique's most similar pair (smallest descriptor distance).

Ranked output: up to ``config.pcm.cliques`` hypotheses from vertex-disjoint cliques, found by
peeling: the maximum clique, then the maximum clique of C without its pairs, and so on; ranked by
clique size, then score (pairs of C within D in the merged map), then the order found. Each
hypothesis's ``constraints`` are its clique's pairs (sorted by descriptor distance), its
``origin`` is ``"clique"`` (proven maximum among the pairs left) or ``"greedy clique"`` (the work
cap was hit), and its ``seed_pair`` the clique's most similar pair.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from deformap.config import Config
from deformap.consistency import consistency_matrix
from deformap.hypotheses import CorrespondenceSet, Hypothesis, rigid_seed
from deformap.maps import Map
from deformap.methods.cliques import peeled_cliques
from deformap.methods.registry import register_method
from deformap.methods.result import RankedHypotheses
from deformap.methods.run_state import MethodRun
from deformap.methods.solved import solved_hypothesis

EXACT = "clique"
GREEDY = "greedy clique"


@register_method("pcm", "maximum clique of pairwise-consistent correspondences (Mangelson et al. 2018), solved as loops")
def pcm(query: Map, reference: Map, retrieval: CorrespondenceSet, config: Config | None = None) -> RankedHypotheses:
    """PCM's hypotheses from the largest vertex-disjoint cliques, best first (module docstring)."""
    config = config or Config()
    run = MethodRun(query, reference, retrieval, config)
    pairs, distances = run.correspondences.pairs, run.correspondences.distances
    adjacency = consistency_matrix(query, reference, pairs, config)
    cliques = peeled_cliques(adjacency, distances, config.pcm.cliques, config.pcm.clique_budget)
    hypotheses: list[Hypothesis] = []
    sizes: list[int] = []
    for clique in cliques:
        members = clique.vertices[np.argsort(distances[clique.vertices], kind="stable")]
        seed_pair = tuple(int(v) for v in pairs[members[0]])
        index = len(hypotheses)
        start = rigid_seed(index, query, reference, seed_pair, float(distances[members[0]]), pairs, config)
        origin = EXACT if clique.exact else GREEDY
        if members.size == 1:  # the rigid alignment is the exact optimum of a one-loop graph
            h = dataclasses.replace(start, origin=origin)
        else:
            h = solved_hypothesis(index, run.graph, pairs[members], start, origin, config, pairs)
        hypotheses.append(h)
        sizes.append(int(members.size))
    ranked = sorted(range(len(hypotheses)), key=lambda i: (-sizes[i],) + hypotheses[i].rank_key())
    return run.result("pcm", [hypotheses[i] for i in ranked])
