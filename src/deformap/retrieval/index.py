"""Retrieval of image correspondences between a query and a reference map (SPEC section 2).

Pipeline (hash path): PCA of the reference descriptors to ``pca_dim`` -> ``code_bits``-bit codes
(:mod:`.codes`) -> hash table over the reference codes, probed within ``hamming_radius`` with
buckets over ``bucket_cap`` ignored (:mod:`.hashtable`) -> L2 re-rank of the candidates on the
full descriptors, ``per_query`` kept per query image -> the ``seeds`` best pairs overall.
The brute-force path replaces the first three steps by an exact L2 k-NN over all references
(the oracle of the tests and the benchmark's baseline). Pure computation: no I/O.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from deformap.config import Config
from deformap.errors import RetrievalError
from deformap.maps import Map
from deformap.retrieval.codes import BinaryProjection, fit_binary_projection
from deformap.retrieval.distances import nearest_references, pair_l2
from deformap.retrieval.hashtable import HashTable
from deformap.retrieval.pca import fit_pca
from deformap.retrieval.result import RetrievalResult
from deformap.retrieval.select import nearest_per_query


def _as_descriptors(descriptors: ArrayLike, name: str, role: str) -> NDArray[np.float32]:
    arr = np.ascontiguousarray(descriptors, dtype=np.float32)
    if arr.ndim != 2:
        raise RetrievalError(f"{role} map '{name}': descriptors must be a (N, D) array, got shape {arr.shape}")
    if arr.shape[0] == 0:
        raise RetrievalError(f"{role} map '{name}' is empty (0 images): nothing to retrieve")
    if arr.shape[1] == 0:
        raise RetrievalError(f"{role} map '{name}': descriptor dimension is 0")
    if not np.isfinite(arr).all():
        row = int(np.flatnonzero(~np.isfinite(arr).all(axis=1))[0])
        raise RetrievalError(f"{role} map '{name}': non-finite descriptor at image {row}")
    return arr


def check_pair(query: NDArray[np.float32], reference: NDArray[np.float32], query_name: str,
               reference_name: str) -> None:
    """Raise :class:`RetrievalError` unless the two descriptor sets can be compared."""
    if query.shape[1] != reference.shape[1]:
        raise RetrievalError(
            f"descriptor dimensions differ: query map '{query_name}' has {query.shape[1]}-d descriptors, "
            f"reference map '{reference_name}' has {reference.shape[1]}-d"
        )


def _check_hash_config(reference: NDArray[np.float32], reference_name: str, config: Config) -> None:
    n, d = reference.shape
    if n < config.pca_dim:
        raise RetrievalError(
            f"reference map '{reference_name}' has {n} images, fewer than pca_dim={config.pca_dim} "
            f"(the PCA is fitted on the reference images; lower pca_dim or use brute force)"
        )
    if d < config.pca_dim:
        raise RetrievalError(
            f"reference map '{reference_name}' has {d}-d descriptors, fewer than pca_dim={config.pca_dim} "
            f"(lower pca_dim to at most {d})"
        )
    if config.code_bits > config.pca_dim:
        raise RetrievalError(
            f"code_bits={config.code_bits} exceeds pca_dim={config.pca_dim}: each bit is one PCA coordinate"
        )


def _assemble(query: NDArray[np.int64], reference: NDArray[np.int64], distance: NDArray[np.float64],
              queries: int, config: Config, buckets_probed: int, buckets_dropped: int) -> RetrievalResult:
    keep = nearest_per_query(query, reference, distance, config.per_query)
    pairs = np.column_stack([query[keep], reference[keep]]).astype(np.int64).reshape(-1, 2)
    distances = distance[keep].astype(np.float64)
    k = min(config.seeds, pairs.shape[0])
    return RetrievalResult(
        pairs=pairs,
        distances=distances,
        seeds=pairs[:k].copy(),
        seed_distances=distances[:k].copy(),
        queries=int(queries),
        queries_with_candidates=int(np.unique(pairs[:, 0]).size),
        buckets_probed=int(buckets_probed),
        candidates_compared=int(query.size),
        buckets_dropped=int(buckets_dropped),
    )


@dataclass(frozen=True, eq=False)
class ReferenceIndex:
    """The searchable index of one reference map: its PCA/code projection, hash table and full
    descriptors (kept for the L2 re-rank). Build once with :func:`build_index`, search many queries.

    Attributes:
        name: the reference map's name (for error messages).
        config: the parameters it was built with (the search uses the same).
        descriptors: (R, D) float32 reference descriptors.
        projection: PCA + median thresholds giving the codes.
        codes: (R,) int64 reference codes.
        table: the hash table over ``codes``.
    """

    name: str
    config: Config
    descriptors: NDArray[np.float32]
    projection: BinaryProjection
    codes: NDArray[np.int64]
    table: HashTable

    @property
    def size(self) -> int:
        return int(self.descriptors.shape[0])

    def index_nbytes(self) -> int:
        """Bytes of the search structure proper (codes + hash table), excluding the PCA model
        (shared by all images) and the full descriptors (held by the map anyway)."""
        return int(self.codes.nbytes + self.table.nbytes)

    def search(self, query_descriptors: ArrayLike, query_name: str = "query") -> RetrievalResult:
        """Hash-path retrieval of (Q, D) query descriptors against this reference."""
        query = _as_descriptors(query_descriptors, query_name, "query")
        check_pair(query, self.descriptors, query_name, self.name)
        cfg = self.config
        candidates = self.table.probe(self.projection.encode(query), cfg.hamming_radius, cfg.bucket_cap)
        distance = pair_l2(query, self.descriptors, candidates.query, candidates.reference)
        return _assemble(candidates.query, candidates.reference, distance, query.shape[0], cfg,
                         candidates.buckets_probed, candidates.buckets_dropped)


def build_index(reference_descriptors: ArrayLike, config: Config, name: str = "reference") -> ReferenceIndex:
    """Fit the PCA and codes on (R, D) reference descriptors and bucket them (SPEC section 2, 2-4).

    Raises :class:`RetrievalError` for an empty reference, fewer than ``pca_dim`` images or
    dimensions, or ``code_bits > pca_dim``.
    """
    ref = _as_descriptors(reference_descriptors, name, "reference")
    _check_hash_config(ref, name, config)
    pca = fit_pca(ref, config.pca_dim)
    projected = pca.transform(ref)
    projection = fit_binary_projection(pca, projected, config.code_bits)
    codes = projection.encode_projected(projected)
    codes.setflags(write=False)
    return ReferenceIndex(name=name, config=config, descriptors=ref, projection=projection, codes=codes,
                          table=HashTable.build(codes, config.code_bits))


def brute_force_search(query_descriptors: ArrayLike, reference_descriptors: ArrayLike, config: Config,
                       query_name: str = "query", reference_name: str = "reference") -> RetrievalResult:
    """Exact retrieval: each query's ``per_query`` nearest references by L2 over all of them.

    ``candidates_compared`` is Q x R, the probe counters are 0. Needs no PCA, so ``pca_dim`` places
    no lower bound on the reference size here.
    """
    query = _as_descriptors(query_descriptors, query_name, "query")
    ref = _as_descriptors(reference_descriptors, reference_name, "reference")
    check_pair(query, ref, query_name, reference_name)
    qi, ri = nearest_references(query, ref, config.per_query)
    distance = pair_l2(query, ref, qi, ri)
    result = _assemble(qi, ri, distance, query.shape[0], config, 0, 0)
    return dataclasses.replace(result, candidates_compared=query.shape[0] * ref.shape[0])


def retrieve_descriptors(query_descriptors: ArrayLike, reference_descriptors: ArrayLike, config: Config,
                         brute_force: bool = False, query_name: str = "query",
                         reference_name: str = "reference") -> RetrievalResult:
    """:func:`retrieve` on raw (Q, D) and (R, D) descriptor arrays."""
    if brute_force:
        return brute_force_search(query_descriptors, reference_descriptors, config, query_name, reference_name)
    return build_index(reference_descriptors, config, reference_name).search(query_descriptors, query_name)


def retrieve(query: Map, reference: Map, config: Config, brute_force: bool | None = None) -> RetrievalResult:
    """Image correspondences C and seeds between two maps (SPEC section 2).

    Args:
        query: the query map (its descriptors are searched for).
        reference: the reference map (the PCA and codes are fitted on its descriptors).
        config: ``pca_dim``, ``code_bits``, ``hamming_radius``, ``bucket_cap``, ``per_query``, ``seeds``.
        brute_force: exact L2 k-NN over all references instead of the hash table; None (the
            default) takes ``config.brute_force_retrieval``.

    Raises:
        RetrievalError: descriptor dimensions differ, a map is empty, or (hash path) the reference
            has fewer images or descriptor dimensions than ``pca_dim``.

    Example:
        >>> from deformap.config import Config
        >>> from deformap.testing.retrieval_data import planted_maps
        >>> query, reference, planted = planted_maps(n_query=20, n_reference=300, dim=256, seed=0)
        >>> result = retrieve(query, reference, Config())
        >>> result.pairs.shape[1], len(result.seeds)
        (2, 10)
    """
    if brute_force is None:
        brute_force = config.brute_force_retrieval
    return retrieve_descriptors(query.descriptors, reference.descriptors, config, brute_force,
                                query.name, reference.name)
