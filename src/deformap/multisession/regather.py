"""Joint-level loop gathering: once the sessions share one frame, every pair's dense C is read again.

A pair's own test (:mod:`~deformap.multisession.verify`) sees only its two sessions, and its loops
reach as far along a shared street as that pair's merged graph stays within D: stretches of
100-300 m on the synthetic campus, where the shared streets run for 500-2,000 m. After the first
joint solve every session of a component sits in one frame, corrected by all the others' loops,
so more of each pair's dense correspondences C land within D there. Each round:

1. for every ordered pair (and self pair) of sessions in one component, the pairs of its C within
   D (``match_radius_m``) in the joint map are the candidates (a self pair's C already excludes
   images within ``loop_travel_m`` of travel);
2. a candidate is consistent when its residual under the loop noise passes the chi-square test of
   ``merge_probability`` (3 dof), as in the pair's test;
3. the pair gives the joint graph loops only if at least ``merge_min_loops`` are consistent and
   they cover an unbroken stretch of at least ``merge_min_overlap_m`` of travel in each session
   (the pair test's extent check: a crossing or a look-alike place never makes one);
4. the joint graph is solved again (GNC, from the last solution) with the pairs' accepted loops
   and every new pair's loops, at most ``merge_max_loops`` per pair.

It stops after ``merge_joint_rounds`` rounds or when the loops grow by less than 5%. A pair that
its own test rejected can join here (its loops then come from the joint map, which the other
pairs placed); the accepted pairs keep their own loops as well.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from deformap import scoring
from deformap.config import Config
from deformap.maps import Map
from deformap.multisession.joint import Link
from deformap.multisession.verify import loop_consistent, spread_evenly, supported_stretch_m

MIN_GAIN = 1.05
"""Gathering stops when a round adds fewer than 5% more loops."""


@dataclass(frozen=True)
class Gathered:
    """One pair's loops gathered in the joint map.

    Attributes:
        query, reference: session names.
        candidates: pairs of C within D in the joint map.
        consistent: how many of them passed the chi-square test.
        overlap_m: the unbroken stretch (m) they cover in each session.
        loops: (k, 2) the loops the pair gives the joint graph (empty when it fails the checks).
    """

    query: str
    reference: str
    candidates: int
    consistent: int
    overlap_m: tuple[float, float]
    loops: NDArray[np.int64]

    @property
    def accepted(self) -> bool:
        return self.loops.shape[0] > 0


def gather_pair(query: Map, reference: Map, query_poses: NDArray[np.float64],
                reference_poses: NDArray[np.float64], correspondences: NDArray[np.int64], config: Config) -> Gathered:
    """Steps 1-3 of the module docstring for one pair, in the joint map's poses."""
    pairs = np.asarray(correspondences, dtype=np.int64).reshape(-1, 2)
    is_self = query.name == reference.name
    none = np.zeros((0, 2), dtype=np.int64)
    if pairs.shape[0] == 0:
        return Gathered(query.name, reference.name, 0, 0, (0.0, 0.0), none)
    cand = pairs[scoring.consistent(query_poses, reference_poses, pairs, config.match_radius_m)]
    if is_self and cand.shape[0]:
        cand = np.unique(np.sort(cand, axis=1), axis=0)  # (i, j) and (j, i) are one loop
    cons = cand[loop_consistent(query_poses, reference_poses, cand, config)]
    stretch = dict(bin_m=config.match_radius_m, min_per_bin=config.merge_bin_loops, max_gap_m=config.merge_max_gap_m)
    cover = (supported_stretch_m(query.poses, cons[:, 0], **stretch),
             supported_stretch_m(reference.poses, cons[:, 1], **stretch))
    ok = cons.shape[0] >= config.merge_min_loops and min(cover) >= config.merge_min_overlap_m
    loops = spread_evenly(cons, config.merge_max_loops) if ok else none
    return Gathered(query.name, reference.name, int(cand.shape[0]), int(cons.shape[0]), cover, loops)


def gather_links(maps: list[Map], results: list[dict[str, Any]], poses: dict[str, NDArray[np.float64]],
                 components: list[list[str]], config: Config) -> tuple[list[Link], list[Gathered]]:
    """Every pair's gathered loops in the joint map (steps 1-3), and the links for the next solve:
    each pair's own accepted loops joined with what it gathered (duplicates once)."""
    by_name = {m.name: m for m in maps}
    component_of = {n: k for k, comp in enumerate(components) for n in comp}
    links: list[Link] = []
    gathered: list[Gathered] = []
    for r in results:
        q, ref = r["query"], r["reference"]
        own = np.asarray(r["loops"], dtype=np.int64).reshape(-1, 2) if r["accepted"] else np.zeros((0, 2), dtype=np.int64)
        if component_of[q] != component_of[ref] or "correspondences" not in r:
            g = Gathered(q, ref, 0, 0, (0.0, 0.0), np.zeros((0, 2), dtype=np.int64))
        else:
            g = gather_pair(by_name[q], by_name[ref], poses[q], poses[ref],
                            np.asarray(r["correspondences"], dtype=np.int64), config)
        gathered.append(g)
        loops = np.unique(np.concatenate([own, g.loops]), axis=0) if (own.shape[0] or g.loops.shape[0]) else own
        if loops.shape[0]:
            links.append(Link(q, ref, loops, np.asarray(r["transform"], dtype=np.float64)))
    return links, gathered
