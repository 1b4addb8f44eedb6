"""Retrieval front-end (SPEC section 2): PCA, compact binary codes, a multi-probe hash table with a
bucket cap, L2 re-rank to the image correspondences C, and the seeds.

Sits on the map type and the config; used by hypotheses, re-ranking, benchmark and CLI.
"""

from deformap.retrieval.index import (
    ReferenceIndex,
    brute_force_search,
    build_index,
    retrieve,
    retrieve_descriptors,
)
from deformap.retrieval.quality import ground_truth_precision
from deformap.retrieval.result import RetrievalResult

__all__ = [
    "ReferenceIndex",
    "RetrievalResult",
    "brute_force_search",
    "build_index",
    "ground_truth_precision",
    "retrieve",
    "retrieve_descriptors",
]
