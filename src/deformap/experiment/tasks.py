"""Building blocks of the paper's benchmark (docs/design.md, "Benchmark"): down-sampling, the ground-truth
co-visibility rule, loop-less sub-trajectory extraction, view overlap and pair selection.

Everything here works on ground-truth poses ``(x, y, θ)`` in one world frame (metres, radians)
and on pose indices; no file I/O. A *segment* is a half-open index range ``[start, stop)`` of a
session's poses.

The co-visibility rule (our stand-in for the paper's "image correspondence" while building, so the
benchmark does not depend on the method under test): two poses see the same place iff their planar
distance is below ``radius_m`` **and** their headings differ by less than ``max_angle_rad``. A
forward-looking camera driven the opposite way sees the other side of the street, which the paper
notes retrieval usually fails on, so opposite passes are not co-visible.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from deformap.geometry import se2

IntArray = NDArray[np.int64]
FloatArray = NDArray[np.float64]


def downsample_by_distance(poses: FloatArray, spacing_m: float) -> IntArray:
    """Indices that keep about one pose per ``spacing_m`` metres travelled.

    Pose ``k`` of the result is the first pose whose travel distance reaches ``k * spacing_m``;
    the first pose is always kept, stationary stretches collapse to one pose.
    """
    if spacing_m <= 0:
        raise ValueError(f"spacing_m must be positive, got {spacing_m!r}")
    poses = np.asarray(poses, dtype=np.float64)
    if poses.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    travel = se2.travel_distance(poses)
    marks = np.arange(0.0, travel[-1] + 1e-9, spacing_m)
    idx = np.searchsorted(travel, marks - 1e-9, side="left")
    return np.unique(idx[idx < poses.shape[0]]).astype(np.int64)


@dataclass(frozen=True)
class CoVisibility:
    """Ground-truth co-visibility: closer than ``radius_m`` and headings within ``max_angle_rad``."""

    radius_m: float = 10.0
    max_angle_rad: float = float(np.pi / 4)

    def __post_init__(self) -> None:
        if not self.radius_m > 0:
            raise ValueError(f"CoVisibility.radius_m must be positive, got {self.radius_m!r}")
        if not 0 < self.max_angle_rad <= np.pi:
            raise ValueError(f"CoVisibility.max_angle_rad must be in (0, pi], got {self.max_angle_rad!r}")

    def pairs(self, a: FloatArray, b: FloatArray) -> IntArray:
        """(n, 2) index pairs ``(i, j)``: pose ``a[i]`` and pose ``b[j]`` are co-visible."""
        a = np.asarray(a, dtype=np.float64)
        b = np.asarray(b, dtype=np.float64)
        if a.shape[0] == 0 or b.shape[0] == 0:
            return np.zeros((0, 2), dtype=np.int64)
        sparse = cKDTree(a[:, :2]).sparse_distance_matrix(cKDTree(b[:, :2]), self.radius_m, output_type="ndarray")
        i = sparse["i"].astype(np.int64)
        j = sparse["j"].astype(np.int64)
        keep = sparse["v"] < self.radius_m
        keep &= np.abs(se2.wrap_angle(a[i, 2] - b[j, 2])) < self.max_angle_rad
        out = np.column_stack([i[keep], j[keep]])
        return out[np.lexsort((out[:, 1], out[:, 0]))]


def first_loop_partner(poses: FloatArray, covis: CoVisibility, loop_travel_m: float) -> IntArray:
    """For each pose ``k``, the first later pose ``m`` with travel(m) - travel(k) > ``loop_travel_m``
    that is co-visible with ``k`` (a large loop), or ``N`` where there is none."""
    n = poses.shape[0]
    travel = se2.travel_distance(poses)
    pairs = covis.pairs(poses, poses)
    far = (pairs[:, 1] > pairs[:, 0]) & (travel[pairs[:, 1]] - travel[pairs[:, 0]] > loop_travel_m)
    pairs = pairs[far]
    out = np.full(n, n, dtype=np.int64)
    np.minimum.at(out, pairs[:, 0], pairs[:, 1])
    return out


def maximal_loopless_stops(poses: FloatArray, covis: CoVisibility, loop_travel_m: float) -> IntArray:
    """``stop[i]``: the largest ``j`` such that the segment ``[i, j)`` has no large loop.

    A segment has a large loop iff it holds poses ``k < m`` with ``f(k) <= m`` where ``f`` is
    :func:`first_loop_partner`; so ``[i, j)`` is loop-less iff ``min_{k >= i} f(k) >= j``, the
    suffix minimum of ``f``.
    """
    partner = first_loop_partner(poses, covis, loop_travel_m)
    return np.minimum.accumulate(partner[::-1])[::-1].astype(np.int64)


def has_large_loop(poses: FloatArray, covis: CoVisibility, loop_travel_m: float) -> bool:
    """Whether a trajectory has two co-visible poses more than ``loop_travel_m`` apart in travel."""
    return bool((first_loop_partner(poses, covis, loop_travel_m) < poses.shape[0]).any())


def loopless_segments(
    poses: FloatArray,
    covis: CoVisibility,
    loop_travel_m: float,
    stride_m: float,
    min_length_m: float,
    max_length_m: float,
    run: IntArray | None = None,
) -> IntArray:
    """Candidate maps: (n, 2) segments ``[start, stop)`` that are loop-less.

    Starts are taken every ``stride_m`` metres of travel; each segment runs from its start as far as
    it stays loop-less, capped at ``max_length_m`` of travel and at the end of its *run* (``run``:
    (N,) id of the continuous piece of track each pose belongs to, e.g. between GPS outages; a
    segment never spans two); segments shorter than ``min_length_m`` are dropped, and so are
    repeats (same stop as the previous start, which is then nested in it).
    """
    n = poses.shape[0]
    travel = se2.travel_distance(poses)
    stops = maximal_loopless_stops(poses, covis, loop_travel_m)
    if run is not None:
        run = np.asarray(run)
        change = np.flatnonzero(np.diff(run) != 0) + 1
        ends = np.append(change, n)
        run_end = ends[np.searchsorted(ends, np.arange(n), side="right")]
        stops = np.minimum(stops, run_end)
    starts = np.unique(np.searchsorted(travel, np.arange(0.0, travel[-1] + 1e-9, stride_m)))
    starts = starts[starts < n]
    cap = np.searchsorted(travel, travel[starts] + max_length_m, side="right")
    seg_stops = np.minimum(stops[starts], cap)
    length = travel[seg_stops - 1] - travel[starts]
    keep = length >= min_length_m
    segments = np.column_stack([starts[keep], seg_stops[keep]]).astype(np.int64)
    if segments.shape[0] > 1:
        # a later start with the same stop (loop- or run-truncated) is nested in the previous one
        dup = np.concatenate([[False], segments[1:, 1] == segments[:-1, 1]])
        segments = segments[~dup]
    return segments


def view_overlaps(
    query_segments: IntArray,
    reference_segments: IntArray,
    covis_pairs: IntArray,
    reference_travel: FloatArray,
) -> FloatArray:
    """View overlap (metres) of every (query segment, reference segment) pair, shape (nq, nr).

    The view overlap of a pair is the largest travel distance between two reference poses of the
    reference segment that each are co-visible with some pose of the query segment (0 where fewer
    than one such pose). ``covis_pairs`` are the co-visible (query-session index, reference-session
    index) pairs of the two whole sessions; ``reference_travel`` the reference session's
    cumulative travel distance.
    """
    nr_poses = reference_travel.shape[0]
    out = np.zeros((query_segments.shape[0], reference_segments.shape[0]))
    if covis_pairs.shape[0] == 0 or reference_segments.shape[0] == 0:
        return out
    rs, re = reference_segments[:, 0], reference_segments[:, 1]
    positions = np.arange(nr_poses)
    for k, (qs, qe) in enumerate(query_segments):
        sel = (covis_pairs[:, 0] >= qs) & (covis_pairs[:, 0] < qe)
        if not sel.any():
            continue
        hit = np.zeros(nr_poses, dtype=bool)
        hit[covis_pairs[sel, 1]] = True
        # first hit at or after i, last hit at or before i
        next_hit = np.minimum.accumulate(np.where(hit, positions, nr_poses)[::-1])[::-1]
        prev_hit = np.maximum.accumulate(np.where(hit, positions, -1))
        first = next_hit[rs]
        last = prev_hit[re - 1]
        valid = (first < re) & (last >= rs)
        out[k, valid] = reference_travel[last[valid]] - reference_travel[first[valid]]
    return out


def _shared_fraction(a: IntArray, b: IntArray) -> FloatArray:
    """Shared index count of segment ``a`` with each segment of ``b``, over the shorter length."""
    inter = np.clip(np.minimum(a[1], b[:, 1]) - np.maximum(a[0], b[:, 0]), 0, None)
    shorter = np.minimum(a[1] - a[0], b[:, 1] - b[:, 0])
    return inter / np.maximum(shorter, 1)


def select_pairs(
    query_segments: IntArray,
    reference_segments: IntArray,
    overlaps: FloatArray,
    count: int,
    max_shared_fraction: float = 0.5,
    allowed: NDArray[np.bool_] | None = None,
) -> list[tuple[int, int, float]]:
    """The ``count`` pairs with the largest view overlap, 0 overlap excluded.

    Pairs are taken greedily by decreasing overlap (ties: lower indices first); a pair is skipped as
    a near-repeat when its query segment and its reference segment each share more than
    ``max_shared_fraction`` of their poses with those of one pair already chosen. ``allowed``
    (nq, nr) masks pairs out (e.g. same-pass pairs within one session).

    Returns:
        ``(query segment index, reference segment index, overlap_m)`` triples, best first.
    """
    score = np.where(overlaps > 0, overlaps, 0.0)
    if allowed is not None:
        score = np.where(allowed, score, 0.0)
    flat = np.flatnonzero(score.ravel() > 0)
    order = flat[np.argsort(-score.ravel()[flat], kind="stable")]
    chosen: list[tuple[int, int, float]] = []
    nr = overlaps.shape[1]
    for f in order:
        if len(chosen) >= count:
            break
        qi, ri = divmod(int(f), nr)
        if chosen:
            cq = query_segments[[c[0] for c in chosen]]
            cr = reference_segments[[c[1] for c in chosen]]
            repeat = (_shared_fraction(query_segments[qi], cq) > max_shared_fraction) & (
                _shared_fraction(reference_segments[ri], cr) > max_shared_fraction
            )
            if repeat.any():
                continue
        chosen.append((qi, ri, float(overlaps[qi, ri])))
    return chosen


def separated_in_travel(
    query_segments: IntArray, reference_segments: IntArray, travel: FloatArray, gap_m: float
) -> NDArray[np.bool_]:
    """(nq, nr) mask for segments of one session: True where the two travel intervals are more than
    ``gap_m`` apart, so the two maps are different passes (a revisit, not the same drive)."""
    qa, qb = travel[query_segments[:, 0]], travel[query_segments[:, 1] - 1]
    ra, rb = travel[reference_segments[:, 0]], travel[reference_segments[:, 1] - 1]
    gap = np.maximum(ra[None, :] - qb[:, None], qa[:, None] - rb[None, :])
    return gap > gap_m
