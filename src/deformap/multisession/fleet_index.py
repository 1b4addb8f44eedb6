"""The fleet's place index: which pairs of sessions are worth a pair job.

Matching every ordered pair of N sessions costs N (N - 1) pair jobs; most pairs of a fleet never
drove the same street. The index looks at all sessions at once, cheaply, and keeps for each
session the few others it most likely shares streets with, so the jobs grow about as N log N.

1. **Places.** Each session contributes one image every ``stride_m`` metres of its own travel
   (dead reckoning; no ground truth) as a query place, and one every ``reference_stride_m`` as a
   reference place. Descriptors are scaled to unit length (cosine distance: single-image recall
   across seasons is higher than under raw L2) and projected onto one ``pca_dim``-dimensional
   PCA subspace fitted on the reference places of all sessions
   (:func:`deformap.retrieval.pca.fit_subspace`, deterministic from ``seed``).
2. **Nearest places.** For every query place and every session ``b``, its ``neighbours`` nearest
   reference places of ``b`` in the subspace: from faiss (``IndexFlatL2``, one index per
   session) when it is installed, from blocks of numpy products otherwise (the same exact
   search; faiss is the optional ``ann`` extra, as for the ``ann`` retrieval front-end).
3. **Offset votes.** Single images are weak evidence (a third of the places of a shared street
   find a true match, and look-alike places abound), a street driven by both is not: along it
   the travel offset ``travel_b(match) - travel_a(place)`` stays the same. Each place of ``a``
   votes once for each offset bin (``OFFSET_BIN_M``) its matches in ``b`` fall into, in the bin
   of its own travel (``TRAVEL_BIN_M``); ``score[a, b]`` is the largest count of votes in a window
   of ``window_m`` of ``a``'s travel and three offset bins. Chance matches spread their votes over
   all offsets.
4. **Selection.** An unordered pair {a, b} scores ``score[a, b] + score[b, a]``. Each session keeps
   its ``partners`` best-scoring partners (``partners = ceil(log2 N) + extra_partners``, so the
   pairs grow as N log N) among those scoring at least ``min_score``; a pair kept by either
   session is selected, and runs as two pair jobs (both directions) plus each session with itself.

Nothing here reads ground truth.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from deformap.geometry import se2
from deformap.errors import InputError

BLOCK_ROWS = 2048
"""Query places per block of the numpy search (bounds its memory to BLOCK_ROWS x reference places)."""
TRAVEL_BIN_M = 20.0
"""Bins of the query session's travel (metres) the offset votes are counted in."""
OFFSET_BIN_M = 10.0
"""Bins of the travel offset (metres) between a place and its match (about D)."""


@dataclass(frozen=True)
class FleetIndexParams:
    """Parameters of the fleet index (module docstring); chosen on the seeds 1-3 worlds
    (docs/merge.md, "Which pairs").

    Attributes:
        stride_m: metres of travel between two query places of a session.
        reference_stride_m: metres of travel between two reference places.
        pca_dim: dimension of the shared PCA subspace.
        neighbours: nearest reference places of each session per query place.
        window_m: metres of the query's travel the votes of one street are summed over.
        extra_partners: partners kept per session beyond ``ceil(log2 N)``. 5: on the seed-3
            32-session world, where some sessions share streets with 12-15 others, 3 left out
            13 of the 106 pairs sharing >= 200 m both ways and 5 leaves out 5 (234 -> 250 of
            1,024 pair jobs); on the seeds 1 and 2 worlds the cap does not bind (min_score does).
        min_score: a pair scoring less is never selected (votes, both directions summed).
        seed: the PCA's random test matrix.
    """

    stride_m: float = 5.0
    reference_stride_m: float = 2.0
    pca_dim: int = 128
    neighbours: int = 3
    window_m: float = 200.0
    extra_partners: int = 5
    min_score: int = 50
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("stride_m", "reference_stride_m", "window_m"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and value > 0):
                raise InputError(f"fleet index: {name} must be a positive number, got {value!r}")
        for name in ("pca_dim", "neighbours"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 1):
                raise InputError(f"fleet index: {name} must be an integer >= 1, got {getattr(self, name)!r}")
        for name in ("extra_partners", "min_score"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 0):
                raise InputError(f"fleet index: {name} must be an integer >= 0, got {getattr(self, name)!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def partners(self, sessions: int) -> int:
        """Partners each session keeps: ``ceil(log2 N) + extra_partners``."""
        return int(math.ceil(math.log2(max(sessions, 2)))) + self.extra_partners


@dataclass(frozen=True)
class FleetSelection:
    """The index's choice.

    Attributes:
        names: the sessions, in the merge's order.
        votes: (N, N) int64 ``score[a, b]`` of the module docstring (diagonal 0).
        selected: the selected unordered pairs as (a, b) name pairs, a before b in ``names``.
        backend: ``"faiss"`` or ``"numpy"``.
        places: query places per session.
        params: the parameters used.
        seconds: wall time of the whole index.
    """

    names: list[str]
    votes: NDArray[np.int64]
    selected: list[tuple[str, str]]
    backend: str
    places: list[int]
    params: FleetIndexParams
    seconds: float

    def score(self, a: str, b: str) -> int:
        """``score[a, b] + score[b, a]``."""
        i, j = self.names.index(a), self.names.index(b)
        return int(self.votes[i, j] + self.votes[j, i])

    def to_dict(self) -> dict[str, Any]:
        """``merge.json``'s ``pairs_selected``."""
        return {"pairs": [[a, b] for a, b in self.selected],
                "scores": [self.score(a, b) for a, b in self.selected],
                "backend": self.backend, "places": dict(zip(self.names, self.places)),
                "params": self.params.to_dict(), "seconds": round(self.seconds, 3)}


def place_indices(poses: NDArray[np.float64], stride_m: float) -> NDArray[np.int64]:
    """Indices of the poses nearest to every ``stride_m`` of travel (the first pose included).

    >>> import numpy as np
    >>> line = np.column_stack([np.arange(12.0), np.zeros(12), np.zeros(12)])
    >>> place_indices(line, 5.0).tolist()
    [0, 5, 10]
    """
    travel = se2.travel_distance(poses)
    marks = np.arange(0.0, float(travel[-1]) + 1e-9, stride_m)
    return np.unique(np.clip(np.searchsorted(travel, marks), 0, len(poses) - 1)).astype(np.int64)


def _faiss() -> Any | None:
    try:
        import faiss
    except ImportError:
        return None
    return faiss


def nearest_places(queries: NDArray[np.float32], references: NDArray[np.float32], k: int,
                   backend: str | None = None) -> tuple[NDArray[np.int64], str]:
    """(Q, k) indices of each query's ``k`` nearest references by L2 (order within a row not
    guaranteed) and the backend used: ``"faiss"`` when importable (or asked for), else ``"numpy"``.

    Raises:
        InputError: ``backend="faiss"`` without faiss installed, or an unknown backend.
    """
    if backend not in (None, "faiss", "numpy"):
        raise InputError(f"fleet index: backend must be 'faiss' or 'numpy', got {backend!r}")
    faiss = _faiss() if backend in (None, "faiss") else None
    if backend == "faiss" and faiss is None:
        raise InputError("fleet index: backend 'faiss' needs faiss, which is not installed "
                         "(install the 'ann' extra: pip install 'deformap[ann]', or use the numpy backend)")
    q = np.ascontiguousarray(queries, dtype=np.float32)
    r = np.ascontiguousarray(references, dtype=np.float32)
    k = min(k, r.shape[0])
    if faiss is not None:
        index = faiss.IndexFlatL2(r.shape[1])
        index.add(r)
        _, idx = index.search(q, k)
        return idx.astype(np.int64), "faiss"
    sq = np.einsum("ij,ij->i", r, r)
    out = np.empty((q.shape[0], k), dtype=np.int64)
    for start in range(0, q.shape[0], BLOCK_ROWS):
        d = sq[None, :] - 2.0 * (q[start:start + BLOCK_ROWS] @ r.T)  # the query's own norm ranks nothing
        out[start:start + BLOCK_ROWS] = (np.argpartition(d, k - 1, axis=1)[:, :k] if k < r.shape[0]
                                         else np.argsort(d, axis=1))
    return out, "numpy"


def offset_score(query_travel: NDArray[np.float64], match_travel: NDArray[np.float64], window_m: float) -> int:
    """The offset votes of one ordered pair (module docstring, step 3).

    Args:
        query_travel: (P,) travel (m) of the query places.
        match_travel: (P, k) travel (m) of each place's matches in the reference session.

    >>> import numpy as np
    >>> t = np.arange(0.0, 400.0, 5.0)               # 80 places along a shared street
    >>> offset_score(t, np.column_stack([t + 300.0, t * 0 + 7.0]), 200.0)   # 40 places in 200 m
    40
    """
    if query_travel.size == 0:
        return 0
    ti = np.floor(query_travel / TRAVEL_BIN_M).astype(np.int64)
    offset = match_travel - query_travel[:, None]
    oi = np.floor((offset - offset.min()) / OFFSET_BIN_M).astype(np.int64)
    oi = np.sort(oi, axis=1)
    first = np.ones_like(oi, dtype=bool)
    first[:, 1:] = oi[:, 1:] != oi[:, :-1]  # a place votes once per offset bin
    rows = np.broadcast_to(ti[:, None], oi.shape)[first]
    cols = oi[first]
    grid = np.zeros((int(ti.max()) + 1, int(oi.max()) + 1), dtype=np.int64)
    np.add.at(grid, (rows, cols), 1)
    w = max(1, int(round(window_m / TRAVEL_BIN_M)))
    box = np.pad(grid, ((1, 0), (1, 0))).cumsum(axis=0).cumsum(axis=1)  # summed-area table
    r0 = np.arange(grid.shape[0]); r1 = np.minimum(r0 + w, grid.shape[0])
    c0 = np.arange(grid.shape[1]); c1 = np.minimum(c0 + 3, grid.shape[1])
    sums = box[r1][:, c1] - box[r0][:, c1] - box[r1][:, c0] + box[r0][:, c0]
    return int(sums.max())


def choose_pairs(votes: NDArray[np.int64], params: FleetIndexParams) -> list[tuple[int, int]]:
    """The selected unordered pairs (i < j, sorted) from the (N, N) ordered scores (module
    docstring, step 4)."""
    n = votes.shape[0]
    score = votes + votes.T
    keep = params.partners(n)
    selected: set[tuple[int, int]] = set()
    for a in range(n):
        ranked = [b for b in np.argsort(-score[a], kind="stable").tolist() if b != a and score[a, b] >= params.min_score]
        for b in ranked[:keep]:
            selected.add((min(a, b), max(a, b)))
    return sorted(selected)


def _unit(descriptors: NDArray[Any]) -> NDArray[np.float32]:
    x = np.asarray(descriptors, dtype=np.float32)
    return x / np.maximum(np.linalg.norm(x, axis=1, keepdims=True), 1e-12)


def select_pairs(maps: Sequence[Any], params: FleetIndexParams | None = None, backend: str | None = None
                 ) -> FleetSelection:
    """Run the fleet index (module docstring) over ``maps`` (objects with ``name``, ``poses`` in
    their own frame, ``descriptors``); deterministic for the same maps and parameters."""
    import time

    from deformap.retrieval.pca import fit_subspace

    started = time.perf_counter()
    params = params or FleetIndexParams()
    names = [m.name for m in maps]
    n = len(maps)
    travel = [se2.travel_distance(m.poses) for m in maps]
    query_picks = [place_indices(m.poses, params.stride_m) for m in maps]
    ref_picks = [place_indices(m.poses, params.reference_stride_m) for m in maps]
    refs = [_unit(np.asarray(m.descriptors)[p]) for m, p in zip(maps, ref_picks)]
    pooled = np.concatenate(refs)
    pca = fit_subspace(pooled, min(params.pca_dim, pooled.shape[0], pooled.shape[1]), seed=params.seed)
    ref_feat = [pca.transform(r) for r in refs]
    del refs, pooled
    query_feat = np.concatenate([pca.transform(_unit(np.asarray(m.descriptors)[p])) for m, p in zip(maps, query_picks)])
    bounds = np.concatenate([[0], np.cumsum([len(p) for p in query_picks])])
    votes = np.zeros((n, n), dtype=np.int64)
    used = "numpy"
    for b in range(n):
        idx, used = nearest_places(query_feat, ref_feat[b], params.neighbours, backend)
        match_travel = travel[b][ref_picks[b]][idx]
        for a in range(n):
            if a != b:
                rows = slice(bounds[a], bounds[a + 1])
                votes[a, b] = offset_score(travel[a][query_picks[a]], match_travel[rows], params.window_m)
    selected = choose_pairs(votes, params)
    pairs = [(names[a], names[b]) for a, b in selected]
    return FleetSelection(names=names, votes=votes, selected=pairs, backend=used,
                          places=[len(p) for p in query_picks], params=params, seconds=time.perf_counter() - started)
