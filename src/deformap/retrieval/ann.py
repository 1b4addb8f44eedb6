"""Front-end ``ann``: approximate nearest neighbours from faiss over the PCA features, L2 re-rank.

Fit (once per reference map): a ``pca_dim``-dimensional PCA subspace of the reference descriptors
(randomized range finder, :func:`deformap.retrieval.pca.fit_subspace`, ``pca_power_iterations``
power iterations), the reference images projected into it, and a faiss index over them:
``ann_index`` = ``flat`` (exhaustive L2 in the subspace, ``IndexFlatL2``), ``hnsw`` (a
hierarchical navigable small-world graph, ``IndexHNSWFlat`` with ``ann_hnsw_m`` links per node,
``ann_hnsw_ef_construction``, searched with ``ann_hnsw_ef_search``) or ``ivf`` (an inverted file
of ``ann_ivf_lists`` k-means cells, ``IndexIVFFlat``, ``ann_ivf_probe`` cells visited per query).

Search: each query image's ``ann_candidates`` nearest references in the subspace are re-ranked by
the L2 distance of the full descriptors (faiss's indexed distance kernel, float32 accumulation:
:func:`rerank_l2`), and the usual selection keeps ``per_query`` per query and the ``seeds`` best. faiss is an optional
dependency (the ``ann`` extra); without it this front-end raises an InputError naming the extra.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from deformap.config import Config
from deformap.errors import InputError
from deformap.retrieval.common import as_descriptors, assemble, assemble_rows, check_pair, check_pca_inputs
from deformap.retrieval.pca import Pca, fit_subspace
from deformap.retrieval.registry import register_front_end
from deformap.retrieval.result import RetrievalResult


def import_faiss() -> Any:
    """The faiss module, or an InputError saying how to install it."""
    try:
        import faiss
    except ImportError:
        raise InputError(
            "config field 'retrieval': front-end 'ann' needs faiss, which is not installed "
            "(install the 'ann' extra: pip install 'deformap[ann]', or choose another front-end)"
        ) from None
    return faiss


def augmented(pca: Pca, descriptors: NDArray[np.float32], residual: bool) -> NDArray[np.float32]:
    """(N, k + 1) float32 features for the faiss index: the PCA coordinates, then for reference
    images (``residual``) the norm of the part of the descriptor outside the PCA subspace, for
    queries 0.

    Then the squared L2 between a query's and a reference's features is
    |z_q - z_r|^2 + |e_r|^2, and adding the query's own |e_q|^2 (the same for all its candidates)
    gives the squared full-descriptor distance with the cross term of the residuals dropped (their
    expected value when the residuals are uncorrelated). Without it, reference images that
    are far from the subspace rank as near as their projection (measured: recall of the exact
    top-10 on whole synthetic sessions at 20 candidates rose from 0.87 without to the value in
    docs/retrieval.md with it)."""
    x = np.asarray(descriptors, dtype=np.float32)
    out = np.empty((x.shape[0], pca.dim + 1), dtype=np.float32)
    # x W - mean W: the same projection as (x - mean) W without a centred copy of x
    np.matmul(x, pca.components, out=out[:, :-1])
    out[:, :-1] -= pca.mean @ pca.components
    if residual:
        centred_sq = np.einsum("ij,ij->i", x, x, dtype=np.float64) - 2.0 * (x @ pca.mean.astype(np.float64)) \
            + float(np.dot(pca.mean.astype(np.float64), pca.mean))
        z = out[:, :-1]
        out[:, -1] = np.sqrt(np.maximum(centred_sq - np.einsum("ij,ij->i", z, z, dtype=np.float64), 0.0))
    else:
        out[:, -1] = 0.0
    return out


def rerank_l2(faiss: Any, query: NDArray[np.float32], reference: NDArray[np.float32],
              found: NDArray[np.int64]) -> NDArray[np.float64]:
    """(Q, k) full-descriptor L2 distances between each query image and its ``found`` references
    (faiss's ``fvec_L2sqr_by_idx``: SIMD, float32 accumulation, no gathered copies; 5x faster
    than :func:`deformap.retrieval.distances.pair_l2`, which accumulates in float64, and within
    1e-6 of it relatively). ``found`` must hold valid row indices."""
    n_q, k = found.shape
    squared = np.empty((n_q, k), dtype=np.float32)
    ids = np.ascontiguousarray(found, dtype=np.int64)
    faiss.fvec_L2sqr_by_idx(faiss.swig_ptr(squared), faiss.swig_ptr(query), faiss.swig_ptr(reference),
                            faiss.swig_ptr(ids), query.shape[1], n_q, k)
    return np.sqrt(np.maximum(squared, 0.0).astype(np.float64))


def _faiss_index(faiss: Any, features: NDArray[np.float32], config: Config) -> Any:
    dim = features.shape[1]
    if config.retrieval.ann.index == "flat":
        index = faiss.IndexFlatL2(dim)
    elif config.retrieval.ann.index == "hnsw":
        index = faiss.IndexHNSWFlat(dim, config.retrieval.ann.hnsw_m)
        index.hnsw.efConstruction = config.retrieval.ann.hnsw_ef_construction
        index.hnsw.efSearch = config.retrieval.ann.hnsw_ef_search
    else:  # "ivf" (the config validates the name)
        lists = max(1, min(config.retrieval.ann.ivf_lists, features.shape[0] // 39))  # faiss wants >= 39 points per cell
        index = faiss.IndexIVFFlat(faiss.IndexFlatL2(dim), dim, lists)
        index.cp.seed = 0  # deterministic k-means
        index.train(features)
        index.nprobe = min(config.retrieval.ann.ivf_probe, lists)
    index.add(features)
    return index


@dataclass(frozen=True, eq=False)
class AnnIndex:
    """The ``ann`` index of one reference map.

    Attributes:
        name: the reference map's name.
        config: its parameters (``ann_*``, ``pca_dim``, ``per_query``, ``seeds``).
        descriptors: (R, D) float32 reference descriptors (for the full-L2 re-rank).
        pca: the fitted PCA subspace.
        faiss_index: the faiss index over the (R, pca_dim) projected reference images.
        seconds_fit: wall seconds of the build (PCA, projection, index).
    """

    name: str
    config: Config
    descriptors: NDArray[np.float32]
    pca: Pca
    faiss_index: Any
    seconds_fit: float = 0.0
    front_end: str = "ann"

    @property
    def size(self) -> int:
        return int(self.descriptors.shape[0])

    def index_nbytes(self) -> int:
        """Bytes of the faiss index (its stored vectors and graph or lists), as faiss serialises it."""
        faiss = import_faiss()
        return int(faiss.serialize_index(self.faiss_index).nbytes)

    def model_nbytes(self) -> int:
        """Bytes of the PCA model shared by all images."""
        return self.pca.nbytes

    def search(self, query_descriptors: ArrayLike, query_name: str = "query") -> RetrievalResult:
        """Candidates from the faiss index, re-ranked by full-descriptor L2."""
        start = time.perf_counter()
        query = as_descriptors(query_descriptors, query_name, "query")
        check_pair(query, self.descriptors, query_name, self.name)
        k = min(self.config.retrieval.ann.candidates, self.size)
        _, found = self.faiss_index.search(augmented(self.pca, query, residual=False), k)
        if found.min() >= 0:  # k candidates for every query (always so with "flat"): one sort per row
            result = assemble_rows(found, rerank_l2(import_faiss(), query, self.descriptors, found), self.config)
        else:
            valid = found >= 0  # faiss pads with -1 where it found fewer than k
            distance = rerank_l2(import_faiss(), query, self.descriptors, np.where(valid, found, 0))
            qi = np.broadcast_to(np.arange(query.shape[0], dtype=np.int64)[:, None], found.shape)[valid]
            ri, distance = found[valid].astype(np.int64), distance[valid]
            result = assemble(qi, ri, distance, query.shape[0], self.config)
        return dataclasses.replace(result, front_end=self.front_end, seconds_fit=self.seconds_fit,
                                   seconds_search=time.perf_counter() - start)


@register_front_end("ann", "faiss nearest neighbours (flat, HNSW or IVF) over the PCA features, "
                    "ann_candidates per query re-ranked by full L2")
def build_ann_index(reference_descriptors: ArrayLike, config: Config, name: str = "reference") -> AnnIndex:
    """Fit the PCA subspace and the faiss index on (R, D) reference descriptors."""
    faiss = import_faiss()
    start = time.perf_counter()
    ref = as_descriptors(reference_descriptors, name, "reference")
    check_pca_inputs(ref, name, config)
    pca = fit_subspace(ref, config.retrieval.pca_dim, power_iterations=config.retrieval.pca_power_iterations)
    index = _faiss_index(faiss, augmented(pca, ref, residual=True), config)
    return AnnIndex(name=name, config=config, descriptors=ref, pca=pca, faiss_index=index,
                    seconds_fit=time.perf_counter() - start)
