"""What a map-matching method returns: its hypotheses, best first, and what they cost."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from deformap.hypotheses import Hypothesis


@dataclass(frozen=True)
class RankedHypotheses(Sequence[Hypothesis]):
    """A method's output: hypotheses best first, and what it cost.

    Behaves as a sequence of :class:`~deformap.hypotheses.Hypothesis`.

    Attributes:
        method: the method's name.
        hypotheses: the ranked hypotheses.
        solves: graph solves run.
        solve_seconds: time spent in graph solves (building the loop factors included).
        seconds: the method's total wall time (building the shared graph, seeds, scoring).
        exhausted: hypotheses found, when due to make a child, to have no candidate constraint left
            (each counted once; a multiple run then passes them over).
        front_end: the retrieval front-end whose C the method ran on (set by the pipeline,
            :func:`deformap.matching.match`; None when the method was called directly).
        seeds: (k, 2) the seed pairs (query index, reference index) the method grew hypotheses
            from, where it records them (``robust``); None otherwise.
    """

    method: str
    hypotheses: tuple[Hypothesis, ...]
    solves: int = 0
    solve_seconds: float = 0.0
    seconds: float = 0.0
    exhausted: int = 0
    front_end: str | None = None
    seeds: NDArray[np.int64] | None = None

    def __len__(self) -> int:
        return len(self.hypotheses)

    def __getitem__(self, i):  # type: ignore[override]
        return self.hypotheses[i]

    def __iter__(self) -> Iterator[Hypothesis]:
        return iter(self.hypotheses)

    @property
    def failed(self) -> int:
        """How many hypotheses' solves failed."""
        return sum(1 for h in self.hypotheses if not h.ok)
