"""Wall time, peak memory and accuracy of ``deformap merge`` on synthetic worlds of N sessions.

    PYTHONPATH=src python benchmarks/merge.py --sessions 4 8 --workers 1 2 --out out/bench_merge \
        --json out/bench_merge/merge.json

For each N it writes the world of ``deformap world --sessions N --seed S`` once, then runs one
merge per worker count in a fresh folder, each in its own process (``python -m deformap merge``)
so that peak memory is that run's own: the largest resident set of the merge process and of any
worker it started (``getrusage`` of the waited-for children). Reported per run: wall time,
pairs, pairs per second over the pair phase (wall time less the joint solve), the joint solve's
seconds, accepted pairs, the acceptance test against the ground truth (pairs of sessions that
share no street in the world's routes, and how many of them were accepted; accepted pairs whose
loops are mostly false), and every session's ATE before (dead reckoning, its own SE(2) fit) and
after the merge (one SE(2) fit of the whole merged map). It prints a table and writes JSON.

    PYTHONPATH=src python benchmarks/merge.py --compare-methods naive robust pcm --sessions 4 \
        --out out/bench_merge --json out/bench_merge/methods.json

``--compare-methods`` runs instead the pair jobs of every ordered pair of distinct sessions of
the first N with each named method (in this process, one after the other) and reports per
method the pairs accepted, how many of their loops are true in ground truth, and the seconds
per pair: the measurement behind the merge's default method.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np


def build(n: int, seed: int, descriptor_dim: int, folder: Path) -> dict[str, tuple]:
    """Write the N-session world; return each session's streets (for the no-shared-street check)."""
    from deformap.synthetic.routes import ExtraRouteParams
    from deformap.synthetic.world import WorldConfig, build_world, write_world

    base = WorldConfig()
    config = base.replace(appearance=dataclasses.replace(base.appearance, descriptor_dim=descriptor_dim),
                          extra_routes=ExtraRouteParams(count=n - len(base.routes.names)))
    world = build_world(config, seed)
    write_world(world, folder)
    return {name: route.streets for name, route in world.routes.items()}


def one_run(maps: list[Path], out: Path, workers: int, scheduler: str, method: str | None,
            config_file: Path | None) -> dict:
    """Run one merge in a child process; its wall time and peak memory (MB)."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    before, cpu_before = usage.ru_maxrss, usage.ru_utime + usage.ru_stime
    cmd = [sys.executable, "-m", "deformap", "merge", *map(str, maps), "-o", str(out), "--workers", str(workers),
           "--scheduler", scheduler, "--no-plots"]
    if method:
        cmd += ["--method", method]
    if config_file:
        cmd += ["--config", str(config_file)]
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - start
    if proc.returncode != 0:
        raise SystemExit(f"merge failed ({proc.returncode}): {proc.stderr[-2000:]}")
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    peak, cpu = usage.ru_maxrss, usage.ru_utime + usage.ru_stime - cpu_before
    # ru_maxrss of the children is the largest of any one waited-for descendant (kB on Linux);
    # it never decreases, so a run whose peak is below an earlier one's reports the earlier one.
    # CPU seconds (user + system) of the merge process and every worker it waited for.
    return {"wall_s": wall, "cpu_s": cpu, "peak_rss_mb": peak / 1024.0, "peak_is_new": peak > before}


CEILING_STEP = 5
"""Every this many poses a ground-truth loop is tried for the ceiling."""
CEILING_RADIUS_M = 5.0
CEILING_HEADING_RAD = 0.5


def ground_truth_loops(a, b, loop_travel_m: float) -> np.ndarray:
    """(k, 2) ground-truth loops from every ``CEILING_STEP``-th pose of ``a`` to the nearest pose of
    ``b`` within ``CEILING_RADIUS_M`` whose heading differs by less than ``CEILING_HEADING_RAD``
    (same-direction passes); for ``a`` itself only poses more than ``loop_travel_m`` away in travel
    (its revisits: the nearest pose of a session to its own pose is that pose)."""
    from scipy.spatial import cKDTree

    from deformap.geometry import se2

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


def ceiling_ate(maps: list[Path], config=None) -> dict[str, float]:
    """Each session's ATE after the same joint solve with ground-truth loops instead of matched
    ones (:func:`ground_truth_loops` between every pair of sessions and each session and itself).
    What the joint graph with the identity loop model can reach on this world when matching is
    perfect: the parts of a session that no same-direction pass of any session (itself included)
    comes near are corrected by nothing."""
    from deformap.geometry import se2
    from deformap.config import Config
    from deformap.io.map import read_map
    from deformap.multisession.align import merged_ate_m
    from deformap.multisession.joint import Link, solve_joint
    from deformap.trajectory_error import align_se2

    config = config or Config()
    sessions = [read_map(p) for p in maps]
    links = []
    for a in sessions:
        for b in sessions:
            loops = ground_truth_loops(a, b, config.loop_travel_m)
            if loops.shape[0] < 2:
                continue
            frame = se2.compose(se2.inverse(align_se2(b.poses, b.ground_truth)), align_se2(a.poses, a.ground_truth))
            links.append(Link(a.name, b.name, loops, frame))
    solution = solve_joint(sessions, links, config)
    truth = {m.name: m.ground_truth for m in sessions}
    out: dict[str, float] = {}
    for component in solution.components:  # one SE(2) fit per linked group, as merge.json's ATE
        out.update(merged_ate_m({n: solution.poses[n] for n in component}, {n: truth[n] for n in component}))
    return out


def judge(payload: dict, streets: dict[str, tuple]) -> dict:
    """The acceptance test against the world's ground truth."""
    from deformap.synthetic.routes import shared_streets

    cross = [p for p in payload["pairs"] if p["query"] != p["reference"]]
    apart = [p for p in cross if not any(shared_streets(streets[p["query"]], streets[p["reference"]]))]
    false_accepts = [p for p in payload["pairs"] if p["accepted"] and p["ground_truth"]
                     and p["ground_truth"]["true_loops"] < 0.5 * max(p["ground_truth"]["loops"], 1)]
    return {
        "cross_pairs": len(cross),
        "cross_accepted": sum(p["accepted"] for p in cross),
        "pairs_sharing_no_street": len(apart),
        "of_them_accepted": sum(p["accepted"] for p in apart),
        "of_them_in_joint_graph": sum(bool(p.get("joint_loops")) for p in apart),
        "accepted_with_mostly_false_loops": [[p["query"], p["reference"]] for p in false_accepts],
        "self_accepted": sum(p["accepted"] for p in payload["pairs"] if p["query"] == p["reference"]),
    }


def compare_methods(args: argparse.Namespace) -> int:
    """Pair jobs of every ordered cross pair with each method (see the module docstring)."""
    from deformap.atomic import write_json
    from deformap.config import Config
    from deformap.multisession.pairjob import compute_pair
    from deformap.multisession.plan import PairJob, Session, file_digest

    n = args.sessions[0]
    if args.small_world:  # the tests' 500 m campus (deformap.testing.sessions): seconds per pair
        from deformap.testing.sessions import small_world
        from deformap.synthetic.world import write_world

        world_dir = args.out / f"small{n}"
        world = small_world(n, args.seed)
        write_world(world, world_dir)
        streets = {name: route.streets for name, route in world.routes.items()}
    else:
        world_dir = args.out / f"world{n}"
        streets = build(n, args.seed, args.descriptor_dim, world_dir)
    from deformap.multisession.run import default_config

    config = default_config() if args.config is None else Config.from_dict(json.loads(args.config.read_text()))
    sessions = [Session(s, str(world_dir / f"{s}.npz"), file_digest(world_dir / f"{s}.npz"), 0) for s in streets]
    rows = []
    for method in args.compare_methods:
        results = [compute_pair(PairJob(q, r, method, config.to_dict(), "-"))
                   for q in sessions for r in sessions if q.name != r.name]
        accepted = [r for r in results if r["accepted"]]
        loops = sum(len(r["loops"]) for r in accepted)
        true = sum(r["ground_truth"]["true_loops"] for r in accepted)
        row = {"method": method, "pairs": len(results), "accepted": len(accepted), "loops": loops,
               "true_loops": true, "seconds_per_pair": float(np.mean([r["seconds"] for r in results])),
               "method_seconds_per_pair": float(np.mean([r["seconds_parts"]["method"] for r in results])),
               "accepted_pairs": [[r["query"], r["reference"]] for r in accepted]}
        rows.append(row)
        print(f"{method}: accepted {len(accepted)}/{len(results)}, loops {loops} ({true} true), "
              f"{row['seconds_per_pair']:.1f} s per pair ({row['method_seconds_per_pair']:.1f} s in the method)",
              flush=True)
    print()
    print("| method | accepted pairs | loops (true) | s per pair | s in the method per pair |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['method']} | {r['accepted']} of {r['pairs']} | {r['loops']} ({r['true_loops']}) | "
              f"{r['seconds_per_pair']:.1f} | {r['method_seconds_per_pair']:.1f} |")
    if args.json:
        write_json(args.json, {"seed": args.seed, "sessions": n, "config": config.to_dict(), "methods": rows})
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sessions", type=int, nargs="+", default=[4, 8])
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--descriptor-dim", type=int, default=4096)
    parser.add_argument("--scheduler", default="processes", help="processes or local (a Dask LocalCluster)")
    parser.add_argument("--method", default=None)
    parser.add_argument("--config", type=Path, default=None, help="JSON config for every merge")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--compare-methods", nargs="+", default=None)
    parser.add_argument("--small-world", action="store_true", help="--compare-methods on the tests' small campus")
    parser.add_argument("--ceiling-only", action="store_true", help="only the ATE with ground-truth loops per N")
    args = parser.parse_args(argv)
    if args.compare_methods:
        return compare_methods(args)

    from deformap.atomic import write_json

    rows = []
    for n in args.sessions:
        world_dir = args.out / f"world{n}"
        streets = build(n, args.seed, args.descriptor_dim, world_dir)
        maps = [world_dir / f"{name}.npz" for name in streets]
        ceiling = ceiling_ate(maps)
        print(f"N={n}: ATE with ground-truth loops (ceiling) " + ", ".join(f"{k} {v:.1f}" for k, v in ceiling.items())
              + f"; mean {np.mean(list(ceiling.values())):.1f} m", flush=True)
        if args.ceiling_only:
            continue
        for w in args.workers:
            out = args.out / f"merge{n}_w{w}"
            run = one_run(maps, out, w, args.scheduler, args.method, args.config)
            payload = json.loads((out / "merge.json").read_text())
            pair_phase = max(payload["seconds"] - payload["joint"]["seconds"], 1e-9)
            ate = payload["ate_m"]
            row = {
                "sessions": n, "workers": w, "scheduler": args.scheduler, "method": payload["method"],
                **run, "pairs": len(payload["pairs"]), "pairs_per_s": len(payload["pairs"]) / pair_phase,
                "joint_s": payload["joint"]["seconds"], "accepted_pairs": len(payload["accepted_pairs"]),
                "components": payload["joint"]["components"], **judge(payload, streets), "ate_m": ate,
                "ate_before_mean": float(np.mean([v["before"] for v in ate.values()])),
                "ate_after_mean": float(np.mean([v["after"] for v in ate.values()])),
                "ate_ratio_min": float(min(v["before"] / max(v["after"], 1e-9) for v in ate.values())),
                "ate_ceiling": ceiling, "ate_ceiling_mean": float(np.mean(list(ceiling.values()))),
            }
            rows.append(row)
            print(f"N={n} workers={w}: {run['wall_s']:.0f} s, peak {run['peak_rss_mb']:.0f} MB, "
                  f"{row['pairs_per_s']:.3f} pairs/s, accepted {row['accepted_pairs']}/{row['pairs']}, "
                  f"no-street pairs accepted {row['of_them_accepted']}/{row['pairs_sharing_no_street']}, "
                  f"ATE mean {row['ate_before_mean']:.1f} -> {row['ate_after_mean']:.1f} m", flush=True)
    print()
    print("| sessions | workers | wall (s) | CPU (s) | peak RSS (MB) | pairs | pairs/s | joint (s) | accepted | "
          "no-street pairs accepted | ATE before mean (m) | ATE after mean (m) | min before/after |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['sessions']} | {r['workers']} | {r['wall_s']:.0f} | {r['cpu_s']:.0f} | {r['peak_rss_mb']:.0f} | {r['pairs']} | "
              f"{r['pairs_per_s']:.3f} | {r['joint_s']:.0f} | {r['accepted_pairs']} | "
              f"{r['of_them_accepted']} of {r['pairs_sharing_no_street']} | {r['ate_before_mean']:.1f} | "
              f"{r['ate_after_mean']:.1f} | {r['ate_ratio_min']:.2f} |")
    print()
    for r in rows:
        print(f"N={r['sessions']} workers={r['workers']}: " + ", ".join(
            f"{s} {v['before']:.1f}->{v['after']:.1f} (ceiling {r['ate_ceiling'][s]:.1f})" for s, v in r["ate_m"].items()))
    if args.json:
        write_json(args.json, {"seed": args.seed, "descriptor_dim": args.descriptor_dim, "runs": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
