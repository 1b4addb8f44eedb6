"""Retrieval front-ends (docs/design.md, "Retrieval"): from two maps' image descriptors to the image
correspondences C and the seeds.

The config's ``retrieval`` names the front-end (docs/retrieval.md): ``paper`` (PCA, compact binary
codes, a multi-probe hash table with a bucket cap, L2 re-rank; the paper's), ``exact`` (brute-force
L2), and the approximate and sequence-aware ones registered below, one module each.

Sits on the map type and the config; used by hypotheses, re-ranking, benchmark and CLI.
"""

# The built-in front-ends, in the order they are listed; importing a module registers its
# front-end (.registry), and a further module of this package is imported at the end.
from deformap.retrieval import ann as _ann  # noqa: F401
from deformap.retrieval import exact as _exact  # noqa: F401
from deformap.retrieval import multihash as _multihash  # noqa: F401
from deformap.retrieval import paper as _paper  # noqa: F401
from deformap.retrieval import sequence as _sequence  # noqa: F401
from deformap.retrieval.index import (
    ReferenceIndex,
    brute_force_search,
    build_index,
    retrieve,
    retrieve_descriptors,
)
from deformap.retrieval.quality import ground_truth_precision
from deformap.retrieval.registry import front_end_names, get_front_end
from deformap.retrieval.result import RetrievalResult
from deformap.plugins import import_package_modules

import_package_modules(__name__, __path__)  # a contributor's front-end module registers itself

__all__ = [
    "ReferenceIndex",
    "RetrievalResult",
    "brute_force_search",
    "build_index",
    "front_end_names",
    "get_front_end",
    "ground_truth_precision",
    "retrieve",
    "retrieve_descriptors",
]
