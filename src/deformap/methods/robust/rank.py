"""Which grown ``robust`` hypotheses are ranked: the plausible alternatives to the best ones.

Two hypotheses of one task are two explanations of the same evidence, the loops each holds
after its residual gate. Where they disagree, a loop of one lies farther than D
(``match_radius_m``) apart in the other's merged map: the other cannot hold it. Let ``j`` be the
loops of a hypothesis ``h`` that a better-ranked hypothesis ``g`` violates and ``k`` the loops of
``g`` that ``h`` violates. Only these ``j + k`` loops tell the two apart. If ``h`` were as
plausible as ``g`` each of them would be as likely to side with either (a sign test), so ``h`` is
dropped when ``P(X <= j)`` for ``X ~ Binomial(j + k, 1/2)`` is below ``alpha``: ``g`` explains
significantly more of the disagreeing evidence. ``h`` is tested against every better hypothesis
kept before it.

This is what a plain score ratio misses. A hypothesis from a false seed that reaches half the best
score through aliased pairs contradicts the best on nearly all of its loops and the best on all of
its own (``j`` and ``k`` both large, ``j`` well below ``k``): dropped. A weaker deformation of the
best answer (right near its seed, wrong far from it) holds few loops the best violates (``j``
small) and violates many of the best's: dropped as well, although it agrees with the best where
it has loops. Two hypotheses that share the answer (``j = k = 0``) or split the evidence evenly
are both kept.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.stats import binom

from deformap.hypotheses import Hypothesis


def violated(loops: NDArray[np.int64], merged_query: NDArray[np.float64], merged_reference: NDArray[np.float64],
             radius_m: float) -> int:
    """How many of ``loops`` (k, 2) lie farther than ``radius_m`` apart in the given merged map."""
    if loops.shape[0] == 0:
        return 0
    gap = merged_query[loops[:, 0], :2] - merged_reference[loops[:, 1], :2]
    return int((np.einsum("ij,ij->i", gap, gap) > radius_m * radius_m).sum())


def outweighed(j: int, k: int, alpha: float) -> bool:
    """True when ``k`` disagreeing loops against ``j`` are significantly more (one-sided sign test)."""
    return j + k > 0 and float(binom.cdf(j, j + k, 0.5)) < alpha


def plausible(ranked: Sequence[Hypothesis], alpha: float, radius_m: float) -> list[int]:
    """Indices into ``ranked`` (best first) of the hypotheses no better-ranked kept one outweighs.

    The first is always kept; ``alpha`` <= 0 keeps all.
    """
    if alpha <= 0:
        return list(range(len(ranked)))
    loops = [np.asarray(h.constraints, dtype=np.int64).reshape(-1, 2) for h in ranked]
    kept: list[int] = []
    for i, h in enumerate(ranked):
        ok = True
        for g in kept:
            j = violated(loops[i], np.asarray(ranked[g].merged_query), np.asarray(ranked[g].merged_reference), radius_m)
            k = violated(loops[g], np.asarray(h.merged_query), np.asarray(h.merged_reference), radius_m)
            if outweighed(j, k, alpha):
                ok = False
                break
        if ok:
            kept.append(i)
    return kept
