"""The registry of retrieval front-ends: one name per front-end, one module per front-end.

A front-end turns a reference map's descriptors into a searchable index (fitted once per reference
map) whose ``search`` returns the image correspondences C and the seeds of a query map. The
config's ``retrieval`` field names the front-end; :data:`deformap.config.RETRIEVAL_FRONT_ENDS`
lists the valid names (the config layer cannot import this package), and every name there has a
module in this package registered here (a test checks that the two agree).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from deformap.config import Config
from deformap.errors import ConfigError
from deformap.retrieval.result import RetrievalResult


class FittedIndex(Protocol):
    """What every front-end's index offers (built once per reference map, searched many times)."""

    name: str
    """The reference map's name (for error messages)."""
    front_end: str
    """The registered name of the front-end that built it."""
    seconds_fit: float
    """Wall seconds spent building it (PCA, codes, tables, graph), recorded in every result."""

    @property
    def size(self) -> int:
        """Number of reference images."""

    def index_nbytes(self) -> int:
        """Bytes of the search structure itself, excluding the full descriptors kept for the re-rank."""

    def search(self, query_descriptors: ArrayLike, query_name: str = "query") -> RetrievalResult:
        """Correspondences and seeds of (Q, D) query descriptors against the reference."""


Builder = Callable[[NDArray[np.float32], Config, str], FittedIndex]


@dataclass(frozen=True)
class FrontEndSpec:
    """A registered front-end: its name, a one-line description, and its index builder
    ``build(reference_descriptors (R, D) float32, config, reference_name) -> FittedIndex``."""

    name: str
    description: str
    build: Builder


_REGISTRY: dict[str, FrontEndSpec] = {}


def register_front_end(name: str, description: str) -> Callable[[Builder], Builder]:
    """Decorator registering an index builder under ``name``."""

    def decorate(build: Builder) -> Builder:
        if name in _REGISTRY:
            raise ValueError(f"retrieval front-end {name!r} registered twice")
        _REGISTRY[name] = FrontEndSpec(name=name, description=description, build=build)
        return build

    return decorate


def get_front_end(name: str) -> FrontEndSpec:
    """The front-end registered under ``name`` (ConfigError listing the registered names if none)."""
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ConfigError(
            f"config field 'retrieval.front_end': unknown front-end {name!r}; choose one of {', '.join(_REGISTRY)}"
        ) from None


def front_end_names() -> tuple[str, ...]:
    """Names of the registered front-ends, in registration order."""
    return tuple(_REGISTRY)
