"""Retrieval statistics that calibrate the appearance simulation (docs/design.md, "Benchmark").

For a (query, reference) pair with ground truth:

- **seed precision**: each query image keeps its ``per_query`` (N_r = 10) nearest reference
  images; of all those pairs the ``seeds`` (K = 10) with the smallest L2 distance are the seeds;
  the share of them whose two ground-truth positions are closer than ``radius_m`` (D = 10 m);
- **recall@1**: over the query images that have a reference pose within ``radius_m`` in ground
  truth, the share whose single nearest reference image is within ``radius_m``.

:func:`benchmark_task_report` is the calibration measure: it takes the synthetic benchmark's own
task pairs (planned by :func:`deformap.experiment.build.plan_pairs`, as ``deformap bench --build
--data synthetic`` does) and runs the pipeline's own hash-path retrieval on each, beside exact L2
for reference, because that is the retrieval on the tasks the benchmark scores.
``python -m deformap.experiment.calibration --tasks --seed 0 1 2 3`` prints the table quoted in
:mod:`deformap.synthetic.appearance` and docs/world.md.

:func:`calibration_report`, the earlier measure, runs exact L2 on every ordered cross-season pair
of a world's full sessions and on query windows of a few hundred metres against each full
reference session (``python -m deformap.experiment.calibration --seed 0``). It read seed precision
lower than the tasks do (likely because a full session holds many more look-alikes than a 400 m piece).

Only retrieval is measured here, never the result of a matching method.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from deformap.maps import Map


def nearest_references(query: NDArray[np.float32], reference: NDArray[np.float32], k: int
                       ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """Exact k nearest reference descriptors of every query descriptor by L2.

    Returns (Q, k) reference indices and their L2 distances, nearest first.
    """
    k = min(k, reference.shape[0])
    ref = reference.astype(np.float32)
    ref_sq = (ref.astype(np.float64) ** 2).sum(axis=1)
    idx = np.empty((query.shape[0], k), dtype=np.int64)
    dist = np.empty((query.shape[0], k))
    for start in range(0, query.shape[0], 1024):
        q = query[start : start + 1024].astype(np.float32)
        d2 = (q.astype(np.float64) ** 2).sum(axis=1)[:, None] + ref_sq[None, :] - 2.0 * (q @ ref.T)
        part = np.argpartition(d2, k - 1, axis=1)[:, :k]
        vals = np.take_along_axis(d2, part, axis=1)
        order = np.argsort(vals, axis=1)
        idx[start : start + len(q)] = np.take_along_axis(part, order, axis=1)
        dist[start : start + len(q)] = np.sqrt(np.maximum(np.take_along_axis(vals, order, axis=1), 0.0))
    return idx, dist


@dataclass(frozen=True)
class RetrievalStats:
    """Retrieval statistics of one (query, reference) pair (see the module docstring)."""

    queries: int
    queries_with_counterpart: int
    seed_precision: float
    recall_at_1: float | None

    def to_dict(self) -> dict[str, Any]:
        return {"queries": self.queries, "queries_with_counterpart": self.queries_with_counterpart,
                "seed_precision": self.seed_precision, "recall_at_1": self.recall_at_1}


def _statistics(qxy: NDArray[np.float64], rxy: NDArray[np.float64], idx: NDArray[np.int64],
                dist: NDArray[np.float64], seeds: int, radius_m: float) -> RetrievalStats:
    flat = np.argsort(dist, axis=None, kind="stable")[:seeds]
    qi, col = np.unravel_index(flat, dist.shape)
    seed_err = np.linalg.norm(qxy[qi] - rxy[idx[qi, col]], axis=1)
    nearest_gt, _ = cKDTree(rxy).query(qxy, k=1)
    has = nearest_gt < radius_m
    top1_err = np.linalg.norm(qxy - rxy[idx[:, 0]], axis=1)
    recall = float((top1_err[has] < radius_m).mean()) if has.any() else None
    return RetrievalStats(queries=len(qxy), queries_with_counterpart=int(has.sum()),
                          seed_precision=float((seed_err < radius_m).mean()), recall_at_1=recall)


def retrieval_statistics(query: Map, reference: Map, per_query: int = 10, seeds: int = 10,
                         radius_m: float = 10.0) -> RetrievalStats:
    """Seed precision and recall@1 of brute-force L2 retrieval between two maps with ground truth."""
    if query.ground_truth is None or reference.ground_truth is None:
        raise ValueError("retrieval statistics need ground truth on both maps")
    idx, dist = nearest_references(query.descriptors, reference.descriptors, per_query)
    return _statistics(query.ground_truth[:, :2], reference.ground_truth[:, :2], idx, dist, seeds, radius_m)


def _mean(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


def calibration_report(sessions: dict[str, Map], window_m: float = 300.0, stride_m: float = 150.0,
                       min_overlap: float = 0.3, radius_m: float = 10.0, per_query: int = 10,
                       seeds: int = 10) -> dict[str, Any]:
    """Retrieval statistics over every ordered cross-season pair of ``sessions``.

    ``full``: each full query session against each full reference session. ``windows``: query
    windows of ``window_m`` metres (every ``stride_m``) against each full reference session,
    kept where at least ``min_overlap`` of the window's poses have a reference pose within
    ``radius_m`` in ground truth (like benchmark tasks, which need view overlap).
    """
    names = list(sessions)
    full: dict[str, dict[str, Any]] = {}
    windows: dict[str, dict[str, Any]] = {}
    for qn in names:
        for rn in names:
            if qn == rn:
                continue
            q, r = sessions[qn], sessions[rn]
            if q.ground_truth is None or r.ground_truth is None:
                raise ValueError("retrieval statistics need ground truth on both maps")
            qxy, rxy = q.ground_truth[:, :2], r.ground_truth[:, :2]
            # A window's nearest references are rows of the full query's: search once per pair.
            idx, dist = nearest_references(q.descriptors, r.descriptors, per_query)
            full[f"{qn}->{rn}"] = _statistics(qxy, rxy, idx, dist, seeds, radius_m).to_dict()
            spacing = q.length_m() / max(len(q) - 1, 1)
            size, step = int(round(window_m / spacing)), int(round(stride_m / spacing))
            prec, rec = [], []
            for start in range(0, len(q) - size + 1, step):
                rows = slice(start, start + size)
                stats = _statistics(qxy[rows], rxy, idx[rows], dist[rows], seeds, radius_m)
                if stats.queries_with_counterpart < min_overlap * size:
                    continue
                prec.append(stats.seed_precision)
                if stats.recall_at_1 is not None:
                    rec.append(stats.recall_at_1)
            windows[f"{qn}->{rn}"] = {"windows": len(prec), "seed_precision": _mean(prec), "recall_at_1": _mean(rec)}
    full_p = [v["seed_precision"] for v in full.values()]
    full_r = [v["recall_at_1"] for v in full.values() if v["recall_at_1"] is not None]
    win_p = [v["seed_precision"] for v in windows.values() if v["seed_precision"] is not None]
    win_r = [v["recall_at_1"] for v in windows.values() if v["recall_at_1"] is not None]
    n_win = sum(v["windows"] for v in windows.values())
    # Window means weighted by window count so every window counts once.
    win_p_all = sum((v["seed_precision"] or 0.0) * v["windows"] for v in windows.values()) / max(n_win, 1)
    win_r_all = sum((v["recall_at_1"] or 0.0) * v["windows"] for v in windows.values()) / max(n_win, 1)
    return {
        "window_m": window_m,
        "stride_m": stride_m,
        "min_overlap": min_overlap,
        "radius_m": radius_m,
        "full": full,
        "windows": windows,
        "summary": {
            "full_seed_precision": _mean(full_p),
            "full_recall_at_1": _mean(full_r),
            "window_seed_precision": win_p_all if n_win else None,
            "window_recall_at_1": win_r_all if n_win else None,
            "windows": n_win,
            "pairs_with_windows": len(win_p),
            "pair_mean_window_recall_at_1": _mean(win_r),
        },
    }


def world_sessions(world_config: Any, seed: int) -> list[Any]:
    """The benchmark's sessions of the synthetic world built with ``world_config`` and ``seed``.

    The same conversion as :func:`deformap.experiment.sessions.synthetic_sessions` (which uses the
    default world config), so an appearance setting can be measured before it becomes the default.
    """
    from deformap.experiment.sessions import Session
    from deformap.synthetic.world import build_world

    world = build_world(world_config, seed)
    return [Session(name=name, ground_truth=m.ground_truth, season=int(m.metadata.get("season", k)),
                    descriptors=m.descriptors)
            for k, (name, m) in enumerate(sorted(world.sessions.items()))]


def benchmark_task_report(sessions: list[Any], config: Any = None, params: Any = None,
                          every: int = 1) -> dict[str, Any]:
    """Retrieval statistics on the benchmark's own task pairs with the pipeline's own retrieval.

    The pairs are those ``deformap bench --build`` writes (:func:`deformap.experiment.build.plan_pairs`
    on the down-sampled sessions, in its order), the uncertain scenario only (retrieval reads only
    the descriptors, which both scenarios share). Per pair: the hash-path retrieval
    (:func:`deformap.retrieval.retrieve_descriptors`, what :func:`deformap.retrieval.retrieve`
    runs on two maps, with ``config``; default :class:`~deformap.config.Config`) gives the seed
    precision; exact L2 gives the brute-force seed precision and recall@1 (nearest reference image
    within D, over the query images with a reference pose within D). ``every`` keeps every n-th pair.
    """
    # Upper layers imported here only: the measurement is of the benchmark, the model stays below it.
    from deformap.experiment.build import BuildParams, plan_pairs
    from deformap.experiment.sessions import downsample_session
    from deformap.config import Config
    from deformap.retrieval.index import retrieve_descriptors

    config = config or Config()
    params = params or BuildParams()
    radius = config.match_radius_m
    sessions = [downsample_session(s, config.pose_spacing_m) for s in sessions]
    by_name = {s.name: s for s in sessions}
    planned, _ = plan_pairs(sessions, config, params)
    hash_p, brute_p, recall = [], [], []
    for p in planned[::every]:
        qs, rs = by_name[p.query_session], by_name[p.reference_session]
        (q0, q1), (r0, r1) = p.query_range, p.reference_range
        qd, rd = qs.descriptors[q0:q1], rs.descriptors[r0:r1]
        qxy, rxy = qs.ground_truth[q0:q1, :2], rs.ground_truth[r0:r1, :2]
        seeds = retrieve_descriptors(qd, rd, config.replace(retrieval="paper")).seeds
        hash_p.append(float((np.linalg.norm(qxy[seeds[:, 0]] - rxy[seeds[:, 1]], axis=1) < radius).mean())
                      if len(seeds) else 0.0)
        idx, dist = nearest_references(qd, rd, config.retrieval.per_query)
        stats = _statistics(qxy, rxy, idx, dist, config.retrieval.seeds, radius)
        brute_p.append(stats.seed_precision)
        if stats.recall_at_1 is not None:
            recall.append(stats.recall_at_1)
    return {"tasks": len(hash_p), "pairs_planned": len(planned), "every": every,
            "hash_seed_precision": _mean(hash_p), "brute_force_seed_precision": _mean(brute_p),
            "recall_at_1": _mean(recall)}


def format_report(report: dict[str, Any]) -> str:
    """The report as a Markdown table (per ordered pair, then the means)."""
    lines = ["| pair | full: seed precision | full: recall@1 | windows | windows: seed precision | windows: recall@1 |",
             "|---|---|---|---|---|---|"]

    def f(x: float | None) -> str:
        return "-" if x is None else f"{x:.2f}"

    for pair, st in report["full"].items():
        w = report["windows"][pair]
        lines.append(f"| {pair} | {f(st['seed_precision'])} | {f(st['recall_at_1'])} | {w['windows']} | "
                     f"{f(w['seed_precision'])} | {f(w['recall_at_1'])} |")
    s = report["summary"]
    lines.append(f"| **mean** | {f(s['full_seed_precision'])} | {f(s['full_recall_at_1'])} | {s['windows']} | "
                 f"{f(s['window_seed_precision'])} | {f(s['window_recall_at_1'])} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """Build the world for one or more seeds and print the calibration table."""
    from deformap.synthetic.world import WorldConfig, build_world

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seed", type=int, nargs="+", default=[0], help="world seeds (default 0)")
    parser.add_argument("--descriptor-dim", type=int, default=4096, help="descriptor length (default 4096)")
    parser.add_argument("--window-m", type=float, default=300.0, help="query window length, metres (default 300)")
    parser.add_argument("--tasks", action="store_true",
                        help="measure on the synthetic benchmark's task pairs with the hash-path retrieval")
    parser.add_argument("--every", type=int, default=1, help="with --tasks: keep every n-th task pair (default 1)")
    args = parser.parse_args(argv)
    import dataclasses
    import time

    config = WorldConfig()
    config = config.replace(appearance=dataclasses.replace(config.appearance, descriptor_dim=args.descriptor_dim))
    if args.tasks:
        print("| world seed | tasks | seed precision (hash) | seed precision (brute force) | recall@1 | time (s) |")
        print("|---|---|---|---|---|---|")
        means = []
        for seed in args.seed:
            start = time.perf_counter()
            rep = benchmark_task_report(world_sessions(config, seed), every=args.every)
            row = (rep["hash_seed_precision"], rep["brute_force_seed_precision"], rep["recall_at_1"])
            means.append(row)
            print(f"| {seed} | {rep['tasks']} of {rep['pairs_planned']} | {row[0]:.2f} | {row[1]:.2f} | {row[2]:.2f} | "
                  f"{time.perf_counter() - start:.0f} |", flush=True)
        if len(means) > 1:
            m = np.mean(np.array(means, dtype=float), axis=0)
            print(f"| **mean** | | {m[0]:.2f} | {m[1]:.2f} | {m[2]:.2f} | |")
        return
    rows = []
    for seed in args.seed:
        world = build_world(config, seed)
        report = calibration_report(world.sessions, window_m=args.window_m)
        s = report["summary"]
        rows.append((s["full_seed_precision"], s["full_recall_at_1"], s["window_seed_precision"],
                     s["window_recall_at_1"], s["windows"]))
        if seed == args.seed[0]:
            print(f"seed {seed}, descriptor_dim {args.descriptor_dim}")
            print(format_report(report))
            print()
    print("| seed | full: seed precision | full: recall@1 | windows | windows: seed precision | windows: recall@1 |")
    print("|---|---|---|---|---|---|")
    for seed, (fp, fr, wp, wr, n) in zip(args.seed, rows):
        print(f"| {seed} | {fp:.2f} | {fr:.2f} | {n} | {wp:.2f} | {wr:.2f} |")
    if len(rows) > 1:
        m = np.mean(np.array(rows, dtype=float), axis=0)
        print(f"| **mean** | {m[0]:.2f} | {m[1]:.2f} | {m[4]:.0f} | {m[2]:.2f} | {m[3]:.2f} |")

if __name__ == "__main__":
    main()
