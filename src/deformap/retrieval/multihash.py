"""Front-end ``multihash``: the paper's binary codes pushed further, with several hash tables of
independent bits and a larger probing radius.

Fit (once per reference map): a ``pca_dim``-dimensional PCA subspace (randomized range finder,
:func:`deformap.retrieval.pca.fit_subspace`); table 0 hashes the first ``code_bits`` PCA
coordinates, as the paper does; each further table ``t`` (``multihash_tables`` in all) hashes
``code_bits`` coordinates of a random rotation of the PCA features (an orthonormal basis drawn
from ``multihash_seed``), so its bits are independent of the other tables' directions. Every bit
is thresholded at the reference median (:func:`deformap.retrieval.codes.median_split`), as the
paper's.

Search: each query probes every table within Hamming radius ``multihash_radius``, buckets over
``bucket_cap`` ignored; the union of the candidates over the tables is re-ranked by full-descriptor
L2 and the usual selection keeps ``per_query`` per query and the ``seeds`` best.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from deformap.config import Config
from deformap.retrieval.codes import median_split
from deformap.retrieval.common import as_descriptors, assemble, check_pair, check_pca_inputs
from deformap.retrieval.distances import pair_l2
from deformap.retrieval.hashtable import HashTable
from deformap.retrieval.pca import Pca, fit_subspace
from deformap.retrieval.registry import register_front_end
from deformap.retrieval.result import RetrievalResult


def table_directions(pca_dim: int, bits: int, tables: int, seed: int) -> NDArray[np.float32]:
    """(tables, pca_dim, bits) float32 projections of the PCA features onto each table's bits:
    the first ``bits`` PCA axes for table 0, orthonormal random directions for the others."""
    rng = np.random.default_rng(seed)
    out = np.empty((tables, pca_dim, bits), dtype=np.float32)
    out[0] = np.eye(pca_dim, bits, dtype=np.float32)
    for t in range(1, tables):  # a few tables: the loop is over tables, not images
        basis, _ = np.linalg.qr(rng.standard_normal((pca_dim, bits)))
        out[t] = basis.astype(np.float32)
    return out


def table_features(projected: NDArray[np.float32], directions: NDArray[np.float32]) -> NDArray[np.float32]:
    """(T, N, bits) coordinates of (N, pca_dim) PCA features along each table's directions (one
    computation for the thresholds and the codes, so that rounding agrees between them)."""
    # float64 accumulation, as in Pca.transform: a row's features must not depend on its batch
    rows = np.asarray(projected, dtype=np.float64)
    return np.stack([(rows @ d.astype(np.float64)).astype(np.float32) for d in directions])


@dataclass(frozen=True, eq=False)
class MultiHashIndex:
    """The ``multihash`` index of one reference map.

    Attributes:
        name: the reference map's name.
        config: its parameters (``multihash_*``, ``code_bits``, ``bucket_cap``, ``pca_dim``, ...).
        descriptors: (R, D) float32 reference descriptors (for the re-rank).
        pca: the PCA subspace.
        directions: (T, pca_dim, code_bits) projections of the PCA features onto each table's bits.
        thresholds: (T, code_bits) float32 reference medians of those projections.
        tables: the T hash tables over the reference codes.
        seconds_fit: wall seconds of the build.
    """

    name: str
    config: Config
    descriptors: NDArray[np.float32]
    pca: Pca
    directions: NDArray[np.float32]
    thresholds: NDArray[np.float32]
    tables: tuple[HashTable, ...]
    seconds_fit: float = 0.0
    front_end: str = "multihash"

    @property
    def size(self) -> int:
        return int(self.descriptors.shape[0])

    def index_nbytes(self) -> int:
        """Bytes of the tables (each holds every reference image once)."""
        return int(sum(t.nbytes for t in self.tables))

    def model_nbytes(self) -> int:
        """Bytes of the PCA model and the tables' projections, shared by all images."""
        return int(self.pca.nbytes + self.directions.nbytes + self.thresholds.nbytes)

    def codes(self, projected: NDArray[np.float32]) -> NDArray[np.int64]:
        """(T, N) int64 codes of (N, pca_dim) PCA features."""
        weights = np.left_shift(np.int64(1), np.arange(self.config.retrieval.code_bits, dtype=np.int64))
        bits = table_features(projected, self.directions) > self.thresholds[:, None, :]
        return bits.astype(np.int64) @ weights

    def search(self, query_descriptors: ArrayLike, query_name: str = "query") -> RetrievalResult:
        """Probe every table, merge the candidates, re-rank by full L2."""
        start = time.perf_counter()
        query = as_descriptors(query_descriptors, query_name, "query")
        check_pair(query, self.descriptors, query_name, self.name)
        cfg = self.config
        codes = self.codes(self.pca.transform(query))
        keys, probed, dropped = [], 0, 0
        for table, table_codes in zip(self.tables, codes):  # a few tables, each probed in one batch
            found = table.probe(table_codes, cfg.retrieval.multihash.radius, cfg.retrieval.bucket_cap)
            keys.append(found.query * self.size + found.reference)
            probed += found.buckets_probed
            dropped += found.buckets_dropped
        unique = np.unique(np.concatenate(keys)) if keys else np.zeros(0, dtype=np.int64)
        qi, ri = unique // self.size, unique % self.size
        distance = pair_l2(query, self.descriptors, qi, ri)
        result = assemble(qi, ri, distance, query.shape[0], cfg, probed, dropped)
        return dataclasses.replace(result, front_end=self.front_end, seconds_fit=self.seconds_fit,
                                   seconds_search=time.perf_counter() - start)


@register_front_end("multihash", "multihash_tables hash tables of code_bits independent bits (table 0 the "
                    "paper's), probed within multihash_radius, L2 re-rank")
def build_multihash_index(reference_descriptors: ArrayLike, config: Config, name: str = "reference") -> MultiHashIndex:
    """Fit the PCA subspace and the tables on (R, D) reference descriptors."""
    start = time.perf_counter()
    ref = as_descriptors(reference_descriptors, name, "reference")
    check_pca_inputs(ref, name, config)
    pca = fit_subspace(ref, config.retrieval.pca_dim, power_iterations=config.retrieval.pca_power_iterations)
    projected = pca.transform(ref)
    directions = table_directions(config.retrieval.pca_dim, config.retrieval.code_bits, config.retrieval.multihash.tables, config.retrieval.multihash.seed)
    directions.setflags(write=False)
    thresholds = np.stack([median_split(f) for f in table_features(projected, directions)])
    thresholds.setflags(write=False)
    index = MultiHashIndex(name=name, config=config, descriptors=ref, pca=pca, directions=directions,
                           thresholds=thresholds, tables=())
    tables = tuple(HashTable.build(c, config.retrieval.code_bits) for c in index.codes(projected))
    return dataclasses.replace(index, tables=tables, seconds_fit=time.perf_counter() - start)
