"""Never worse: links the joint map disagrees with are dropped and the map solved again.

A pair's test sees two sessions; the joint solve sees all of them. A link whose loops the rest
of the map contradicts bends the sessions it ties: GNC (:mod:`~deformap.multisession.joint`)
drops the loops that disagree most, but the rest of that link's loops stay and pull. On the
seed-0 8-session world the two links between 01 and 03 had 23-24% of their loops dropped by GNC
(the other links 0-13%), and 03 ended 6 m worse than its dead reckoning (aligned alone); dropping
them did not help 03 (what bends it is links the rest of the map agrees with, docs/merge.md), so
the check, measured, guards against a contradicted link, not against every bend.

The evidence is the merge's own, never ground truth. After each joint solve, for each link:

- **consistency**: the share of its loops GNC dropped (their residual under the loop noise fails
  ``chi2.ppf(merge_probability, 3)`` in the map the other links agree on);
- **support**: the loops GNC kept.

A link is dropped when more than ``max_rejected`` (half) of its loops were dropped or fewer than
``merge_min_loops`` kept, and the joint graph is solved again without it (from the rigid
placement, so the dropped link's pull is gone from the start). A session whose every link to the
others is dropped is left in its own component. At most ``rounds`` re-solves.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from deformap.config import Config
from deformap.errors import InputError
from deformap.maps import Map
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
    """

    max_rejected: float = 0.5
    rounds: int = 2

    def __post_init__(self) -> None:
        if not (isinstance(self.max_rejected, (int, float)) and 0.0 <= self.max_rejected <= 1.0):
            raise InputError(f"never worse: max_rejected must be in [0, 1], got {self.max_rejected!r}")
        if not (isinstance(self.rounds, int) and self.rounds >= 0):
            raise InputError(f"never worse: rounds must be an integer >= 0, got {self.rounds!r}")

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


@dataclass(frozen=True)
class NeverWorseResult:
    """The final joint solution and what the check did.

    Attributes:
        joint: the last solution (its ``seconds`` summed over every solve).
        links: the links in it.
        dropped: one record per dropped link (``LinkCheck.to_dict()`` plus ``round``).
        rounds: per solve, its loops, inliers, links, dropped links and seconds.
        final_checks: the evidence of every link in the last solve.
    """

    joint: JointSolution
    links: list[Link]
    dropped: list[dict[str, Any]]
    rounds: list[dict[str, Any]]
    final_checks: list[LinkCheck]

    @property
    def triggered(self) -> bool:
        """Whether any link was dropped."""
        return bool(self.dropped)


def solve_never_worse(maps: list[Map], links: list[Link], config: Config, params: NeverWorseParams | None = None,
                      on_note: Callable[[str], None] | None = None) -> NeverWorseResult:
    """Solve the joint graph, drop the links the map disagrees with, solve again (module docstring)."""
    import dataclasses

    params = params or NeverWorseParams()
    names = [m.name for m in maps]
    active = list(links)
    dropped: list[dict[str, Any]] = []
    rounds: list[dict[str, Any]] = []
    seconds = 0.0
    for round_no in range(params.rounds + 1):
        joint = solve_joint(maps, active, config, on_note=on_note)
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
    return NeverWorseResult(joint=joint, links=active, dropped=dropped, rounds=rounds, final_checks=checks)
