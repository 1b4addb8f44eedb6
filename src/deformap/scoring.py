"""Consistency and pose correspondences (docs/design.md, "Hypotheses and their score"): the one scoring used by every method
and by the evaluation.

A pair ``(q, r)`` is consistent with a set of poses iff the two poses are closer than the match
radius ``D`` (metres, planar distance). Poses are (N, 3) or (N, 2) arrays in one common frame.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from deformap.geometry import se2

NO_MATCH = -1


def _xy(poses: ArrayLike) -> NDArray[np.float64]:
    arr = np.asarray(poses, dtype=np.float64)
    return arr.reshape(-1, arr.shape[-1])[:, :2] if arr.size else np.zeros((0, 2))


def pair_distances(query_poses: ArrayLike, reference_poses: ArrayLike, pairs: ArrayLike) -> NDArray[np.float64]:
    """Planar distance (metres) between ``query_poses[q]`` and ``reference_poses[r]`` for each (q, r)."""
    p = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    if p.shape[0] == 0:
        return np.zeros(0)
    q, r = _xy(query_poses), _xy(reference_poses)
    return np.linalg.norm(q[p[:, 0]] - r[p[:, 1]], axis=1)


def consistent(query_poses: ArrayLike, reference_poses: ArrayLike, pairs: ArrayLike, radius_m: float) -> NDArray[np.bool_]:
    """Boolean mask: which pairs (q, r) lie closer than ``radius_m`` in the given poses."""
    return pair_distances(query_poses, reference_poses, pairs) < radius_m


def consistency_score(query_poses: ArrayLike, reference_poses: ArrayLike, pairs: ArrayLike, radius_m: float) -> int:
    """The hypothesis score: how many pairs (of the image correspondences C) are consistent."""
    return int(consistent(query_poses, reference_poses, pairs, radius_m).sum())


def pairs_within_radius(query_poses: ArrayLike, reference_poses: ArrayLike, radius_m: float,
                        apart_in_travel_m: float | None = None
                        ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
    """Every (query index, reference index, planar distance m) strictly closer than ``radius_m``.

    ``apart_in_travel_m`` (one session against itself, ``query_poses`` and ``reference_poses``
    the same trajectory): only pairs more than that far apart along its travel, its revisits,
    never its own neighbourhood.
    """
    q, r = _xy(query_poses), _xy(reference_poses)
    if q.shape[0] == 0 or r.shape[0] == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0)
    near = cKDTree(r).query_ball_point(q, r=radius_m, return_sorted=False)
    counts = np.fromiter((len(n) for n in near), dtype=np.int64, count=q.shape[0])
    qi = np.repeat(np.arange(q.shape[0]), counts)
    ri = np.fromiter((j for n in near for j in n), dtype=np.int64, count=int(counts.sum()))
    dist = np.linalg.norm(q[qi] - r[ri], axis=1)
    # query_ball_point includes the radius itself; the match radius is strict (consistent).
    keep = dist < radius_m
    if apart_in_travel_m is not None:
        travel = se2.travel_distance(np.column_stack([q, np.zeros(q.shape[0])]))  # (N, 2) or (N, 3) alike
        keep &= np.abs(travel[qi] - travel[ri]) > apart_in_travel_m
    return qi[keep], ri[keep], dist[keep]


def pose_correspondences(query_poses: ArrayLike, reference_poses: ArrayLike, radius_m: float,
                         apart_in_travel_m: float | None = None) -> NDArray[np.int64]:
    """For each query pose, the index of the nearest reference pose if closer than ``radius_m``, else -1;
    with ``apart_in_travel_m`` (one session against itself) among its revisits only
    (:func:`pairs_within_radius`)."""
    q, r = _xy(query_poses), _xy(reference_poses)
    out = np.full(q.shape[0], NO_MATCH, dtype=np.int64)
    if q.shape[0] == 0 or r.shape[0] == 0:
        return out
    if apart_in_travel_m is None:
        dist, idx = cKDTree(r).query(q, k=1)
        keep = dist < radius_m
        out[keep] = idx[keep]
        return out
    qi, ri, dist = pairs_within_radius(query_poses, reference_poses, radius_m, apart_in_travel_m)
    order = np.lexsort((ri, dist, qi))
    first = order[np.unique(qi[order], return_index=True)[1]]
    out[qi[first]] = ri[first]
    return out


def correspondence_pairs(correspondences: ArrayLike) -> NDArray[np.int64]:
    """(n, 2) pairs (q, r) from a correspondence vector, dropping -1 entries."""
    c = np.asarray(correspondences, dtype=np.int64).reshape(-1)
    q = np.flatnonzero(c != NO_MATCH)
    return np.column_stack([q, c[q]]).astype(np.int64)
