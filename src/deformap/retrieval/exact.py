"""Front-end ``exact``: exact L2 k-NN of every query image over all reference images.

The oracle of the tests and the baseline of the benchmark. It needs no PCA, so it also works on
references with fewer than ``pca_dim`` images; its "index" is the reference descriptors
themselves, centred once at build time for the float32 distance-matrix products
(:class:`deformap.retrieval.distances.ExhaustiveL2`).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from deformap.config import Config
from deformap.retrieval.common import as_descriptors, assemble_rows, check_pair
from deformap.retrieval.distances import ExhaustiveL2, pair_l2
from deformap.retrieval.registry import register_front_end
from deformap.retrieval.result import RetrievalResult


@dataclass(frozen=True, eq=False)
class ExactIndex:
    """All reference descriptors, searched exhaustively.

    Attributes:
        name: the reference map's name.
        config: ``per_query`` and ``seeds`` are read from it.
        descriptors: (R, D) float32 reference descriptors.
        prepared: the same, centred, with half their squared norms (for the ranking products).
        seconds_fit: wall seconds the build took (input checks and centring).
    """

    name: str
    config: Config
    descriptors: NDArray[np.float32]
    prepared: ExhaustiveL2
    seconds_fit: float = 0.0
    front_end: str = "exact"

    @property
    def size(self) -> int:
        return int(self.descriptors.shape[0])

    def index_nbytes(self) -> int:
        """The centred copy of the descriptors and their norms."""
        return self.prepared.nbytes

    def search(self, query_descriptors: ArrayLike, query_name: str = "query") -> RetrievalResult:
        """Each query's ``per_query`` nearest references by L2 over all of them.

        ``candidates_compared`` is Q x R, the probe counters are 0.
        """
        start = time.perf_counter()
        query = as_descriptors(query_descriptors, query_name, "query")
        check_pair(query, self.descriptors, query_name, self.name)
        qi, ri = self.prepared.nearest(query, self.config.retrieval.per_query)  # the same number of candidates per query
        distance = pair_l2(query, self.descriptors, qi, ri)
        shape = (query.shape[0], ri.size // query.shape[0])
        result = assemble_rows(ri.reshape(shape), distance.reshape(shape), self.config,
                               candidates_compared=query.shape[0] * self.size)
        return dataclasses.replace(result, front_end=self.front_end, seconds_fit=self.seconds_fit,
                                   seconds_search=time.perf_counter() - start)


@register_front_end("exact", "exact L2 k-NN over all reference images (brute force)")
def build_exact_index(reference_descriptors: ArrayLike, config: Config, name: str = "reference") -> ExactIndex:
    """Check (R, D) reference descriptors and prepare them for exhaustive search."""
    start = time.perf_counter()
    ref = as_descriptors(reference_descriptors, name, "reference")
    return ExactIndex(name=name, config=config, descriptors=ref, prepared=ExhaustiveL2(ref),
                      seconds_fit=time.perf_counter() - start)
