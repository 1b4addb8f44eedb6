"""Like-for-like trajectory error of a merge, per session, where the maps carry ground truth.

Four numbers per session, each the RMS position error (metres) after the project's one SE(2) fit
(:func:`deformap.trajectory_error.align_se2`, least squares over positions, no scale):

- ``dead_reckoning``: the session's own poses (its odometry), aligned alone;
- ``after``: its merged poses, aligned alone (the shape of the session, whatever the others do);
- ``after_component``: its merged poses after **one** fit of all sessions of its linked component
  together (the shape and the placement among the others);
- ``ceiling``: its poses from the **same joint solver** (:func:`~deformap.multisession.joint.solve_joint`,
  same config, same sessions) given the ground-truth loops the matcher could find between the
  sessions of each of the merge's components, aligned alone; ``ceiling_component`` the same
  after one fit per component.

The ground-truth loops (:func:`ground_truth_loops`) are what identity loops can express:
same-direction passes of two sessions of one component and each session's own revisits; an
opposite-direction pass is a different image and no "same pose" loop, so it is left out. The
ceiling is thus what the merge would reach on this world if its matching were perfect: the parts
of a session that no same-direction pass comes near are corrected by nothing.

Ground truth is read here only, never by the merge's decisions.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from deformap.geometry import se2
from deformap.config import Config
from deformap.maps import Map
from deformap.multisession.align import ate_m, merged_ate_m
from deformap.multisession.joint import JointSolution, Link, solve_joint
from deformap.trajectory_error import align_se2

CEILING_STEP = 5
"""Every this many poses of a session a ground-truth loop is tried (about 5 m at 1 m spacing)."""
CEILING_RADIUS_M = 5.0
"""A ground-truth loop joins poses at most this far apart (metres, world frame)."""
CEILING_HEADING_RAD = 0.5
"""... facing the same way within this angle (radians): a same-direction pass."""

ATE_KEYS = ("dead_reckoning", "after", "after_component", "ceiling", "ceiling_component")


def ground_truth_loops(a: Map, b: Map, loop_travel_m: float) -> NDArray[np.int64]:
    """(k, 2) ground-truth loops (pose of ``a``, pose of ``b``): from every ``CEILING_STEP``-th
    pose of ``a`` to the nearest pose of ``b`` within ``CEILING_RADIUS_M`` whose heading differs
    by less than ``CEILING_HEADING_RAD``; for ``a`` itself only poses more than ``loop_travel_m``
    away in travel (its revisits, not its neighbours)."""
    from scipy.spatial import cKDTree

    if a.ground_truth is None or b.ground_truth is None:
        return np.zeros((0, 2), dtype=np.int64)
    picks = np.arange(0, len(a), CEILING_STEP)
    ta, tb = se2.travel_distance(a.ground_truth), se2.travel_distance(b.ground_truth)
    rows = []
    tree = cKDTree(b.ground_truth[:, :2])
    for i, near in zip(picks.tolist(), tree.query_ball_point(a.ground_truth[picks, :2], CEILING_RADIUS_M)):
        js = np.asarray(near, dtype=np.int64)
        if a.name == b.name:
            js = js[np.abs(tb[js] - ta[i]) > loop_travel_m]
        js = js[np.abs(se2.wrap_angle(a.ground_truth[i, 2] - b.ground_truth[js, 2])) < CEILING_HEADING_RAD]
        if js.size:
            d = np.linalg.norm(b.ground_truth[js, :2] - a.ground_truth[i, :2], axis=1)
            rows.append((i, int(js[np.argmin(d)])))
    return np.asarray(rows, dtype=np.int64).reshape(-1, 2)


def ceiling_links(maps: Sequence[Map], components: Sequence[Sequence[str]], config: Config) -> list[Link]:
    """Ground-truth links inside each component: every ordered pair of its sessions (query before
    reference in the maps' order, one direction is enough for truth) and each session with itself;
    a link's transform is the true query frame in the reference frame (for the placement only)."""
    by_name = {m.name: m for m in maps}
    links = []
    for component in components:
        for i, qa in enumerate(component):
            for qb in component[i:]:
                a, b = by_name[qa], by_name[qb]
                loops = ground_truth_loops(a, b, config.loop_travel_m)
                if loops.shape[0] < 2:
                    continue
                frame = se2.compose(se2.inverse(align_se2(b.poses, b.ground_truth)), align_se2(a.poses, a.ground_truth))
                links.append(Link(a.name, b.name, loops, frame))
    return links


def street_links(links: Sequence[Link], maps: Sequence[Map], config: Config) -> list[Link]:
    """``links`` (ground truth, :func:`ceiling_links`) with only their loop stretches that a
    verdict can stand on: loops chained within ``whole_session.max_gap_m`` of travel in both
    sessions (:func:`deformap.methods.robust.stretches.stretch_labels`) covering at least
    ``whole_session.min_overlap_m`` of the query's ground-truth travel (for a session's own
    revisits, of both passes' travel), the verdict's rule for sharing a street. Links left with
    fewer than two loops are dropped. Evaluation only: the ceiling a merge whose pairs are judged
    by the verdict could reach (``benchmarks/merge.py``)."""
    from deformap.methods.robust.stretches import stretch_labels

    travel = {m.name: se2.travel_distance(m.ground_truth) for m in maps if m.ground_truth is not None}
    need, gap = config.whole_session.min_overlap_m, config.whole_session.max_gap_m
    out = []
    for link in links:
        tq, tr = travel[link.query][link.loops[:, 0]], travel[link.reference][link.loops[:, 1]]
        labels = stretch_labels(tq, tr, gap)
        keep = np.zeros(len(labels), dtype=bool)
        for label in np.unique(labels).tolist():
            mine = labels == label
            extent = float(np.ptp(tq[mine]))
            if link.query == link.reference:
                extent = min(extent, float(np.ptp(tr[mine])))
            if extent >= need:
                keep |= mine
        if keep.sum() >= 2:
            out.append(Link(link.query, link.reference, link.loops[keep], link.transform))
    return out


def street_ceiling_ate(maps: Sequence[Map], components: Sequence[Sequence[str]], config: Config) -> dict[str, float]:
    """Each session's ATE (m, aligned alone) under the same joint solver given only the
    ground-truth loops of :func:`street_links` inside the merge's ``components``."""
    solution = solve_joint(list(maps), street_links(ceiling_links(maps, components, config), maps, config), config)
    return {m.name: round(float(ate_m(solution.poses[m.name], m.ground_truth)), 3) for m in maps}


def _by_component(poses: dict[str, NDArray[np.float64]], truth: dict[str, NDArray[np.float64]],
                  components: Sequence[Sequence[str]]) -> dict[str, float]:
    out: dict[str, float] = {}
    for component in components:
        out.update(merged_ate_m({n: poses[n] for n in component}, {n: truth[n] for n in component}))
    return out


def ceiling_solution(maps: Sequence[Map], components: Sequence[Sequence[str]], config: Config,
                     on_note: Callable[[str], None] | None = None) -> JointSolution:
    """The ceiling's joint solve: ``maps`` under :func:`solve_joint` with the ground-truth links
    (:func:`ceiling_links`) inside ``components`` (the merge's)."""
    links = ceiling_links(maps, components, config)
    if on_note is not None:
        on_note(f"ceiling: the joint solve with {sum(len(k.loops) for k in links)} ground-truth loops "
                f"({len(links)} links inside {len(components)} component(s))")
    # Links only inside the merge's components: a session the merge left alone is compared with
    # what its own revisits could give it. (Two sessions the merge linked without any true
    # same-direction pass fall apart here; each group then has its own frame and fit.)
    return solve_joint(list(maps), links, config)


@dataclass(frozen=True)
class CeilingJob:
    """The ceiling's solve as a job for a worker process (``deformap merge`` runs it beside its
    own joint solve): the map files in the merge's order, the components it is solved for and
    the joint config (:meth:`Config.to_dict`)."""

    paths: tuple[str, ...]
    components: tuple[tuple[str, ...], ...]
    config: dict[str, Any]


def run_ceiling_job(job: CeilingJob) -> JointSolution:
    """:func:`ceiling_solution` of a :class:`CeilingJob`, reading the map files itself."""
    from deformap.io.map import read_map

    maps = [read_map(p) for p in job.paths]
    return ceiling_solution(maps, [list(c) for c in job.components], Config.from_dict(job.config))


def like_for_like_ate(maps: Sequence[Map], joint: JointSolution, config: Config,
                      on_note: Callable[[str], None] | None = None, ceiling: JointSolution | None = None
                      ) -> tuple[dict[str, dict[str, float]] | None, float]:
    """Each session's five ATEs (module docstring, metres, 3 decimals) and the seconds the
    ceiling's solve took; ``(None, 0.0)`` when any map lacks ground truth. ``ceiling``: the
    ceiling's solution when it was already solved for ``joint.components``
    (:func:`ceiling_solution`), else it is solved here."""
    if any(m.ground_truth is None for m in maps):
        return None, 0.0
    truth = {m.name: m.ground_truth for m in maps}
    if ceiling is None:
        ceiling = ceiling_solution(maps, joint.components, config, on_note=on_note)
    after_component = _by_component(joint.poses, truth, joint.components)
    ceiling_component = _by_component(ceiling.poses, truth, ceiling.components)
    out = {}
    for m in maps:
        values = {"dead_reckoning": ate_m(m.poses, truth[m.name]), "after": ate_m(joint.poses[m.name], truth[m.name]),
                  "after_component": after_component[m.name], "ceiling": ate_m(ceiling.poses[m.name], truth[m.name]),
                  "ceiling_component": ceiling_component[m.name]}
        out[m.name] = {k: round(float(values[k]), 3) for k in ATE_KEYS}
    return out, ceiling.seconds


SHARED_HEADING_RAD = np.pi / 4
"""Same direction, for a shared street: headings within 45 degrees (SPEC, section 11)."""
SELF_APART_M = 100.0
"""A session shares a street with itself where two of its poses more than this far apart in
travel (the default ``loop_travel_m``) lie within the radius: its revisits."""


def shared_street_m(a: Map, b: Map, radius_m: float) -> float:
    """Metres of ``a``'s ground truth within ``radius_m`` of ``b``'s facing the same way within
    45 degrees (for ``a`` itself: of poses more than 100 m away in travel), counted as the poses
    that see ``b`` (:func:`deformap.session_evaluation.seeing_poses`) times ``a``'s median step;
    0.0 without ground truth. Evaluation only: what the pair selection and the verdicts are
    judged against."""
    from deformap.session_evaluation import seeing_poses

    if a.ground_truth is None or b.ground_truth is None or len(a) < 2:
        return 0.0
    hit = seeing_poses(a.ground_truth, b.ground_truth, radius_m, SHARED_HEADING_RAD,
                       apart_in_travel_m=SELF_APART_M if a.name == b.name else None)
    step = float(np.median(np.linalg.norm(np.diff(a.ground_truth[:, :2], axis=0), axis=1)))
    return round(float(hit.sum()) * step, 1)
