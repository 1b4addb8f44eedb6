"""Degenerate input named before (or instead of) a silent empty or meaningless result.

Two cases the pipeline would otherwise pass over without a word:

- descriptors that cannot tell places apart (every image of a map has the same descriptor, zero
  variance): retrieval's distances are all equal, so its seeds are arbitrary and a method's score
  means nothing; :func:`check_informative_descriptors` makes that bad input;
- a hash-table retrieval whose every non-empty bucket was over ``bucket_cap`` and dropped (a cap of
  0, or descriptors so alike that one bucket holds everything): no correspondence, so no
  hypothesis; :func:`retrieval_warnings` gives the reason in one line for the terminal.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from deformap.config import Config
from deformap.errors import RetrievalError
from deformap.maps import Map


def check_informative_descriptors(m: Map, label: str) -> None:
    """Raise :class:`RetrievalError` when all of ``m``'s descriptors are identical (zero variance
    over the images); ``label`` names the map in the message (its file, or "query"/"reference")."""
    d = m.descriptors
    if d.shape[0] < 2:
        return
    if not np.any(d != d[0]):
        raise RetrievalError(
            f"{label}: field 'descriptors': all {d.shape[0]} descriptors are identical (zero variance): "
            "the images cannot tell places apart, so no correspondence can be retrieved")


def retrieval_warnings(retrieval: Any, config: Config) -> list[str]:
    """One-line reasons for an empty or crippled retrieval result (``[]`` when nothing is wrong)."""
    return count_warnings(int(len(retrieval.pairs)), int(getattr(retrieval, "buckets_probed", 0) or 0),
                          int(getattr(retrieval, "buckets_dropped", 0) or 0), config.retrieval.bucket_cap)


def count_warnings(pairs: int, probed: int, dropped: int, bucket_cap: int) -> list[str]:
    """:func:`retrieval_warnings` from a retrieval's counters (correspondences, bucket lookups,
    lookups dropped by the cap), as a retrieval JSON records them."""
    out = []
    if pairs == 0 and dropped > 0:
        out.append(
            f"no correspondences: all {dropped} bucket lookups that found reference images hit buckets holding "
            f"more than bucket_cap={bucket_cap} images and were dropped ({probed} lookups in all); "
            "raise bucket_cap in the config or use exact retrieval (--brute-force)")
    elif pairs == 0:
        out.append("no correspondences: no query image found a candidate in the reference map "
                   f"({probed} bucket lookups, none with reference images)" if probed else
                   "no correspondences between the two maps")
    elif probed and dropped * 2 > probed:
        out.append(f"{dropped} of {probed} bucket lookups hit buckets over bucket_cap={bucket_cap} and were "
                   "dropped: retrieval saw less than half of what it probed")
    return out
