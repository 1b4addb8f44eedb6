"""Never worse: loops and links the rest of the joint map contradicts are dropped, the map solved again.

A pair's verdict sees two sessions; the joint solve sees all of them. Two checks, both on the
merge's own evidence, never ground truth:

1. **Stretches** (:func:`split_stretches`, :func:`check_stretches`). A link's loops come in
   stretches: loops within ``whole_session.max_gap_m`` (20 m) of each other in the travel of both
   sessions, one street driven by both. The stretch the verdict rests on is the link's longest
   (in the query's travel); any other stretch is a separate claim that two places are one, and
   a look-alike place makes such a claim over a few metres with dozens of loops. GNC judges loops
   one by one, so a dense look-alike stretch at the free tail of a session can outvote the
   odometry: on the seed-1 4-session world 41 loops tying 11's last 12 m to a street of 03 585 m
   away were all kept, and 01, 03 and 11 ended 2.7x, 5.9x and 1.9x worse than their dead
   reckoning (aligned alone). So the joint graph is first solved with each link's main stretch
   only (the **core**; least squares under a Cauchy kernel without loop selection: the core is a
   map to test against, and the full solve after the test judges every loop again with GNC; on
   the merge benchmark's worlds, seeds 0-2, selecting the core's loops with GNC changed no
   stretch decision and no kept loop and took the core solve 12-107 s instead of 2-10 s), and
   every other stretch is tested as **one** measurement against it: the
   relative pose of its middle loop's two poses in the core map, ``e = Log(x_q⁻¹ x_r)``, against
   its covariance there (the core graph's linearised information, inverted for those two poses:
   the odometry's drift between them and the nearest ties) plus the loop noise; kept when
   ``eᵀ Σ⁻¹ e <= chi2.ppf(merge_probability, 3)`` (11.34). On that world the two look-alike
   stretches scored 171 and 33, the 31 true ones at most 8.6; on its 8-session world 171 and 22,
   and 3 of 52 true ones 23-33 (dropped too; the core map there is itself bent by true ties).
2. **Links** (:func:`check_links`), after each solve: the share of a link's loops GNC dropped
   (their residual under the loop noise fails the same bound in the map the other links agree
   on) and the loops it kept. A link with more than ``max_rejected`` (half) of its loops dropped
   or fewer than ``merge_min_loops`` kept is dropped whole and the joint graph is solved again
   without it (from the rigid placement, so the dropped link's pull is gone from the start). A
   session whose every link to the others is dropped is left in its own component. At most
   ``rounds`` re-solves.

Neither check sees a bend that loops which are all true cause (docs/merge.md, "Never worse").
"""

from __future__ import annotations

from collections.abc import Callable
import dataclasses
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from deformap.config import Config
from deformap.errors import InputError
from deformap.geometry import se2
from deformap.loopmodel import chi2_bound
from deformap.maps import Map
from deformap.methods.robust.stretches import (Chain, information_factors, middle_loop, odometry_graph,
                                               relative_pose_tests, stretch_labels)
from deformap.multisession.joint import JointSolution, Link, solve_joint

@dataclass(frozen=True)
class NeverWorseParams:
    """Parameters of the never-worse check (module docstring).

    Attributes:
        max_rejected: share of a link's loops GNC may drop before the link is dropped (0 to 1);
            1.0 turns the check off. 0.5: at 0.15 the check dropped 11->01 on the seed-1
            8-session world (34% of its loops dropped by GNC) and 01 ended 12 m worse aligned
            alone (63.6 -> 75.4 m), and on seed 0 it dropped 01<->03 (23-24%) with no effect
            on any session beyond 0.4 m (docs/merge.md, "Never worse"). At 0.5 it drops a link
            only when the rest of the map contradicts most of it.
        rounds: most re-solves.
        stretches: whether each link's stretches besides its main one are tested against the
            core map first (module docstring); False: every loop of every link goes to the joint
            solve as before.
    """

    max_rejected: float = 0.5
    rounds: int = 2
    stretches: bool = True

    def __post_init__(self) -> None:
        if not (isinstance(self.max_rejected, (int, float)) and 0.0 <= self.max_rejected <= 1.0):
            raise InputError(f"never worse: max_rejected must be in [0, 1], got {self.max_rejected!r}")
        if not (isinstance(self.rounds, int) and self.rounds >= 0):
            raise InputError(f"never worse: rounds must be an integer >= 0, got {self.rounds!r}")
        if not isinstance(self.stretches, bool):
            raise InputError(f"never worse: stretches must be true or false, got {self.stretches!r}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class LinkCheck:
    """One link's evidence in one joint solve.

    Attributes:
        query, reference: the link's sessions.
        loops: its loops in the graph; kept: those GNC kept.
        rejected: share of its loops GNC dropped.
        median_chi2: median squared Mahalanobis norm of its loops' residuals in the solved map.
        drop: whether the check drops it; reason: why (empty when kept).
    """

    query: str
    reference: str
    loops: int
    kept: int
    rejected: float
    median_chi2: float
    drop: bool
    reason: str

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["rejected"] = round(self.rejected, 4)
        d["median_chi2"] = round(self.median_chi2, 3)
        return d


def check_links(joint: JointSolution, links: list[Link], names: list[str], config: Config,
                params: NeverWorseParams) -> list[LinkCheck]:
    """Each link's consistency and support in ``joint`` (module docstring)."""
    index = {n: k for k, n in enumerate(names)}
    out = []
    for link in links:
        if not len(link.loops):
            continue
        mine = (joint.loops[:, 0] == index[link.query]) & (joint.loops[:, 2] == index[link.reference])
        # A self link and a cross link share no rows; two links of one ordered pair never occur.
        total = int(mine.sum())
        kept = int(joint.inlier[mine].sum())
        rejected = 1.0 - kept / total if total else 0.0
        chi2 = float(np.median(joint.loop_chi2[mine])) if total and len(joint.loop_chi2) else 0.0
        reason = ""
        if rejected > params.max_rejected:
            reason = (f"consistency: GNC dropped {total - kept} of its {total} loops ({rejected:.0%} > "
                      f"{params.max_rejected:.0%}): the other links disagree with it")
        elif kept < config.merge.min_loops:
            reason = f"support: {kept} loops kept < merge_min_loops {config.merge.min_loops}"
        out.append(LinkCheck(link.query, link.reference, total, kept, rejected, chi2, bool(reason), reason))
    return out


def split_stretches(link: Link, query_travel: NDArray[np.float64], reference_travel: NDArray[np.float64],
                    gap_m: float) -> NDArray[np.int64]:
    """(k,) the stretch of each of ``link``'s k loops (module docstring): loops chained by
    neighbours within ``gap_m`` metres in the travel of both sessions (``*_travel``: each
    session's travel distance per pose, metres) share one. Label 0 is the main stretch, the one
    spanning most of the query's travel; the others are numbered by their first query pose.

    >>> link = Link("a", "b", np.array([[0, 0], [10, 10], [20, 20], [300, 40], [305, 45]]), np.zeros(3))
    >>> split_stretches(link, np.arange(400.0), np.arange(400.0), 20.0).tolist()
    [0, 0, 0, 1, 1]
    """
    return stretch_labels(query_travel[link.loops[:, 0]], reference_travel[link.loops[:, 1]], gap_m)


@dataclass(frozen=True)
class StretchCheck:
    """One stretch's test against the core map (module docstring).

    Attributes:
        query, reference: the link's sessions.
        loops: the stretch's loops.
        query_travel_m, reference_travel_m: the travel (m) it covers in each session.
        gap_m: how far apart the core map puts its middle loop's two poses (m).
        sigma_m: the position standard deviation of that relative pose in the core map, loop
            noise included (m; the square root of the trace of its position block).
        chi2: ``eᵀ Σ⁻¹ e`` of that relative pose; kept: whether it is within the bound.
    """

    query: str
    reference: str
    loops: int
    query_travel_m: tuple[float, float]
    reference_travel_m: tuple[float, float]
    gap_m: float
    sigma_m: float
    chi2: float
    kept: bool

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["query_travel_m"] = [round(v, 1) for v in self.query_travel_m]
        d["reference_travel_m"] = [round(v, 1) for v in self.reference_travel_m]
        for key in ("gap_m", "sigma_m", "chi2"):
            d[key] = round(d[key], 3) if np.isfinite(d[key]) else None
        return d


def _core_information(maps: list[Map], core: JointSolution, config: Config) -> Any:
    """The sparse LU factors of the core graph's information matrix at the core solution
    (:func:`deformap.methods.robust.stretches.information_factors`): the odometry, a gauge prior
    on each component's first pose and the core's kept loops (every loop of a core solved without
    selection; the joint graph's factors, :mod:`~deformap.multisession.joint`)."""
    base = odometry_graph([Chain(m.odometry, m.odometry_cov, core.offsets[m.name]) for m in maps],
                          [core.offsets[c[0]] for c in core.components])
    first = np.array([core.offsets[m.name] for m in maps], dtype=np.int64)
    kept = core.loops[core.inlier]
    loops = np.column_stack([first[kept[:, 0]] + kept[:, 1], first[kept[:, 2]] + kept[:, 3]])
    return information_factors(base, _every_pose(maps, core), loops, config.loops)


def _every_pose(maps: list[Map], core: JointSolution) -> NDArray[np.float64]:
    """(M, 3) the core solution's poses by key."""
    out = np.zeros((int(sum(len(m) for m in maps)), 3))
    for m in maps:
        out[core.offsets[m.name]:core.offsets[m.name] + len(m)] = core.poses[m.name]
    return out


def check_stretches(maps: list[Map], core: JointSolution, candidates: list[tuple[Link, NDArray[np.int64]]],
                   config: Config) -> list[StretchCheck]:
    """Each candidate stretch (a link and the stretch's loops) tested as one measurement against
    the core map (module docstring): its middle loop's relative pose against its covariance there
    (:func:`deformap.methods.robust.stretches.relative_pose_tests`)."""
    if not candidates:
        return []
    factors = _core_information(maps, core, config)
    bound = chi2_bound(config.merge.probability)
    component = {n: k for k, comp in enumerate(core.components) for n in comp}
    travel = {m.name: se2.travel_distance(m.poses) for m in maps}
    keys = []
    for link, loops in candidates:
        middle = middle_loop(loops, travel[link.query])
        keys.append((core.offsets[link.query] + int(middle[0]), core.offsets[link.reference] + int(middle[1])))
    chi2, gap, sigma = relative_pose_tests(factors, _every_pose(maps, core), np.asarray(keys), config.loops)
    out: list[StretchCheck] = []
    for (link, loops), c2, g, sg in zip(candidates, chi2, gap, sigma):
        linked = component[link.query] == component[link.reference]
        c2 = float(c2) if linked else float("inf")
        tq = travel[link.query][loops[:, 0]]
        tr = travel[link.reference][loops[:, 1]]
        out.append(StretchCheck(link.query, link.reference, int(len(loops)), (float(tq.min()), float(tq.max())),
                                (float(tr.min()), float(tr.max())), float(g), float(sg), c2, bool(c2 <= bound)))
    return out


@dataclass(frozen=True)
class NeverWorseResult:
    """The final joint solution and what the checks did.

    Attributes:
        joint: the last solution (its ``seconds`` summed over every solve, the core's included).
        links: the links in it (with the loops of their kept stretches).
        dropped: one record per dropped link (``LinkCheck.to_dict()`` plus ``round``).
        rounds: per solve, its loops, inliers, links, dropped links and seconds (the core solve
            first, ``"core": true``, when there was one).
        final_checks: the evidence of every link in the last solve.
        stretches: every stretch tested against the core map.
    """

    joint: JointSolution
    links: list[Link]
    dropped: list[dict[str, Any]]
    rounds: list[dict[str, Any]]
    final_checks: list[LinkCheck]
    stretches: list[StretchCheck] = field(default_factory=list)

    @property
    def triggered(self) -> bool:
        """Whether any link or stretch was dropped."""
        return bool(self.dropped) or any(not c.kept for c in self.stretches)


def main_stretches(maps: list[Map], links: list[Link], config: Config
                   ) -> tuple[list[Link], list[tuple[Link, NDArray[np.int64]]], list[NDArray[np.int64]]]:
    """Each link with its main stretch's loops only, the other stretches as (link, loops)
    candidates, and each link's stretch labels (:func:`split_stretches`, gap
    ``whole_session.max_gap_m``)."""
    travel = {m.name: se2.travel_distance(m.poses) for m in maps}
    core, candidates, labels = [], [], []
    for link in links:
        if not len(link.loops):
            core.append(link)
            labels.append(np.zeros(0, dtype=np.int64))
            continue
        label = split_stretches(link, travel[link.query], travel[link.reference], config.whole_session.max_gap_m)
        labels.append(label)
        core.append(dataclasses.replace(link, loops=link.loops[label == 0]))
        candidates += [(link, link.loops[label == k]) for k in range(1, int(label.max()) + 1)]
    return core, candidates, labels


def solve_never_worse(maps: list[Map], links: list[Link], config: Config, params: NeverWorseParams | None = None,
                      on_note: Callable[[str], None] | None = None) -> NeverWorseResult:
    """Test the links' stretches against the core map, solve the joint graph, drop the links the
    map disagrees with, solve again (module docstring)."""
    params = params or NeverWorseParams()
    names = [m.name for m in maps]
    active = list(links)
    dropped: list[dict[str, Any]] = []
    rounds: list[dict[str, Any]] = []
    stretches: list[StretchCheck] = []
    seconds = 0.0
    initial = None
    if params.stretches:
        core_links, candidates, labels = main_stretches(maps, links, config)
        if candidates:
            if on_note is not None:
                on_note(f"never worse: the core graph (each link's main stretch), then {len(candidates)} other "
                        f"stretch(es) tested against it")
            core = solve_joint(maps, core_links, config, on_note=on_note, select_loops=False)
            seconds += core.seconds
            rounds.append({"core": True, "loops": int(len(core.loops)), "inliers": int(core.inlier.sum()),
                           "links": len(core_links), "dropped_links": 0, "seconds": round(core.seconds, 3)})
            stretches = check_stretches(maps, core, candidates, config)
            verdicts = iter(stretches)
            active = []
            for link, label in zip(links, labels):
                keep = label == 0
                for k in range(1, int(label.max()) + 1 if len(label) else 1):
                    check = next(verdicts)
                    keep |= (label == k) & check.kept
                    if not check.kept and on_note is not None:
                        on_note(f"never worse: dropping a stretch of {check.loops} loops of {link.query}->"
                                f"{link.reference} (chi-square {check.chi2:.1f} against the core map)")
                active.append(dataclasses.replace(link, loops=link.loops[keep]))
            initial = core.poses
    for round_no in range(params.rounds + 1):
        joint = solve_joint(maps, active, config, initial=initial if round_no == 0 else None, on_note=on_note)
        seconds += joint.seconds
        checks = check_links(joint, active, names, config, params)
        bad = {(c.query, c.reference) for c in checks if c.drop}
        rounds.append({"loops": int(len(joint.loops)), "inliers": int(joint.inlier.sum()), "links": len(active),
                       "dropped_links": len(bad) if round_no < params.rounds else 0,
                       "seconds": round(joint.seconds, 3)})
        if not bad or round_no == params.rounds:
            break
        for c in checks:
            if c.drop:
                dropped.append(c.to_dict() | {"round": round_no})
                if on_note is not None:
                    on_note(f"never worse: dropping {c.query}->{c.reference} ({c.reason})")
        active = [link for link in active if (link.query, link.reference) not in bad]
    joint = dataclasses.replace(joint, seconds=seconds)
    return NeverWorseResult(joint=joint, links=active, dropped=dropped, rounds=rounds, final_checks=checks,
                            stretches=stretches)
