"""``merge``: every pair of sessions through an executor, then one joint map and its files.

1. Load the maps (names must be unique and file-name safe, descriptors of one length), hash
   their files, and plan the ordered pairs and self pairs (:mod:`~deformap.multisession.plan`).
2. With ``resume``, keep each pair file whose key (both maps' content, the method, the config)
   equals its job's; run the others through the executor (:mod:`deformap.scheduling`), each job
   writing its own file atomically as soon as it finishes.
3. Solve the joint pose graph of all sessions with the accepted pairs' loops
   (:mod:`~deformap.multisession.joint`), write ``merged.npz``, ``trajectories/*.tum``,
   ``trajectories/*.kitti``, ``merged.g2o``, ``merge.json`` and the two figures.

``merge.json``: ``sessions`` (name, file, poses, component), ``pairs`` (``query``, ``reference``,
``accepted``, ``score``, ``seconds``, ``reason``, ``candidate_loops``, ``consistent_loops``,
``overlap_m``, and where ground truth exists ``ground_truth``), ``accepted_pairs`` (list of
[query, reference]), ``joint`` (loops, inliers, components, seconds), ``ate_m`` per session
(``before``: its dead reckoning after its own SE(2) fit to its ground truth; ``after``: the merged
map after one SE(2) fit of all sessions of its component together), the ``method``, ``config``,
``seed`` and the run's ``seconds`` and ``pairs_computed`` / ``pairs_kept``.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_EXCEPTION, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from deformap.atomic import write_json
from deformap.config import Config
from deformap.errors import InputError
from deformap.maps import Map
from deformap.multisession.align import ate_m, merged_ate_m
from deformap.multisession.export import write_merged_g2o, write_merged_npz, write_trajectories
from deformap.multisession.joint import JointSolution, Link, solve_joint
from deformap.multisession.pairjob import read_pair_file, run_pair_job
from deformap.multisession.plan import PairJob, Session, file_digest, plan_pairs

SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]*$")
MERGE_JSON = "merge.json"


@dataclass
class MergeSummary:
    """What a merge did: the labels of the pairs computed now and kept from an earlier run, and
    the ``merge.json`` payload."""

    computed: list[str] = field(default_factory=list)
    kept: list[str] = field(default_factory=list)
    payload: dict[str, Any] = field(default_factory=dict)


def load_sessions(paths: Sequence[str | Path]) -> tuple[list[Map], list[Session]]:
    """The maps and their :class:`Session` records; bad input names the file and the field."""
    from deformap.io.map import read_map

    if len(paths) < 2:
        raise InputError(f"merge: needs at least two map files, got {len(paths)}")
    maps, sessions = [], []
    seen: dict[str, str] = {}
    for p in paths:
        path = Path(p).resolve()
        m = read_map(path)
        if not SAFE_NAME.match(m.name):
            raise InputError(f"{p}: field 'name': {m.name!r} is not usable as a file name (letters, digits, . _ -)")
        if m.name in seen:
            raise InputError(f"{p}: field 'name': {m.name!r} is also the name of {seen[m.name]} (session names must differ)")
        if maps and m.descriptor_dim != maps[0].descriptor_dim:
            raise InputError(f"{p}: field 'descriptors': {m.descriptor_dim}-d, but {sessions[0].path} has "
                             f"{maps[0].descriptor_dim}-d (describe every session's images the same way)")
        seen[m.name] = str(p)
        maps.append(m)
        sessions.append(Session(name=m.name, path=str(path), digest=file_digest(path), poses=len(m)))
    return maps, sessions


def default_config() -> Config:
    """The merge's defaults: the project's parameters with exact retrieval. The acceptance test
    judges every pair on the exact C anyway, so the method's own retrieval being exact costs one
    retrieval per pair instead of two. (The merge's loop sigma is ``merge.loop_sigma_xy_m``,
    applied by :func:`merge` whatever the config.)"""
    return Config().replace(retrieval="exact")


def default_method() -> str:
    """The merge's default matching method (docs/merge.md has the measurement behind it)."""
    return "naive"


def _check_method(name: str) -> None:
    """An unknown method name is bad input listing the known ones."""
    from deformap.methods import get_method

    get_method(name)


def _run_jobs(todo: list[PairJob], scheduler: str, workers: int | None, on_note: Callable[[str], None] | None,
              on_done: Callable[[dict[str, Any]], None] | None) -> list[dict[str, Any]]:
    from deformap.scheduling import open_executor

    results: list[dict[str, Any]] = []
    if not todo:
        return results
    with open_executor(scheduler, workers, on_note, jobs=len(todo)) as executor:
        pending = {executor.submit(run_pair_job, job) for job in todo}
        try:
            while pending:
                done, pending = wait(pending, return_when=FIRST_EXCEPTION)
                for fut in done:
                    results.append(fut.result())  # re-raises a worker's exception
                    if on_done is not None:
                        on_done(results[-1])
        except BaseException:
            for fut in pending:
                fut.cancel()
            raise
    return results


def _links(results: list[dict[str, Any]]) -> list[Link]:
    return [Link(query=r["query"], reference=r["reference"],
                 loops=np.asarray(r["loops"], dtype=np.int64).reshape(-1, 2),
                 transform=np.asarray(r["transform"], dtype=np.float64))
            for r in results if r["accepted"]]


def _joint_record(results: list[dict[str, Any]], joint: JointSolution
                  ) -> tuple[list[dict[str, Any]], dict[tuple[str, str], int]]:
    """The joint solve's record (loops, inliers, pairs giving loops, seconds; a list of one, as
    ``merge.json`` has always held it) and each pair's loops in the joint graph."""
    links = _links(results)
    rounds = [{"loops": int(len(joint.loops)), "inliers": int(joint.inlier.sum()),
               "pairs": len(links), "seconds": round(joint.seconds, 3)}]
    return rounds, {(link.query, link.reference): int(len(link.loops)) for link in links}


def _ate(maps: list[Map], joint: JointSolution) -> dict[str, dict[str, float]] | None:
    if any(m.ground_truth is None for m in maps):
        return None
    by_name = {m.name: m for m in maps}
    after: dict[str, float] = {}
    for component in joint.components:
        after.update(merged_ate_m({n: joint.poses[n] for n in component},
                                  {n: by_name[n].ground_truth for n in component}))  # type: ignore[misc]
    return {m.name: {"before": round(ate_m(m.poses, m.ground_truth), 3), "after": round(after[m.name], 3)}
            for m in maps}


def merge(map_paths: Sequence[str | Path], out_dir: str | Path, method: str | None = None,
          config: Config | None = None, scheduler: str = "processes", workers: int | None = None,
          resume: bool = False, seed: int = 0, plots: bool = True,
          on_start: Callable[[int, int], None] | None = None,
          on_done: Callable[[dict[str, Any]], None] | None = None,
          on_note: Callable[[str], None] | None = None) -> MergeSummary:
    """Merge the sessions in ``map_paths`` into one map under ``out_dir`` (module docstring).

    Args:
        method: a registered matching method (default :func:`default_method`).
        config: the parameters (default :func:`default_config`); recorded in every pair file and merge.json.
        scheduler, workers: where the pair jobs run (:func:`deformap.scheduling.open_executor`).
        resume: keep pair files of an earlier run with the same key; compute only the others.
        seed: recorded in merge.json (the pipeline itself draws no random numbers).
        on_start: called with (pairs to compute, pairs kept); on_done with each computed pair's result.
    """
    started = time.perf_counter()
    config = config or default_config()
    method = method or default_method()
    _check_method(method)
    out = Path(out_dir)
    maps, sessions = load_sessions(map_paths)
    jobs = plan_pairs(sessions, method, config.to_dict(), out)
    summary = MergeSummary()
    kept: dict[str, dict[str, Any]] = {}
    todo = []
    for job in jobs:
        old = read_pair_file(job.out_file, job.key) if resume else None
        if old is not None:
            kept[job.label] = old
            summary.kept.append(job.label)
        else:
            todo.append(job)
    if on_start is not None:
        on_start(len(todo), len(kept))
    computed = {f"{r['query']}->{r['reference']}": r for r in _run_jobs(todo, scheduler, workers, on_note, on_done)}
    summary.computed = [job.label for job in todo]
    results = [kept.get(job.label) or computed[job.label] for job in jobs]

    # Everything the merge solves and tests (the pairs' methods and acceptance test, in the pair
    # job; the joint graph and its g2o file, here) takes the merge's loop model, the one named
    # field merge.loop_sigma_xy_m; the pair keys and merge.json record the config as given.
    merge_config = config.replace(loops=config.merge_loop_model())
    joint = solve_joint(maps, _links(results), merge_config)
    rounds, joint_loops = _joint_record(results, joint)
    write_merged_npz(out / "merged.npz", maps, joint.poses)
    write_trajectories(out / "trajectories", maps, joint.poses)
    write_merged_g2o(out / "merged.g2o", maps, joint.poses, joint.offsets, joint.loops[joint.inlier], merge_config)
    component_of = {n: k for k, comp in enumerate(joint.components) for n in comp}
    payload: dict[str, Any] = {
        "sessions": [{"name": s.name, "file": s.path, "poses": s.poses, "component": component_of[s.name]}
                     for s in sessions],
        "pairs": [{k: r.get(k) for k in ("query", "reference", "accepted", "score", "seconds", "reason",
                                         "candidate_loops", "consistent_loops", "overlap_m", "ground_truth")}
                  | {"joint_loops": joint_loops.get((r["query"], r["reference"]), 0)}
                  for r in results],
        "accepted_pairs": [[r["query"], r["reference"]] for r in results if r["accepted"]],
        "joint": {"loops": int(len(joint.loops)), "inliers": int(joint.inlier.sum()),
                  "components": joint.components, "seconds": round(joint.seconds, 3),
                  "iterations": joint.iterations, "rounds": rounds},
        "ate_m": _ate(maps, joint),
        "method": method,
        "scheduler": scheduler,
        "workers": workers,
        "pairs_computed": len(summary.computed),
        "pairs_kept": len(summary.kept),
        "seconds": round(time.perf_counter() - started, 3),
        "config": config.to_dict(),
        "seed": seed,
    }
    if plots:
        from deformap.plotting.merge import plot_merged_sessions, plot_session_graph

        plot_merged_sessions(joint.poses, out / "merged.png")
        plot_session_graph([s.name for s in sessions], payload["pairs"], out / "session_graph.png")
    write_json(out / MERGE_JSON, payload)
    summary.payload = payload
    return summary
