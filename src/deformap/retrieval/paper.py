"""Front-end ``paper``: the paper's compact binary codes in one hash table (docs/design.md, "Retrieval").

PCA of the reference descriptors -> ``code_bits``-bit codes (:mod:`.codes`) -> hash table over the
reference codes, probed within ``hamming_radius`` with buckets over ``bucket_cap`` ignored
(:mod:`.hashtable`) -> L2 re-rank of the candidates on the full descriptors, ``per_query`` kept per
query image -> the ``seeds`` best pairs overall. Only the first ``code_bits`` principal directions
make the codes, so only those are computed (the PCA's cost is in the directions it solves for).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from deformap.config import Config
from deformap.retrieval.codes import BinaryProjection, fit_binary_projection
from deformap.retrieval.common import as_descriptors, assemble, check_pair, check_pca_inputs
from deformap.retrieval.distances import pair_l2
from deformap.retrieval.hashtable import HashTable
from deformap.retrieval.pca import fit_pca
from deformap.retrieval.registry import register_front_end
from deformap.retrieval.result import RetrievalResult


@dataclass(frozen=True, eq=False)
class ReferenceIndex:
    """The ``paper`` index of one reference map: its PCA/code projection, hash table and full
    descriptors (kept for the L2 re-rank). Build once with :func:`build_paper_index`, search many
    queries.

    Attributes:
        name: the reference map's name (for error messages).
        config: the parameters it was built with (the search uses the same).
        descriptors: (R, D) float32 reference descriptors.
        projection: PCA + median thresholds giving the codes.
        codes: (R,) int64 reference codes.
        table: the hash table over ``codes``.
        seconds_fit: wall seconds the build took.
    """

    name: str
    config: Config
    descriptors: NDArray[np.float32]
    projection: BinaryProjection
    codes: NDArray[np.int64]
    table: HashTable
    seconds_fit: float = 0.0
    front_end: str = "paper"

    @property
    def size(self) -> int:
        return int(self.descriptors.shape[0])

    def index_nbytes(self) -> int:
        """Bytes of the search structure proper (codes + hash table), excluding the PCA model
        (shared by all images) and the full descriptors (held by the map anyway)."""
        return int(self.codes.nbytes + self.table.nbytes)

    def model_nbytes(self) -> int:
        """Bytes of the fitted model shared by all images (the PCA directions and mean)."""
        return int(self.projection.pca.nbytes + self.projection.thresholds.nbytes)

    def search(self, query_descriptors: ArrayLike, query_name: str = "query") -> RetrievalResult:
        """Hash-path retrieval of (Q, D) query descriptors against this reference."""
        start = time.perf_counter()
        query = as_descriptors(query_descriptors, query_name, "query")
        check_pair(query, self.descriptors, query_name, self.name)
        cfg = self.config
        candidates = self.table.probe(self.projection.encode(query), cfg.retrieval.hamming_radius, cfg.retrieval.bucket_cap)
        distance = pair_l2(query, self.descriptors, candidates.query, candidates.reference)
        result = assemble(candidates.query, candidates.reference, distance, query.shape[0], cfg,
                          candidates.buckets_probed, candidates.buckets_dropped)
        return dataclasses.replace(result, front_end=self.front_end, seconds_fit=self.seconds_fit,
                                   seconds_search=time.perf_counter() - start)


def fit_codes(reference: NDArray[np.float32], config: Config) -> tuple[BinaryProjection, NDArray[np.int64]]:
    """The paper's ``code_bits``-bit projection fitted on (R, D) reference descriptors, and their codes."""
    pca = fit_pca(reference, config.retrieval.code_bits)
    projected = pca.transform(reference)
    projection = fit_binary_projection(pca, projected, config.retrieval.code_bits)
    codes = projection.encode_projected(projected)
    codes.setflags(write=False)
    return projection, codes


@register_front_end("paper", "the paper's 20-bit PCA codes in one hash table, probed within hamming_radius, "
                    "buckets over bucket_cap ignored, L2 re-rank")
def build_paper_index(reference_descriptors: ArrayLike, config: Config, name: str = "reference") -> ReferenceIndex:
    """Fit the PCA and codes on (R, D) reference descriptors and bucket them (docs/design.md, "Retrieval", steps 1-3).

    Raises :class:`RetrievalError` for an empty reference, fewer than ``pca_dim`` images or
    dimensions, or ``code_bits > pca_dim``.
    """
    start = time.perf_counter()
    ref = as_descriptors(reference_descriptors, name, "reference")
    check_pca_inputs(ref, name, config)
    projection, codes = fit_codes(ref, config)
    table = HashTable.build(codes, config.retrieval.code_bits)
    return ReferenceIndex(name=name, config=config, descriptors=ref, projection=projection, codes=codes,
                          table=table, seconds_fit=time.perf_counter() - start)
