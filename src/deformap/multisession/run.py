"""``merge``: the pairs worth matching through an executor, then one joint map and its files.

1. Load the maps (names must be unique and file-name safe, descriptors of one length), hash
   their files, and plan the ordered pairs and self pairs (:mod:`~deformap.multisession.plan`);
   unless ``all_pairs``, keep the pairs the fleet index selects
   (:mod:`~deformap.multisession.fleet_index`: about N log N jobs instead of N squared).
2. With ``resume``, keep each pair file whose key (both maps' content, the method, the config)
   equals its job's; run the others through the executor (:mod:`deformap.scheduling`), each job
   writing its own file atomically as soon as it finishes, reported as it finishes.
3. Solve the joint pose graph of all sessions with the accepted pairs' loops, under the
   matcher's loop model (:func:`merge_config`)
   (:mod:`~deformap.multisession.joint`), drop the links the solved map disagrees with and solve
   again (:mod:`~deformap.multisession.never_worse`), write ``merged.npz``, ``trajectories/*.tum``,
   ``trajectories/*.kitti``, ``merged.g2o``, the two figures and, last, ``merge.json`` (an
   earlier run's is removed when this one starts, so one on disk always describes the files
   beside it; an interrupted or failed merge leaves none). Where every map
   has ground truth, the ceiling's solve (:mod:`~deformap.multisession.ate`) runs on a worker
   beside the joint solve (two or more workers, or a cluster), for the components the accepted
   pairs make; solved again here if the never-worse check changed them.

``merge.json``: ``sessions`` (name, file, poses, component), ``pairs`` (``query``, ``reference``,
``accepted`` and ``confidence`` and ``reason`` (the matcher's verdict), ``score``, ``seconds``,
``cpu_seconds``, ``candidate_loops``, ``consistent_loops`` (the rank-1's loops of C that its
merged map satisfies, grown ones included), ``overlap_m`` (the verdict's extent),
``joint_loops`` / ``joint_kept`` / ``joint_dropped`` (its loops in the final joint graph and GNC's
decisions), ``never_worse`` (why the check dropped it, or null),
``stretches_dropped`` (its stretches the core-map test dropped), and where
ground truth exists ``ground_truth``), ``accepted_pairs`` (list of [query, reference]),
``pairs_selected`` (the fleet index's pairs, scores, backend and parameters; null with
``all_pairs``), ``joint`` (loops, inliers, components, seconds, rounds, ``never_worse`` (its
parameters, ``triggered``, the dropped links, every link's evidence, every tested stretch),
``loop_decisions``: every loop with kept/dropped and its residual's chi-square), ``ate_m`` per
session (:mod:`~deformap.multisession.ate`: ``dead_reckoning``, ``after``, ``after_component``,
``ceiling``, ``ceiling_component``, metres), the ``method``, ``scheduler``, ``workers`` (the number
used), ``config``, ``seed`` and the run's ``seconds``, ``pair_jobs_all``, ``pairs_computed`` /
``pairs_kept``.
"""

from __future__ import annotations

import contextlib
import re
import time
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import Executor, Future
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from deformap.atomic import write_json
from deformap.config import Config
from deformap.errors import InputError
from deformap.maps import Map
from deformap.multisession.ate import CeilingJob, like_for_like_ate, run_ceiling_job, shared_street_m
from deformap.multisession.export import write_merged_g2o, write_merged_npz, write_trajectories
from deformap.multisession.fleet_index import FleetIndexParams, FleetSelection, select_pairs
from deformap.multisession.joint import JointSolution, Link, linked_components, solve_joint
from deformap.multisession.never_worse import NeverWorseParams, NeverWorseResult, solve_never_worse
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
    """The merge's defaults: the matcher's (``Config()``, what ``deformap match`` runs with)."""
    return Config()


def default_method() -> str:
    """The merge's default matching method: the matcher's (:data:`deformap.matching.DEFAULT_METHOD`)."""
    from deformap.matching import DEFAULT_METHOD

    return DEFAULT_METHOD


def merge_config(config: Config) -> Config:
    """The config the joint graph, its never-worse check, its g2o file and its ceiling are solved
    with: ``config`` with the matcher's loop model (:meth:`deformap.config.Config.robust_loop_model`,
    ``robust.loop_sigma_xy_m``), so the pairs' loops are tested and solved in the joint graph
    under the noise they were found with."""
    return config.replace(loops=config.robust_loop_model())


def _check_method(name: str) -> None:
    """An unknown method name is bad input listing the known ones."""
    from deformap.methods import get_method

    get_method(name)


def _run_jobs(todo: list[PairJob], executor: Executor, scheduler: str,
              on_done: Callable[[dict[str, Any]], None] | None) -> list[dict[str, Any]]:
    from deformap.scheduling import InlineExecutor, wait_first

    results: list[dict[str, Any]] = []
    if isinstance(executor, InlineExecutor):
        # One job at a time in this process, so each pair is reported (and Ctrl-C stops the
        # run) as it finishes, not after all of them ran at submission.
        for job in todo:
            results.append(executor.submit(run_pair_job, job).result())
            if on_done is not None:
                on_done(results[-1])
        return results
    pending = {_submit(executor, scheduler, run_pair_job, job) for job in todo}
    try:
        while pending:
            # Each pair as it finishes (a person sees progress; its file is already written).
            done, pending = wait_first(pending)
            for fut in done:
                results.append(fut.result())  # re-raises a worker's exception
                if on_done is not None:
                    on_done(results[-1])
    except BaseException:
        _stop(executor, pending)  # a running pair is not waited for: its file is not written yet
        raise
    return results


def _submit(executor: Executor, scheduler: str, function: Callable[[Any], Any], argument: Any) -> Future[Any]:
    """``function(argument)`` on a worker; workers this run started (a pool, a LocalCluster)
    ignore Ctrl-C, a remote cluster's are left alone."""
    if scheduler in ("processes", "local"):
        return executor.submit(_deaf_to_ctrl_c, function, argument)
    return executor.submit(function, argument)


def _stop(executor: Executor | None, pending: Iterable[Future[Any]]) -> None:
    """Cancel ``pending`` and stop a process pool's running jobs (their results are not wanted)."""
    from concurrent.futures import ProcessPoolExecutor

    from deformap.scheduling import stop_workers

    for fut in pending:
        fut.cancel()
    if isinstance(executor, ProcessPoolExecutor):
        stop_workers(executor)


def _deaf_to_ctrl_c(function: Callable[[Any], Any], argument: Any) -> Any:
    """``function(argument)`` in a worker process, deaf to Ctrl-C: the merge's own process stops
    the run and says so in one line; a worker's traceback would only add noise."""
    import multiprocessing
    import signal

    if multiprocessing.parent_process() is not None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    return function(argument)


def _start_ceiling(executor: Executor | None, scheduler: str, sessions: list[Session], maps: list[Map],
                   links: list[Link], config: Config,
                   on_note: Callable[[str], None] | None) -> tuple[list[list[str]], Future[JointSolution]] | None:
    """With a worker free (a pool of two or more, a cluster), the ceiling's solve
    (:func:`~deformap.multisession.ate.run_ceiling_job`) submitted for the components ``links``
    make, so that it runs beside the joint solve; None otherwise (it is then solved after the
    joint solve, in this process). The caller calls it only where every map has ground truth."""
    from deformap.scheduling import InlineExecutor

    if executor is None or isinstance(executor, InlineExecutor):
        return None
    components = linked_components([m.name for m in maps], links)
    job = CeilingJob(paths=tuple(s.path for s in sessions), components=tuple(tuple(c) for c in components),
                     config=config.to_dict())
    if on_note is not None:
        on_note("ceiling: the joint solve with ground-truth loops, on a worker beside the merge's joint solve")
    return components, _submit(executor, scheduler, run_ceiling_job, job)


def _finished_ceiling(executor: Executor | None, started: tuple[list[list[str]], Future[JointSolution]] | None,
                      joint: JointSolution, on_note: Callable[[str], None] | None) -> JointSolution | None:
    """The ceiling solved beside the joint solve, if it was solved for the components the joint
    solve ended with (the never-worse check can split one by dropping a link) and its worker
    returned it; else None (the caller solves it in this process)."""
    from deformap.scheduling import wait_first

    if started is None:
        return None
    components, future = started
    if components != joint.components:
        _stop(executor, [future])
        if on_note is not None:
            on_note("ceiling: the never-worse check changed the components; solving it again for them")
        return None
    try:
        wait_first({future})  # Ctrl-C is raised within a poll, not after the ceiling's solve
        return future.result()
    except Exception as exc:  # noqa: BLE001 - the worker's loss must not lose the merge: solve it here
        if on_note is not None:
            on_note(f"ceiling: its worker failed ({type(exc).__name__}: {exc}); solving it here")
        return None


def _links(results: list[dict[str, Any]]) -> list[Link]:
    return [Link(query=r["query"], reference=r["reference"],
                 loops=np.asarray(r["loops"], dtype=np.int64).reshape(-1, 2),
                 transform=np.asarray(r["transform"], dtype=np.float64))
            for r in results if r["accepted"]]


class MergeInterrupted(KeyboardInterrupt):
    """A merge stopped by Ctrl-C while its pairs ran or after them (``stage``: the joint solve and
    its files); the message is the one line the CLI prints: how many pair files are kept and how
    to resume (a resumed merge recomputes none of them)."""

    def __init__(self, out_dir: Path, kept: int, computed: int, command: str, stage: str | None = None) -> None:
        self.kept, self.computed, self.stage = kept, computed, stage
        during = f"during the {stage}; " if stage else ""
        super().__init__(f"{during}{kept} finished pair file(s) kept in {Path(out_dir) / 'pairs'} ({computed} "
                         f"computed in this run); resume with `{command} --resume`")


def _selected_jobs(jobs: list[PairJob], selection: FleetSelection) -> list[PairJob]:
    """The jobs of the selected pairs (both directions) and every self pair, in plan order."""
    chosen = {frozenset(p) for p in selection.selected}
    return [j for j in jobs if j.is_self or frozenset((j.query.name, j.reference.name)) in chosen]


def _workers_used(scheduler: str, workers: int | None) -> int | None:
    """Worker processes the pair jobs ran on: the pool's size, or the remote cluster's workers."""
    import os

    if scheduler in ("processes", "local"):
        return workers or os.cpu_count() or 1
    try:
        from distributed import Client

        with Client(scheduler, timeout="5s") as client:
            return len(client.scheduler_info().get("workers", {}))
    except Exception:  # noqa: BLE001 - a record only; the merge itself has succeeded
        return None


def _loop_decisions(names: list[str], joint: JointSolution) -> dict[str, Any]:
    """Every candidate loop of the final joint graph and what the joint solve decided about it."""
    rows = [[names[int(a)], int(i), names[int(b)], int(j), bool(k), round(float(c), 3)]
            for (a, i, b, j), k, c in zip(joint.loops.tolist(), joint.inlier.tolist(),
                                           (joint.loop_chi2 if len(joint.loop_chi2) else np.zeros(len(joint.loops))).tolist())]
    return {"columns": ["query", "query_pose", "reference", "reference_pose", "kept", "chi2"], "rows": rows}


def _pair_records(results: list[dict[str, Any]], names: list[str], solved: NeverWorseResult,
                  maps: list[Map], config: Config) -> list[dict[str, Any]]:
    index = {n: k for k, n in enumerate(names)}
    joint = solved.joint
    dropped = {(d["query"], d["reference"]): d for d in solved.dropped}
    stretches_dropped: dict[tuple[str, str], int] = {}
    for c in solved.stretches:
        if not c.kept:
            stretches_dropped[(c.query, c.reference)] = stretches_dropped.get((c.query, c.reference), 0) + 1
    by_name = {m.name: m for m in maps}
    out = []
    for r in results:
        q, ref = r["query"], r["reference"]
        mine = (joint.loops[:, 0] == index[q]) & (joint.loops[:, 2] == index[ref]) if len(joint.loops) else np.zeros(0, bool)
        record = {k: r.get(k) for k in ("query", "reference", "accepted", "confidence", "score", "seconds",
                                         "cpu_seconds", "reason", "candidate_loops", "consistent_loops",
                                         "overlap_m", "ground_truth")}
        record |= {"joint_loops": int(mine.sum()), "joint_kept": int(joint.inlier[mine].sum()) if mine.size else 0,
                   "joint_dropped": int((~joint.inlier[mine]).sum()) if mine.size else 0,
                   "never_worse": dropped[(q, ref)]["reason"] if (q, ref) in dropped else None,
                   "stretches_dropped": stretches_dropped.get((q, ref), 0)}
        if record["ground_truth"] is not None and q != ref:
            record["ground_truth"] = dict(record["ground_truth"]) | {
                "shared_m": [shared_street_m(by_name[q], by_name[ref], config.match_radius_m),
                             shared_street_m(by_name[ref], by_name[q], config.match_radius_m)]}
        out.append(record)
    return out


def merge(map_paths: Sequence[str | Path], out_dir: str | Path, method: str | None = None,
          config: Config | None = None, scheduler: str = "processes", workers: int | None = None,
          resume: bool = False, seed: int = 0, plots: bool = True, all_pairs: bool = False,
          fleet: FleetIndexParams | None = None, never_worse: NeverWorseParams | None = None,
          on_start: Callable[[int, int], None] | None = None,
          on_done: Callable[[dict[str, Any]], None] | None = None,
          on_note: Callable[[str], None] | None = None) -> MergeSummary:
    """Merge the sessions in ``map_paths`` into one map under ``out_dir`` (module docstring).

    Args:
        method: a registered matching method (default :func:`default_method`).
        config: the parameters (default :func:`default_config`); recorded in every pair file and merge.json.
        scheduler, workers: where the pair jobs run (:func:`deformap.scheduling.open_executor`).
        resume: keep pair files of an earlier run with the same key; compute only the others.
        seed: recorded in merge.json (the pipeline itself draws no random numbers; the fleet
            index's PCA draws from ``fleet.seed``).
        all_pairs: match every ordered pair; default: the pairs the fleet index selects
            (:mod:`~deformap.multisession.fleet_index`, parameters ``fleet``).
        never_worse: the joint solve's link check (:mod:`~deformap.multisession.never_worse`).
        on_start: called with (pairs to compute, pairs kept); on_done with each computed pair's
            result as it finishes; on_note with one line per stage (index, joint solve, ATE).

    Raises:
        MergeInterrupted: Ctrl-C while the pairs ran or during the joint solve and its files
            (finished pair files stay on disk; ``stage`` says which).
    """
    started = time.perf_counter()
    config = config or default_config()
    method = method or default_method()
    fleet = fleet or FleetIndexParams()
    never_worse = never_worse or NeverWorseParams()
    _check_method(method)
    out = Path(out_dir)
    maps, sessions = load_sessions(map_paths)
    names = [s.name for s in sessions]
    jobs = plan_pairs(sessions, method, config.to_dict(), out)
    all_jobs = len(jobs)
    selection = None
    if not all_pairs:
        if on_note is not None:
            on_note(f"fleet index: choosing the pairs worth matching among {len(maps)} sessions")
        selection = select_pairs(maps, fleet)
        jobs = _selected_jobs(jobs, selection)
        if on_note is not None:
            on_note(f"fleet index: {len(selection.selected)} pair(s) of sessions selected ({len(jobs)} of "
                    f"{all_jobs} pair jobs, {selection.backend}, {selection.seconds:.1f} s)")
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
    # merge.json is written last and vouches for the files beside it: an earlier run's goes as
    # soon as this one starts to change them (an interrupted or failed merge leaves none).
    (out / MERGE_JSON).unlink(missing_ok=True)
    if on_start is not None:
        on_start(len(todo), len(kept))
    finished: list[dict[str, Any]] = []

    def done(result: dict[str, Any]) -> None:
        finished.append(result)
        if on_done is not None:
            on_done(result)

    command = "deformap merge " + " ".join(str(p) for p in map_paths) + f" -o {out}" + (" --all-pairs" if all_pairs else "")
    from deformap.scheduling import open_executor

    with contextlib.ExitStack() as workers_open:
        # The pool serves the pair jobs and, with ground truth, the ceiling's solve beside the
        # joint solve (one job more); it is closed once both are done.
        truth = all(m.ground_truth is not None for m in maps)
        executor = None
        if todo or truth:
            executor = workers_open.enter_context(open_executor(scheduler, workers, on_note, jobs=len(todo) + int(truth),
                                                                      beside=truth))
        try:
            if todo:
                _run_jobs(todo, executor, scheduler, done)
        except KeyboardInterrupt:
            raise MergeInterrupted(out, len(kept) + len(finished), len(finished), command) from None
        computed = {f"{r['query']}->{r['reference']}": r for r in finished}
        summary.computed = [job.label for job in todo]
        results = [kept.get(job.label) or computed[job.label] for job in jobs]
        ceiling_started = None
        try:
            # The joint graph takes the matcher's loop model (merge_config); the pair keys and merge.json
            # record the config as given.
            joint_config = merge_config(config)
            links = _links(results)
            if truth:
                ceiling_started = _start_ceiling(executor, scheduler, sessions, maps, links, joint_config, on_note)
            solved = solve_never_worse(maps, links, joint_config, never_worse, on_note=on_note)
            joint = solved.joint
            rounds = solved.rounds
            if on_note is not None:
                on_note("writing the merged map")
            write_merged_npz(out / "merged.npz", maps, joint.poses)
            write_trajectories(out / "trajectories", maps, joint.poses)
            write_merged_g2o(out / "merged.g2o", maps, joint.poses, joint.offsets, joint.loops[joint.inlier], joint_config)
            ceiling = _finished_ceiling(executor, ceiling_started, joint, on_note)
            workers_open.close()
            ate, ceiling_s = like_for_like_ate(maps, joint, joint_config, on_note=on_note, ceiling=ceiling)
            component_of = {n: k for k, comp in enumerate(joint.components) for n in comp}
            payload: dict[str, Any] = {
                "sessions": [{"name": s.name, "file": s.path, "poses": s.poses, "component": component_of[s.name]}
                             for s in sessions],
                "pairs": _pair_records(results, names, solved, maps, config),
                "accepted_pairs": [[r["query"], r["reference"]] for r in results if r["accepted"]],
                "pairs_selected": None if selection is None else selection.to_dict(),
                "joint": {"loops": int(len(joint.loops)), "inliers": int(joint.inlier.sum()),
                          "components": joint.components, "seconds": round(joint.seconds, 3),
                          "iterations": joint.iterations, "rounds": rounds,
                          "never_worse": {"params": never_worse.to_dict(), "triggered": solved.triggered,
                                          "dropped_links": solved.dropped,
                                          "links": [c.to_dict() for c in solved.final_checks],
                                          "stretches": [c.to_dict() for c in solved.stretches],
                                          "stretches_dropped": sum(not c.kept for c in solved.stretches)},
                          "loop_decisions": _loop_decisions(names, joint)},
                "ate_m": ate,
                "ceiling_seconds": round(ceiling_s, 3),
                "method": method,
                "scheduler": scheduler,
                "workers": _workers_used(scheduler, workers),
                "all_pairs": all_pairs,
                "pair_jobs_all": all_jobs,
                "pairs_computed": len(summary.computed),
                "pairs_kept": len(summary.kept),
                "seconds": round(time.perf_counter() - started, 3),
                "config": config.to_dict(),
                "seed": seed,
            }
            if plots:
                from deformap.plotting.merge import plot_merged_sessions, plot_session_graph

                if on_note is not None:
                    on_note("drawing merged.png and session_graph.png")
                plot_merged_sessions(joint.poses, out / "merged.png", components=joint.components)
                plot_session_graph(names, payload["pairs"], out / "session_graph.png")
            write_json(out / MERGE_JSON, payload)
        except KeyboardInterrupt:
            # Every pair file is on disk: a resumed merge goes straight to the joint solve (gtsam's
            # solves are C++; Ctrl-C takes effect when the one running returns).
            if ceiling_started is not None:
                _stop(executor, [ceiling_started[1]])
            raise MergeInterrupted(out, len(jobs), len(finished), command, stage="joint solve and its files") from None
        except BaseException:
            if ceiling_started is not None:
                _stop(executor, [ceiling_started[1]])
            raise
    summary.payload = payload
    return summary
