"""Loops of a solved ``robust`` hypothesis: the residual gate and guided augmentation.

- **Residual gate** (:func:`gate`): after a solve, a loop ``(q, r)`` whose whitened residual
  ``‖Log(x_q⁻¹ x_r) / σ‖²`` (:class:`deformap.loopmodel.LoopModel`, x the solved merged poses) exceeds the
  chi-square bound (3 dof, ``config.pcm.probability``) fights the odometry and the other loops: it
  is dropped and the graph solved again. The seed's own loop is never dropped (the hypothesis is
  defined by it).
- **Guided augmentation** (:func:`guided_pairs`): once a hypothesis has aligned the two maps,
  every query pose ``q`` whose merged position has reference poses within ``radius_m`` gets, as
  a new loop candidate, the one of them with the smallest descriptor L2 distance, if that
  distance is at most ``max_distance``. This looks beyond C (retrieval keeps only a few
  candidates per query image, found without knowing where the maps overlap) and extends the
  alignment along the whole overlap; the gate then removes the candidates that disagree. A map
  matched against itself (a search for its own revisits) never gets a candidate between poses
  ``loop_travel_m`` or less apart in travel: those are its neighbours, which any alignment of the
  map onto itself near the identity puts together.

Poses are (N, 3) arrays (x m, y m, theta rad) in the reference frame; nothing here reads files.
"""

from __future__ import annotations

import itertools

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from deformap.geometry import se2
from deformap.loopmodel import LoopModel
from deformap.maps import Map


def gate(merged_query: NDArray[np.float64], merged_reference: NDArray[np.float64], loops: NDArray[np.int64],
         keep: NDArray[np.bool_], model: LoopModel, bound: float) -> NDArray[np.bool_]:
    """Mask over ``loops``: True for loops whose squared whitened residual under ``model``
    (:meth:`deformap.loopmodel.LoopModel.whitened_sq`) is within the chi-square ``bound``, or
    marked in ``keep`` (loops that are never dropped, i.e. the seed)."""
    return (model.whitened_sq(merged_query, merged_reference, loops) <= bound) | keep


class DescriptorDistances:
    """Descriptor L2 distances of query and reference images, computed on first use for the whole
    (Q, R) grid with one matrix product (float32) and then only looked up.

    ``neighbours_within_m`` (metres of travel; a map matched against itself): pairs of poses at
    most that far apart along the map's travel are no candidates, their distance is infinite.
    ``grid``: the (Q, R) L2 distances when retrieval already computed them
    (:attr:`deformap.retrieval.RetrievalResult.l2_grid`); read, never written."""

    def __init__(self, query: Map, reference: Map, neighbours_within_m: float | None = None,
                 grid: NDArray[np.float32] | None = None) -> None:
        self._q = np.asarray(query.descriptors, dtype=np.float32)
        self._r = np.asarray(reference.descriptors, dtype=np.float32)
        self._grid: NDArray[np.float32] | None = None
        self._travel = None if neighbours_within_m is None else se2.travel_distance(query.poses)
        self._neighbours_within_m = neighbours_within_m
        if grid is not None and grid.shape == (len(query), len(reference)):
            self._grid = grid if neighbours_within_m is None else np.array(grid, dtype=np.float32)
            self._mask_neighbours()

    @property
    def grid(self) -> NDArray[np.float32]:
        """(Q, R) L2 distances (descriptor units)."""
        if self._grid is None:
            qn = np.einsum("ij,ij->i", self._q, self._q)
            rn = np.einsum("ij,ij->i", self._r, self._r)
            sq = qn[:, None] + rn[None, :] - 2.0 * (self._q @ self._r.T)
            self._grid = np.sqrt(np.maximum(sq, 0.0))
            self._mask_neighbours()
        return self._grid

    def _mask_neighbours(self) -> None:
        if self._travel is not None and self._grid is not None:
            near = np.abs(self._travel[:, None] - self._travel[None, :]) <= self._neighbours_within_m
            self._grid[near] = np.inf


def guided_pairs(merged_query: NDArray[np.float64], merged_reference: NDArray[np.float64],
                 distances: DescriptorDistances, radius_m: float, max_distance: float,
                 max_heading_rad: float | None = None) -> NDArray[np.int64]:
    """(k, 2) pairs (q, r): for each query pose, the reference pose within ``radius_m`` (metres)
    of it in the merged map with the smallest descriptor distance, kept if that distance is at
    most ``max_distance`` (descriptor units); sorted by q. With ``max_heading_rad`` (radians)
    only reference poses facing within it of the query pose's heading in the merged map count."""
    tree = cKDTree(merged_reference[:, :2])
    neighbours = tree.query_ball_point(merged_query[:, :2], radius_m, return_sorted=False)
    sizes = np.fromiter(map(len, neighbours), dtype=np.int64, count=len(neighbours))
    if sizes.sum() == 0:
        return np.zeros((0, 2), dtype=np.int64)
    q = np.repeat(np.arange(len(neighbours)), sizes)
    r = np.fromiter(itertools.chain.from_iterable(neighbours), dtype=np.int64, count=int(sizes.sum()))
    if max_heading_rad is not None:
        facing = np.abs(se2.wrap_angle(merged_reference[r, 2] - merged_query[q, 2])) <= max_heading_rad
        q, r = q[facing], r[facing]
    d = distances.grid[q, r]
    # Per query pose, its smallest distance: sort by (q, d) and take each q's first entry.
    order = np.lexsort((r, d, q))
    q, r, d = q[order], r[order], d[order]
    first = np.ones(q.size, dtype=bool)
    first[1:] = q[1:] != q[:-1]
    ok = first & (d <= max_distance)
    return np.column_stack([q[ok], r[ok]]).astype(np.int64)
