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
  first's supporting loops farther than D apart in its merged map); 1 without one.

"match" when the query's extent reaches ``min_overlap_m`` (the 100 m of the query's street that
makes two sessions share a street, SPEC section 11); for a session against itself, when both
passes' extents do; else "no match". Confidence (0 to 1): for a match
``min(1, extent / (2 min_overlap_m)) * margin``, for no match ``1 - extent / min_overlap_m``
(docs/verdict.md).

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
    indices = np.asarray(indices, dtype=np.int64).reshape(-1)
    if indices.size == 0:
        return 0.0
    travel = se2.travel_distance(poses)
    bins = np.floor(travel / bin_m).astype(np.int64)
    held = np.bincount(bins)
    counts = np.bincount(bins[indices], minlength=held.size)
    # A bin with no pose (frames farther apart than a bin) is a gap, never support.
    supported = np.flatnonzero((held > 0) & (counts >= np.minimum(min_per_bin, held)))
    if supported.size == 0:
        return 0.0
    max_gap_bins = int(round(max_gap_m / bin_m))
    breaks = np.flatnonzero(np.diff(supported) > max_gap_bins + 1)
    starts = supported[np.concatenate([[0], breaks + 1])]
    ends = supported[np.concatenate([breaks, [supported.size - 1]])]
    return float((ends - starts + 1).max() * bin_m)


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
    extent = (supported_stretch_m(query_poses, np.unique(loops[:, 0]), **stretch),
              supported_stretch_m(reference_poses, np.unique(loops[:, 1]), **stretch))
    return _Support(loops, extent, float(np.sqrt(np.mean(gap**2))))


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
          pairs: NDArray[np.int64], rule: VerdictRule) -> Verdict:
    """The verdict on ranked ``hypotheses`` (best first) of two maps (module docstring).

    Args:
        query_poses, reference_poses: (Q, 3), (R, 3) the maps' own dead-reckoned poses (own frames).
        hypotheses: the ranked hypotheses (each with ``constraints``, ``merged_query``,
            ``merged_reference``).
        pairs: (n, 2) C, the image correspondences the method ran on.
        rule: D, the whole-session parameters, the heading tolerance, one session or two
            (:class:`VerdictRule`; :meth:`VerdictRule.for_maps` gives ``deformap match``'s).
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
    if extent >= need:
        # Sure when the stretch is well beyond the minimum and the runner-up far behind.
        confidence = min(1.0, extent / (2.0 * need)) * margin
        side = "both passes" if self_pair else "query"
        reason = (f"match: {n1} loops from C consistent under both odometries cover {best.extent_m[0]:.0f} m / "
                  f"{best.extent_m[1]:.0f} m of travel ({side} >= {need:g} m), {margin:.0%} ahead of the runner-up")
        return Verdict(MATCH, round(float(confidence), 4), reason, evidence, _aligned(ranked[0], c_codes, r_size, rule))
    confidence = 1.0 - extent / need
    reason = (f"no match: the best hypothesis's {n1} consistent loops from C cover at most "
              f"{best.extent_m[0]:.0f} m of the query's travel ({best.extent_m[1]:.0f} m of the reference's; "
              f"< {need:g} m of {'revisited' if self_pair else 'shared'} street"
              f"{' on both passes' if self_pair else ''})")
    return Verdict(NO_MATCH, round(float(confidence), 4), reason, evidence, _aligned(ranked[0], c_codes, r_size, rule))
