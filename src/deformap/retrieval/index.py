"""Retrieval of image correspondences between a query and a reference map (docs/design.md, "Retrieval").

The front-end is the config's ``retrieval`` (:mod:`.registry`; one module per front-end):
``paper`` (the paper's hash table, the default), ``exact`` (brute force, the oracle) and the
approximate and sequence-aware ones of docs/retrieval.md. :func:`build_index` fits a front-end's
index once per reference map; its ``search`` answers any number of query maps. Pure computation:
no I/O.
"""

from __future__ import annotations

from numpy.typing import ArrayLike

from deformap.config import Config
from deformap.maps import Map
from deformap.retrieval.paper import ReferenceIndex
from deformap.retrieval.registry import FittedIndex, get_front_end
from deformap.retrieval.result import RetrievalResult

__all__ = ["ReferenceIndex", "brute_force_search", "build_index", "retrieve", "retrieve_descriptors"]


def _front_end(config: Config, brute_force: bool | None) -> str:
    return "exact" if brute_force else config.retrieval.front_end


def build_index(reference_descriptors: ArrayLike, config: Config, name: str = "reference",
                front_end: str | None = None) -> FittedIndex:
    """Fit the index of ``front_end`` (default ``config.retrieval.front_end``) on (R, D) reference descriptors.

    Build it once per reference map and call ``.search(query_descriptors, query_name)`` for each
    query map. Raises :class:`RetrievalError` for inputs the front-end cannot index (e.g. fewer
    reference images than ``pca_dim`` for the PCA-based ones) and ConfigError for an unknown name.
    """
    spec = get_front_end(config.retrieval.front_end if front_end is None else front_end)
    return spec.build(reference_descriptors, config, name)


def brute_force_search(query_descriptors: ArrayLike, reference_descriptors: ArrayLike, config: Config,
                       query_name: str = "query", reference_name: str = "reference") -> RetrievalResult:
    """Exact retrieval (front-end ``exact``): each query's ``per_query`` nearest references by L2.

    ``candidates_compared`` is Q x R, the probe counters are 0. Needs no PCA, so ``pca_dim`` places
    no lower bound on the reference size here.
    """
    return build_index(reference_descriptors, config, reference_name, "exact").search(query_descriptors, query_name)


def retrieve_descriptors(query_descriptors: ArrayLike, reference_descriptors: ArrayLike, config: Config,
                         brute_force: bool = False, query_name: str = "query",
                         reference_name: str = "reference") -> RetrievalResult:
    """:func:`retrieve` on raw (Q, D) and (R, D) descriptor arrays (rows in travel order)."""
    index = build_index(reference_descriptors, config, reference_name, _front_end(config, brute_force))
    return index.search(query_descriptors, query_name)


def retrieve(query: Map, reference: Map, config: Config, brute_force: bool | None = None) -> RetrievalResult:
    """Image correspondences C and seeds between two maps (docs/design.md, "Retrieval").

    Args:
        query: the query map (its descriptors are searched for).
        reference: the reference map (the index is fitted on its descriptors).
        config: ``retrieval`` names the front-end; ``pca_dim``, ``code_bits``, ``hamming_radius``,
            ``bucket_cap``, ``per_query``, ``seeds`` and the front-end's own fields.
        brute_force: True forces the ``exact`` front-end; None or False (the default) takes
            ``config.retrieval.front_end``.

    Raises:
        RetrievalError: descriptor dimensions differ, a map is empty, or the front-end cannot
            index the reference (e.g. fewer images or descriptor dimensions than ``pca_dim``).

    Example:
        >>> from deformap.config import Config
        >>> from deformap.testing.retrieval_data import planted_maps
        >>> query, reference, planted = planted_maps(n_query=20, n_reference=300, dim=256, seed=0)
        >>> result = retrieve(query, reference, Config())
        >>> result.pairs.shape[1], len(result.seeds)
        (2, 10)
    """
    return retrieve_descriptors(query.descriptors, reference.descriptors, config, bool(brute_force),
                                query.name, reference.name)
