"""Whether two maps match at all: the verdict on a ranked list of hypotheses (issue 23, docs/verdict.md).

A method always returns a best hypothesis, also for two sessions that never drove the same street;
it then aligns look-alike places. The verdict reads the method's own evidence, never ground truth:

- **support**: the evidence loops of the rank-1 hypothesis (``Hypothesis.evidence``: robust's
  loops before it grew them along the aligned streets; all its loops otherwise) that are pairs of
  C (image correspondences found by retrieval) and that its solved map satisfies facing the same
  way (:func:`loop_heading_tolerance`): pairs consistent with each other under both maps' odometry
  (robust's gate). Grown loops are found given the alignment and are not evidence for it;
- **extent**: the longest unbroken stretch of travel those loops cover in each session (bins of D
  along the travel distance holding at least ``bin_loops`` distinct poses with a loop, gaps of at
  most ``max_gap_m``), in metres; the query's decides;
- **residual**: the RMS position gap (m) of those loops in the solved map;
- **margin**: how far ahead of the runner-up the best is, ``1 - support_2 / support_1``, the
  runner-up being the best-ranked hypothesis that contradicts the first (more than half of the
  first's supporting loops farther than D apart in its merged map); 1 without one;
- **appearance** (two sessions; :func:`appearance_agreement`): the poses of the query's longest
  supported stretch that hold no supporting loop but that the solved map puts within D of a
  reference pose facing the same way: the mean z-score of each one's descriptor distance to that
  reference pose against its distances to every reference image. The loops were chosen from C
  for their appearance and their geometry; these poses were not, so under an alignment of
  look-alike places they look like arbitrary pairs (mean z about 0, below it since C took the
  closest), under a true one like the same place seen again (above 0).

"match" when the query's extent reaches ``min_overlap_m`` (the 100 m of the query's street that
makes two sessions share a street, SPEC section 11) and, between two sessions, the stretch's other
joined poses look more alike than unrelated places (mean z above 0; no such pose: the extent
decides); for a session against itself, when both passes' extents do; else "no match".
Confidence (0 to 1): for a match ``min(1, extent / (2 min_overlap_m)) * margin * min(1, z)``
(the last factor 1 without an appearance score), for no match ``1 - extent / min_overlap_m``,
or ``min(1, -z)`` when the appearance decided (docs/verdict.md).

Frames and units: merged poses in the reference frame (m, rad); indices 0-based.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from deformap.config import Config
from deformap.consistency import threshold
from deformap.geometry import se2
from deformap.hypotheses import pair_codes
from deformap.maps import Map, same_session
from deformap.methods.robust.rank import violated

MATCH = "match"
NO_MATCH = "no match"
APPEARANCE_ROWS = 512
"""The most poses :func:`appearance_agreement` scores (evenly spread): bounds the distance rows it
computes when the retrieval kept no L2 grid."""


def heading_variance_per_metre(odometry: ArrayLike, odometry_cov: ArrayLike) -> float:
    """A map's odometry heading variance per metre of travel (rad² / m): the steps' heading
    variances summed over the travel they cover (per step for a map that does not move)."""
    steps = np.asarray(odometry, dtype=np.float64).reshape(-1, 3)
    variance = float(np.asarray(odometry_cov, dtype=np.float64).reshape(-1, 3, 3)[:, 2, 2].sum())
    travel = float(np.linalg.norm(steps[:, :2], axis=1).sum())
    return variance / travel if travel > 0 else variance / max(1, steps.shape[0])


def loop_heading_tolerance(query: Map, reference: Map, config: Config) -> float:
    """The most the two poses of a loop may face apart in a solved map (rad): ``config.whole_session
    .max_loop_heading_rad`` when set, else the heading noise both maps' odometry accumulates over D
    (``match_radius_m``) of travel, at robust's gate bound (chi-square, 3 dof, ``pcm.probability``):
    ``sqrt(bound * D * (h_q + h_r))``, h each map's :func:`heading_variance_per_metre`. Two poses
    within D of each other on one street differ in heading by what each map's odometry turned over
    that distance; a loop at a crossing or a corner differs by far more."""
    fixed = config.whole_session.max_loop_heading_rad
    if fixed is not None:
        return float(fixed)
    per_metre = (heading_variance_per_metre(query.odometry, query.odometry_cov)
                 + heading_variance_per_metre(reference.odometry, reference.odometry_cov))
    return float(np.sqrt(threshold(config) * config.match_radius_m * per_metre))


def facing_same_way(merged_query: NDArray[np.float64], merged_reference: NDArray[np.float64],
                    loops: NDArray[np.int64], max_heading_rad: float) -> NDArray[np.bool_]:
    """(k,) which loops (q, r) join two poses whose headings differ by at most ``max_heading_rad``
    in the given merged map (reference frame)."""
    loops = np.asarray(loops, dtype=np.int64).reshape(-1, 2)
    if loops.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    dtheta = se2.wrap_angle(merged_reference[loops[:, 1], 2] - merged_query[loops[:, 0], 2])
    return np.abs(dtheta) <= max_heading_rad


def supported_stretch_m(poses: NDArray[np.float64], indices: NDArray[np.int64], bin_m: float,
                        min_per_bin: int, max_gap_m: float) -> float:
    """The longest stretch of travel (m) of ``poses`` along which the bins of ``bin_m`` of travel
    that hold at least ``min_per_bin`` of ``indices`` follow each other with gaps of at most
    ``max_gap_m`` (from its first supported bin to its last).

    A bin that holds fewer than ``min_per_bin`` poses of the map at all (a session with frames
    metres apart, e.g. Nordland's train at about 6 m per frame) is supported when every pose it
    holds is among ``indices``: the rule asks for loops at distinct poses, not for more poses than
    the map has there.

    >>> import numpy as np
    >>> line = np.column_stack([np.arange(100.0), np.zeros(100), np.zeros(100)])
    >>> idx = np.array([1, 2, 3, 11, 12, 13, 21, 22, 35, 36, 37, 55, 56, 57])
    >>> supported_stretch_m(line, idx, 10.0, 3, 0.0), supported_stretch_m(line, idx, 10.0, 3, 10.0)
    (20.0, 60.0)
    >>> sparse = np.column_stack([6.0 * np.arange(40), np.zeros(40), np.zeros(40)])  # a pose every 6 m
    >>> supported_stretch_m(sparse, np.arange(5, 30), 10.0, 3, 20.0)  # one or two poses per bin, all held
    150.0
    """
    return supported_stretch(poses, indices, bin_m, min_per_bin, max_gap_m)[0]


def supported_stretch(poses: NDArray[np.float64], indices: NDArray[np.int64], bin_m: float,
                      min_per_bin: int, max_gap_m: float) -> tuple[float, NDArray[np.int64]]:
    """The longest stretch of :func:`supported_stretch_m`: its length (m) and the indices of the
    poses of ``poses`` on it (the first such stretch when two are as long), every pose of its bins
    whether it holds one of ``indices`` or not; (0.0, empty) when no bin is supported.

    >>> import numpy as np
    >>> line = np.column_stack([np.arange(100.0), np.zeros(100), np.zeros(100)])
    >>> metres, on_it = supported_stretch(line, np.array([1, 2, 3, 11, 12, 13, 55, 56, 57]), 10.0, 3, 0.0)
    >>> metres, on_it.tolist() == list(range(20))
    (20.0, True)
    """
    indices = np.asarray(indices, dtype=np.int64).reshape(-1)
    empty = (0.0, np.zeros(0, dtype=np.int64))
    if indices.size == 0:
        return empty
    travel = se2.travel_distance(poses)
    bins = np.floor(travel / bin_m).astype(np.int64)
    held = np.bincount(bins)
    counts = np.bincount(bins[indices], minlength=held.size)
    # A bin with no pose (frames farther apart than a bin) is a gap, never support.
    supported = np.flatnonzero((held > 0) & (counts >= np.minimum(min_per_bin, held)))
    if supported.size == 0:
        return empty
    max_gap_bins = int(round(max_gap_m / bin_m))
    breaks = np.flatnonzero(np.diff(supported) > max_gap_bins + 1)
    starts = supported[np.concatenate([[0], breaks + 1])]
    ends = supported[np.concatenate([breaks, [supported.size - 1]])]
    k = int(np.argmax(ends - starts))
    on_it = np.flatnonzero((bins >= starts[k]) & (bins <= ends[k])).astype(np.int64)
    return float((ends[k] - starts[k] + 1) * bin_m), on_it


@dataclass(frozen=True)
class Appearance:
    """The two maps' image descriptors, which the verdict's appearance check reads.

    Attributes:
        query, reference: (Q, d), (R, d) the maps' descriptors (rows in pose order).
        l2_grid: (Q, R) the L2 distance of every query descriptor to every reference descriptor
            when the retrieval computed it (:attr:`deformap.retrieval.RetrievalResult.l2_grid`),
            else None (the rows the check needs are computed).
    """

    query: NDArray[Any]
    reference: NDArray[Any]
    l2_grid: NDArray[np.float32] | None = None

    @classmethod
    def of(cls, query: Map, reference: Map, l2_grid: NDArray[np.float32] | None = None) -> Appearance:
        """The descriptors of two maps, with the retrieval's L2 grid when it has one."""
        return cls(query.descriptors, reference.descriptors, l2_grid)

    def distance_rows(self, rows: NDArray[np.int64]) -> NDArray[np.float32]:
        """(len(rows), R) L2 distances (descriptor units) of query descriptors ``rows`` to every
        reference descriptor."""
        rows = np.asarray(rows, dtype=np.int64)
        if self.l2_grid is not None:
            return np.asarray(self.l2_grid[rows], dtype=np.float32)
        q = np.asarray(self.query[rows], dtype=np.float32)
        r = np.asarray(self.reference, dtype=np.float32)
        squared = np.einsum("ij,ij->i", q, q)[:, None] + np.einsum("ij,ij->i", r, r)[None, :] - 2.0 * (q @ r.T)
        return np.sqrt(np.maximum(squared, 0.0))


def appearance_agreement(merged_query: NDArray[np.float64], merged_reference: NDArray[np.float64],
                         rows: NDArray[np.int64], appearance: Appearance, radius_m: float,
                         max_heading_rad: float, max_rows: int = APPEARANCE_ROWS) -> tuple[float | None, int]:
    """How much more alike than unrelated places the poses a merged map joins look (module docstring).

    For each query pose of ``rows`` that the merged map (reference frame, metres, radians) puts
    within ``radius_m`` of a reference pose facing the same way (within ``max_heading_rad``), the
    z-score of its descriptor's L2 distance to the nearest such reference pose against its
    distances to every reference pose: ``(mean - distance) / standard deviation`` of its row,
    positive when the two look more alike than the query image and an arbitrary reference image.
    At most ``max_rows`` of those poses, evenly spread along ``rows``, are scored.

    Returns:
        (the mean z-score, or None when no pose of ``rows`` is joined to the reference; how many
        poses were scored).
    """
    from scipy.spatial import cKDTree

    rows = np.asarray(rows, dtype=np.int64).reshape(-1)
    if rows.size == 0 or merged_reference.shape[0] == 0:
        return None, 0
    tree = cKDTree(merged_reference[:, :2])
    joined, partners = [], []
    for i, near in zip(rows, tree.query_ball_point(merged_query[rows, :2], radius_m)):
        near = np.asarray(near, dtype=np.int64)
        if near.size == 0:
            continue
        near = near[np.abs(se2.wrap_angle(merged_reference[near, 2] - merged_query[i, 2])) <= max_heading_rad]
        if near.size == 0:
            continue
        gap = np.linalg.norm(merged_reference[near, :2] - merged_query[i, :2], axis=1)
        joined.append(int(i))
        partners.append(int(near[np.argmin(gap)]))
    if not joined:
        return None, 0
    keep = np.unique(np.linspace(0, len(joined) - 1, min(len(joined), max_rows)).round().astype(np.int64))
    scored = np.asarray(joined, dtype=np.int64)[keep]
    partner = np.asarray(partners, dtype=np.int64)[keep]
    distances = appearance.distance_rows(scored).astype(np.float64)
    mean, spread = distances.mean(axis=1), distances.std(axis=1)
    z = (mean - distances[np.arange(scored.size), partner]) / np.where(spread > 0, spread, np.inf)
    return float(z.mean()), int(scored.size)


@dataclass(frozen=True)
class Verdict:
    """Whether the two maps match, how sure, and why.

    Attributes:
        verdict: ``"match"`` or ``"no match"``.
        confidence: 0 to 1 (docs/verdict.md): how sure the verdict is, whichever it is.
        reason: one line naming the evidence that decided.
        evidence: the numbers it read (support, extent_m per session, residual_m, margin, runner-up).
        support: (k, 2) the rank-1 hypothesis's loops (query index, reference index) from C within
            D facing the same way in its merged map, its evidence and the loops grown along the
            aligned streets alike; what the merge's pair job hands the joint graph. Not part of
            :meth:`to_dict`.
    """

    verdict: str
    confidence: float
    reason: str
    evidence: dict[str, Any] = field(default_factory=dict)
    support: NDArray[np.int64] = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64), compare=False,
                                       repr=False)

    @property
    def matched(self) -> bool:
        return self.verdict == MATCH

    def to_dict(self) -> dict[str, Any]:
        return {"verdict": self.verdict, "confidence": self.confidence, "reason": self.reason,
                "evidence": dict(self.evidence)}


@dataclass(frozen=True)
class VerdictRule:
    """What a verdict is judged by (module docstring).

    Attributes:
        radius_m: D, the match radius (m).
        params: :class:`deformap.whole_params.WholeSessionParams` (``min_overlap_m``,
            ``bin_loops``, ``max_gap_m``, ``max_loop_heading_rad``).
        max_heading_rad: the most the two poses of a loop may face apart in a solved map (rad;
            :func:`loop_heading_tolerance`, which needs the maps' odometry); None:
            ``params.max_loop_heading_rad``, which must then be set.
        self_pair: the two maps are one session (:func:`deformap.maps.same_session`): its
            revisits, where a loop (i, j) is also (j, i) (:func:`_rival`) and both passes of a
            revisit must reach the extent (the smaller of the two decides).
    """

    radius_m: float
    params: Any
    max_heading_rad: float | None = None
    self_pair: bool = False

    @classmethod
    def for_maps(cls, query: Map, reference: Map, config: Config) -> VerdictRule:
        """The rule ``deformap match`` judges two maps by: the config's D and whole-session
        parameters, the heading tolerance of both maps' odometry, one session or two."""
        return cls(config.match_radius_m, config.whole_session, loop_heading_tolerance(query, reference, config),
                   same_session(query, reference))

    @property
    def heading_rad(self) -> float:
        """The heading tolerance in force (rad)."""
        heading = self.params.max_loop_heading_rad if self.max_heading_rad is None else self.max_heading_rad
        if heading is None:
            raise ValueError("judge: max_heading_rad is needed when whole_session.max_loop_heading_rad is null "
                             "(loop_heading_tolerance gives it from the maps' odometry)")
        return float(heading)


@dataclass(frozen=True)
class _Support:
    loops: NDArray[np.int64]
    extent_m: tuple[float, float]
    residual_m: float
    stretch: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    """The query poses of the longest supported stretch (the one whose length is ``extent_m[0]``)."""


def _satisfied(h: Any, loops: NDArray[np.int64], c_codes: NDArray[np.int64], reference_size: int,
               rule: VerdictRule) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """The ``loops`` (k, 2) of ``h`` that are pairs of C and that its merged map puts within D
    facing the same way, with their position gaps (m)."""
    mq, mr = np.asarray(h.merged_query, dtype=np.float64), np.asarray(h.merged_reference, dtype=np.float64)
    loops = np.asarray(loops, dtype=np.int64).reshape(-1, 2)
    loops = loops[np.isin(pair_codes(loops, reference_size), c_codes)]
    gap = np.linalg.norm(mq[loops[:, 0], :2] - mr[loops[:, 1], :2], axis=1)
    ok = (gap <= rule.radius_m) & facing_same_way(mq, mr, loops, rule.heading_rad)
    return loops[ok], gap[ok]


def _support(h: Any, c_codes: NDArray[np.int64], query_poses: NDArray[np.float64],
             reference_poses: NDArray[np.float64], rule: VerdictRule) -> _Support:
    """The evidence loops of ``h`` from C that its merged map satisfies (module docstring), and
    their extent along both maps."""
    empty = _Support(np.zeros((0, 2), dtype=np.int64), (0.0, 0.0), float("inf"))
    if getattr(h, "merged_query", None) is None or getattr(h, "merged_reference", None) is None:
        return empty
    loops, gap = _satisfied(h, _evidence(h), c_codes, reference_poses.shape[0], rule)
    if loops.shape[0] == 0:
        return empty
    # The extent is measured along each map's own travel (its dead-reckoned poses).
    stretch = dict(bin_m=rule.radius_m, min_per_bin=rule.params.bin_loops, max_gap_m=rule.params.max_gap_m)
    # Distinct poses: an alias joins many poses of one map to one pose of the other, a street
    # driven by both gives loops at a new pose of each map every metre.
    query_extent, on_it = supported_stretch(query_poses, np.unique(loops[:, 0]), **stretch)
    extent = (query_extent, supported_stretch_m(reference_poses, np.unique(loops[:, 1]), **stretch))
    return _Support(loops, extent, float(np.sqrt(np.mean(gap**2))), on_it)


def _evidence(h: Any) -> NDArray[np.int64]:
    """The constraints of ``h`` that are evidence for its alignment: robust's loops before it grew
    them along the aligned streets (``Hypothesis.evidence``), else all of them."""
    evidence = getattr(h, "evidence", None)
    return np.asarray(h.constraints if evidence is None else evidence, dtype=np.int64).reshape(-1, 2)


def _aligned(h: Any, c_codes: NDArray[np.int64], reference_size: int, rule: VerdictRule) -> NDArray[np.int64]:
    """All loops of ``h`` (evidence and grown) from C that its merged map satisfies: (k, 2)."""
    if getattr(h, "merged_query", None) is None or getattr(h, "merged_reference", None) is None:
        return np.zeros((0, 2), dtype=np.int64)
    return _satisfied(h, np.asarray(h.constraints), c_codes, reference_size, rule)[0]


def _rival(ranked: list[Any], loops: NDArray[np.int64], radius_m: float, self_pair: bool = False) -> int | None:
    """Index of the best-ranked hypothesis after the first that contradicts it: its merged map
    puts more than half of the first's supporting ``loops`` farther than D apart (another answer,
    not the same one grown from another seed); None if there is none. For a session against
    itself (``self_pair``) a loop (i, j) is the loop (j, i) too: a hypothesis that holds the
    first's loops reversed (the same revisit, found from its other pass) does not contradict it."""
    if loops.shape[0] == 0:
        return 1 if len(ranked) > 1 else None
    for i in range(1, len(ranked)):
        h = ranked[i]
        if h.merged_query is None or h.merged_reference is None:
            continue
        mq, mr = np.asarray(h.merged_query), np.asarray(h.merged_reference)
        broken = violated(loops, mq, mr, radius_m)
        if self_pair:
            broken = min(broken, violated(loops[:, ::-1], mq, mr, radius_m))
        if 2 * broken > loops.shape[0]:
            return i
    return None


def judge(query_poses: NDArray[np.float64], reference_poses: NDArray[np.float64], hypotheses: Any,
          pairs: NDArray[np.int64], rule: VerdictRule, appearance: Appearance | None = None) -> Verdict:
    """The verdict on ranked ``hypotheses`` (best first) of two maps (module docstring).

    Args:
        query_poses, reference_poses: (Q, 3), (R, 3) the maps' own dead-reckoned poses (own frames).
        hypotheses: the ranked hypotheses (each with ``constraints``, ``merged_query``,
            ``merged_reference``).
        pairs: (n, 2) C, the image correspondences the method ran on.
        rule: D, the whole-session parameters, the heading tolerance, one session or two
            (:class:`VerdictRule`; :meth:`VerdictRule.for_maps` gives ``deformap match``'s).
        appearance: the maps' descriptors for the appearance check of two sessions (module
            docstring); None skips it (``deformap match`` always passes them).
    """
    ranked = list(hypotheses)
    if not ranked:
        return Verdict(NO_MATCH, 1.0, "no hypothesis: retrieval found no correspondence", {"support": 0})
    _ = rule.heading_rad  # fails (ValueError) before any work when no heading tolerance is set
    r_size = reference_poses.shape[0]
    params, self_pair = rule.params, rule.self_pair
    c_codes = np.unique(pair_codes(np.asarray(pairs, dtype=np.int64).reshape(-1, 2), r_size))
    best = _support(ranked[0], c_codes, query_poses, reference_poses, rule)
    rival = _rival(ranked, best.loops, rule.radius_m, self_pair)
    runner = _support(ranked[rival], c_codes, query_poses, reference_poses, rule) if rival is not None else None
    n1 = int(best.loops.shape[0])
    n2 = int(runner.loops.shape[0]) if runner is not None else 0
    margin = 1.0 - n2 / n1 if n1 else 0.0
    # The query's travel decides, as in the definition of sharing a street (SPEC section 11: at
    # least 100 m of the query within D of the reference); the reference's is evidence only (its
    # longest unbroken stretch can be cut by gaps where the reference drives the street apart).
    # A session against itself has no query and reference: a revisit is the same street driven
    # twice by one session, so both passes must hold the extent.
    extent = min(best.extent_m) if self_pair else best.extent_m[0]
    evidence = {"support": n1, "extent_m": [round(e, 1) for e in best.extent_m],
                "residual_m": round(best.residual_m, 3) if np.isfinite(best.residual_m) else None,
                "runner_up_rank": None if rival is None else rival + 1, "runner_up_support": n2,
                "margin": round(margin, 4)}
    need = params.min_overlap_m
    agreement, scored = None, 0
    if extent >= need and appearance is not None and not self_pair:
        # The stretch's other poses, those holding no supporting loop, that the solved map puts on
        # the reference: a true alignment joins places that look alike there too.
        h = ranked[0]
        others = np.setdiff1d(best.stretch, best.loops[:, 0])
        agreement, scored = appearance_agreement(np.asarray(h.merged_query, dtype=np.float64),
                                                 np.asarray(h.merged_reference, dtype=np.float64), others,
                                                 appearance, rule.radius_m, rule.heading_rad)
        evidence.update(appearance_z=None if agreement is None else round(agreement, 3), appearance_poses=scored)
    if extent >= need and agreement is not None and agreement <= 0.0:
        confidence = min(1.0, -agreement)
        reason = (f"no match: {n1} loops from C consistent under both odometries cover {best.extent_m[0]:.0f} m of "
                  f"the query's travel, but the {scored} other poses of that stretch the solved map puts on the "
                  f"reference look no more alike than unrelated places (mean z {agreement:+.2f})")
        return Verdict(NO_MATCH, round(float(confidence), 4), reason, evidence,
                       _aligned(ranked[0], c_codes, r_size, rule))
    if extent >= need:
        # Sure when the stretch is well beyond the minimum, the runner-up far behind and the
        # stretch's other joined poses look alike (a mean z-score of 1 or more).
        looks_alike = 1.0 if agreement is None else min(1.0, agreement)
        confidence = max(0.0, min(1.0, extent / (2.0 * need)) * margin * looks_alike)
        side = "both passes" if self_pair else "query"
        looks = ("" if agreement is None
                 else f", the stretch's {scored} other joined poses alike (mean z {agreement:+.2f})")
        reason = (f"match: {n1} loops from C consistent under both odometries cover {best.extent_m[0]:.0f} m / "
                  f"{best.extent_m[1]:.0f} m of travel ({side} >= {need:g} m), {margin:.0%} ahead of the runner-up"
                  f"{looks}")
        return Verdict(MATCH, round(float(confidence), 4), reason, evidence, _aligned(ranked[0], c_codes, r_size, rule))
    confidence = 1.0 - extent / need
    reason = (f"no match: the best hypothesis's {n1} consistent loops from C cover at most "
              f"{best.extent_m[0]:.0f} m of the query's travel ({best.extent_m[1]:.0f} m of the reference's; "
              f"< {need:g} m of {'revisited' if self_pair else 'shared'} street"
              f"{' on both passes' if self_pair else ''})")
    return Verdict(NO_MATCH, round(float(confidence), 4), reason, evidence, _aligned(ranked[0], c_codes, r_size, rule))
