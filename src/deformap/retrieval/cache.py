"""Fitted indexes reused across tasks: one build per reference map.

A benchmark judges many tasks whose reference maps repeat (the two scenarios of a session pair
share the reference map's descriptors; only their odometry differs), and a front-end's index
depends only on the reference descriptors and the config. :class:`IndexCache` keys each fitted
index by its front-end, the whole config and a digest of the reference descriptors' bytes, and
hands the same fitted index (renamed after the map asking for it) to every later task with an
equal key. The digest (BLAKE2b of the descriptor bytes, about 1 GB/s) costs a few milliseconds
for a 400-image task, far less than any fit.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import threading
from collections import OrderedDict

import numpy as np
from numpy.typing import ArrayLike

from deformap.config import Config
from deformap.retrieval.registry import FittedIndex, get_front_end


def descriptor_digest(descriptors: ArrayLike) -> str:
    """Hex digest of (N, D) descriptors as float32 (shape included): equal iff the values are."""
    arr = np.ascontiguousarray(descriptors, dtype=np.float32)
    digest = hashlib.blake2b(repr(arr.shape).encode(), digest_size=20)
    digest.update(memoryview(arr).cast("B"))
    return digest.hexdigest()


class IndexCache:
    """The last ``capacity`` fitted indexes, keyed by (front-end, config, descriptor digest).

    ``builds`` counts the indexes fitted, ``hits`` the ones handed out again. One cache per process
    (each worker of a process pool has its own); threads may share it (the table is locked; two
    threads asking at once for a missing index may both fit it).
    """

    def __init__(self, capacity: int = 4) -> None:
        if capacity < 1:
            raise ValueError(f"capacity must be at least 1, got {capacity}")
        self.capacity = capacity
        self.builds = 0
        self.hits = 0
        self._entries: OrderedDict[tuple[str, str, str], FittedIndex] = OrderedDict()
        self._lock = threading.Lock()

    def __len__(self) -> int:
        return len(self._entries)

    def clear(self) -> None:
        with self._lock:
            self._entries.clear()

    def index(self, reference_descriptors: ArrayLike, config: Config, name: str = "reference",
              front_end: str | None = None) -> FittedIndex:
        """The index of ``front_end`` (default ``config.retrieval.front_end``) on these reference descriptors:
        fitted now, or the one fitted earlier for equal descriptors and config (its
        ``seconds_fit`` is that build's; ``name`` is this map's)."""
        fe = config.retrieval.front_end if front_end is None else front_end
        spec = get_front_end(fe)  # ConfigError for an unknown name, before any hashing
        key = (fe, json.dumps(config.to_dict(), sort_keys=True, default=str), descriptor_digest(reference_descriptors))
        with self._lock:
            found = self._entries.get(key)
            if found is not None:
                self.hits += 1
                self._entries.move_to_end(key)
        if found is None:
            found = spec.build(reference_descriptors, config, name)
            with self._lock:
                self.builds += 1
                self._entries[key] = found
                while len(self._entries) > self.capacity:
                    self._entries.popitem(last=False)
            return found
        return found if found.name == name else dataclasses.replace(found, name=name)  # type: ignore[type-var]
