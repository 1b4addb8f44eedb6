"""Wall time, peak memory and accuracy of ``deformap merge`` on synthetic worlds of N sessions.

    PYTHONPATH=src python benchmarks/merge.py --sessions 4 8 --workers 1 2 --out out/bench_merge \
        --json out/bench_merge/merge.json

For each N it writes the world of ``deformap world --sessions N --seed S`` once, then runs one
merge per worker count in a fresh folder, each in its own process (``python -m deformap merge``)
so that peak memory is that run's own: the largest resident set of the merge process and of any
worker it started (``getrusage`` of the waited-for children). Reported per run: wall time and
CPU seconds, pair jobs (of the N squared that ``--all-pairs`` runs), pairs per second over the
pair phase, the joint solve's and the ceiling's seconds, accepted pairs, the acceptance test
against the ground truth (pairs of sessions that share no street in the world's routes, and how
many of them were accepted; accepted pairs whose loops are mostly false), the links and
stretches the never-worse checks dropped (and the stretches tested), and every session's like-for-like ATE from ``merge.json``
(:mod:`deformap.multisession.ate`: dead reckoning, after and ceiling aligned alone, after aligned
per component) with their means over the linked sessions, and beside them the ceiling over
shared streets (``ceiling_streets``: the same solver given only the ground-truth loop stretches
of at least 100 m, what the verdict can accept; computed here after the merge, outside its wall
time), and the sessions made worse by more than 1 m than their dead reckoning and than both it
and their ceiling (:func:`worse_sessions`). It prints a table and writes JSON.

    PYTHONPATH=src python benchmarks/merge.py --index-only --sessions 32 --out out/bench_merge

``--index-only`` runs only the fleet index and compares its selection with the pairs that share
at least 200 m of street in both directions in ground truth (what an all-pairs merge would be
judged against, at a fraction of its cost), with the pair jobs with and without the index.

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
            config_file: Path | None, all_pairs: bool = False) -> dict:
    """Run one merge in a child process; its wall time and peak memory (MB)."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    before, cpu_before = usage.ru_maxrss, usage.ru_utime + usage.ru_stime
    cmd = [sys.executable, "-m", "deformap", "merge", *map(str, maps), "-o", str(out), "--workers", str(workers),
           "--scheduler", scheduler, "--no-plots"]
    if method:
        cmd += ["--method", method]
    if config_file:
        cmd += ["--config", str(config_file)]
    if all_pairs:
        cmd += ["--all-pairs"]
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


def index_vs_truth(maps: list[Path]) -> dict:
    """The fleet index's selection against the ground truth: the pairs of sessions sharing at
    least 200 m of street in both directions (SPEC section 11's sense: within D, facing the same
    way within 45 degrees), how many the index selects, and the pair jobs with and without it."""
    import itertools

    from deformap.io.map import read_map
    from deformap.multisession.ate import shared_street_m
    from deformap.multisession.fleet_index import select_pairs
    from deformap.multisession.run import default_config

    radius = default_config().match_radius_m
    sessions = [read_map(p) for p in maps]
    start = time.perf_counter()
    cpu0 = time.process_time()
    selection = select_pairs(sessions)
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu0
    chosen = {frozenset(p) for p in selection.selected}
    sharing, nothing = [], []
    for a, b in itertools.combinations(sessions, 2):
        ab, ba = shared_street_m(a, b, radius), shared_street_m(b, a, radius)
        if min(ab, ba) >= 200.0:
            sharing.append((a.name, b.name))
        if max(ab, ba) == 0.0:
            nothing.append((a.name, b.name))
    n = len(sessions)
    return {"sessions": n, "pair_jobs_all": n * n, "pair_jobs_index": 2 * len(selection.selected) + n,
            "pairs_selected": len(selection.selected), "index_wall_s": wall, "index_cpu_s": cpu,
            "backend": selection.backend,
            "pairs_sharing_200m": len(sharing), "of_them_selected": sum(frozenset(p) in chosen for p in sharing),
            "missed": [list(p) for p in sharing if frozenset(p) not in chosen],
            "pairs_sharing_nothing": len(nothing), "of_them_selected_nothing": sum(frozenset(p) in chosen for p in nothing)}


SHARED_FOR_ACCEPTANCE_M = 200.0
"""A pair of sessions counts for the acceptance rate when it shares at least this much street in
both directions in ground truth (SPEC section 11's sense)."""


def judge(payload: dict, streets: dict[str, tuple]) -> dict:
    """The acceptance against the world's ground truth: pairs sharing no street in the routes (and
    how many were accepted), pairs sharing at least 200 m of street both ways (and how many were
    accepted), and wrong accepted pairs (sharing no street, or most of their loops false)."""
    from deformap.synthetic.routes import shared_streets

    cross = [p for p in payload["pairs"] if p["query"] != p["reference"]]
    apart = [p for p in cross if not any(shared_streets(streets[p["query"]], streets[p["reference"]]))]
    sharing = [p for p in cross if p["ground_truth"] and "shared_m" in p["ground_truth"]
               and min(p["ground_truth"]["shared_m"]) >= SHARED_FOR_ACCEPTANCE_M]
    false_accepts = [p for p in payload["pairs"] if p["accepted"] and p["ground_truth"]
                     and p["ground_truth"]["true_loops"] < 0.5 * max(p["ground_truth"]["loops"], 1)]
    wrong = {(p["query"], p["reference"]) for p in false_accepts} | {(p["query"], p["reference"]) for p in apart
                                                                      if p["accepted"]}
    return {
        "cross_pairs": len(cross),
        "cross_accepted": sum(p["accepted"] for p in cross),
        "pairs_sharing_no_street": len(apart),
        "of_them_accepted": sum(p["accepted"] for p in apart),
        "of_them_in_joint_graph": sum(bool(p.get("joint_loops")) for p in apart),
        "pairs_sharing_200m": len(sharing),
        "of_them_accepted_200m": sum(p["accepted"] for p in sharing),
        "missed_200m": [[p["query"], p["reference"]] for p in sharing if not p["accepted"]],
        "accepted_with_mostly_false_loops": [[p["query"], p["reference"]] for p in false_accepts],
        "wrong_accepted": sorted([list(w) for w in wrong]),
        "self_accepted": sum(p["accepted"] for p in payload["pairs"] if p["query"] == p["reference"]),
    }


def street_ceiling(sessions: list, payload: dict) -> dict:
    """The ceiling over shared streets (:func:`deformap.multisession.ate.street_ceiling_ate`: the
    same joint solver given only the ground-truth loop stretches of at least 100 m, what the
    verdict can accept) for the merge's components under the merge's config, per session, and its
    seconds (evaluation here, outside the merge's wall time). ``sessions``: the world's maps, read
    once per world."""
    from deformap.config import Config
    from deformap.multisession.ate import street_ceiling_ate
    from deformap.multisession.run import merge_config

    start = time.perf_counter()
    ate = street_ceiling_ate(sessions, payload["joint"]["components"], merge_config(Config.from_dict(payload["config"])))
    return {"ate_m": ate, "seconds": time.perf_counter() - start}


def pair_cpu_seconds(payload: dict, out: Path) -> float | None:
    """CPU seconds of the pair jobs, summed from the pair files (None where a file lacks them)."""
    total = 0.0
    for p in payload["pairs"]:
        path = out / "pairs" / f"{p['query']}__{p['reference']}.json"
        cpu = json.loads(path.read_text()).get("cpu_seconds") if path.is_file() else None
        if cpu is None:
            return None
        total += float(cpu)
    return total


def worse_sessions(ate: dict[str, dict[str, float]]) -> tuple[list[str], list[str]]:
    """The sessions whose ATE after the merge (aligned alone, m) is worse than their dead
    reckoning by more than 1 m, and those worse than both their dead reckoning and their ceiling
    by more than 1 m (:func:`deformap.session_evaluation.made_worse`)."""
    from deformap.session_evaluation import made_worse

    judged = {s: made_worse(v["after"], v["dead_reckoning"], v["ceiling"]) for s, v in ate.items()}
    return [s for s, (dead, _) in judged.items() if dead], [s for s, (_, both) in judged.items() if both]


def _means(m: dict) -> str:
    """The table's mean ATE cells (m) and the two ratios, or dashes when no session is linked."""
    if m["after"] is None:
        return "- (no session linked) | - | -"
    return (f"{m['dead_reckoning']:.1f} / {m['after']:.1f} / {m['after_component']:.1f} / {m['ceiling']:.1f} / "
            f"{m['ceiling_streets']:.1f} | {m['after'] / m['ceiling']:.2f} | {m['after'] / m['ceiling_streets']:.2f}")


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
    parser.add_argument("--all-pairs", action="store_true", help="every ordered pair (merge --all-pairs)")
    parser.add_argument("--index-only", action="store_true",
                        help="only the fleet index's pair jobs and its selection against the ground truth per N")
    args = parser.parse_args(argv)
    if args.compare_methods:
        return compare_methods(args)

    from deformap.atomic import write_json

    rows = []
    for n in args.sessions:
        world_dir = args.out / f"world{n}"
        streets = build(n, args.seed, args.descriptor_dim, world_dir)
        maps = [world_dir / f"{name}.npz" for name in streets]
        if args.index_only:
            r = index_vs_truth(maps)
            rows.append(r)
            print(f"N={n}: pair jobs {r['pair_jobs_index']} with the index, {r['pair_jobs_all']} all pairs "
                  f"({r['pair_jobs_all'] / r['pair_jobs_index']:.1f}x fewer); pairs sharing >= 200 m selected "
                  f"{r['of_them_selected']} of {r['pairs_sharing_200m']} (missed {r['missed']}); pairs sharing "
                  f"nothing selected {r['of_them_selected_nothing']} of {r['pairs_sharing_nothing']}; index "
                  f"{r['index_wall_s']:.1f} s wall, {r['index_cpu_s']:.1f} s CPU ({r['backend']})", flush=True)
            continue
        sessions = None  # the maps, read for the street ceiling once per world
        for w in args.workers:
            out = args.out / (f"merge{n}_w{w}" + ("_all" if args.all_pairs else ""))
            run = one_run(maps, out, w, args.scheduler, args.method, args.config, args.all_pairs)
            payload = json.loads((out / "merge.json").read_text())
            if sessions is None:
                from deformap.io.map import read_map

                sessions = [read_map(p) for p in maps]
            street = street_ceiling(sessions, payload)
            pair_phase = max(payload["seconds"] - payload["joint"]["seconds"] - payload["ceiling_seconds"], 1e-9)
            ate = payload["ate_m"]
            linked = [s["name"] for s in payload["sessions"]
                      if any(s["name"] in c and len(c) > 1 for c in payload["joint"]["components"])]
            for s in ate:
                ate[s]["ceiling_streets"] = street["ate_m"][s]
            # No session linked (no pair accepted): no mean, null in the JSON, "-" in the table.
            mean = {k: float(np.mean([ate[s][k] for s in linked])) if linked else None
                    for k in ("dead_reckoning", "after", "after_component", "ceiling", "ceiling_streets")}
            row = {
                "sessions": n, "workers": w, "scheduler": args.scheduler, "method": payload["method"],
                **run, "pairs": len(payload["pairs"]), "pair_jobs_all": payload["pair_jobs_all"],
                "pairs_per_s": len(payload["pairs"]) / pair_phase,
                "joint_s": payload["joint"]["seconds"], "ceiling_s": payload["ceiling_seconds"],
                "accepted_pairs": len(payload["accepted_pairs"]),
                "never_worse_dropped": [[d["query"], d["reference"]] for d in payload["joint"]["never_worse"]["dropped_links"]],
                "stretches_tested": len(payload["joint"]["never_worse"].get("stretches", [])),
                "stretches_dropped": [[c["query"], c["reference"], c["loops"]] for c in payload["joint"]["never_worse"].get("stretches", [])
                                      if not c["kept"]],
                "pairs_cpu_s": pair_cpu_seconds(payload, out),
                "components": payload["joint"]["components"], **judge(payload, streets), "ate_m": ate,
                "linked": linked, "ate_mean_linked": mean, "ceiling_streets_s": street["seconds"],
            }
            row["worse_than_dead_reckoning_by_1m"], row["worse_than_dead_reckoning_and_ceiling_by_1m"] = worse_sessions(ate)
            rows.append(row)
            print(f"N={n} workers={w}: {run['wall_s']:.0f} s wall, {run['cpu_s']:.0f} s CPU, peak {run['peak_rss_mb']:.0f} MB, "
                  f"{row['pairs']} of {row['pair_jobs_all']} pair jobs, accepted {row['accepted_pairs']}, "
                  f"no-street pairs accepted {row['of_them_accepted']}/{row['pairs_sharing_no_street']}, "
                  f"pairs sharing >= 200 m both ways accepted {row['of_them_accepted_200m']}/{row['pairs_sharing_200m']}, "
                  f"wrong accepted {row['wrong_accepted']}, never-worse dropped links {row['never_worse_dropped']}, "
                  f"stretches {row['stretches_dropped']} of {row['stretches_tested']} tested ([query, reference, loops]), "
                  f"sessions worse by > 1 m than dead reckoning {row['worse_than_dead_reckoning_by_1m']}, "
                  f"than it and the ceiling {row['worse_than_dead_reckoning_and_ceiling_by_1m']}", flush=True)
    if args.index_only:
        if args.json:
            write_json(args.json, {"seed": args.seed, "index": rows})
        return 0
    print()
    print("| sessions | workers | wall (s) | CPU (s) | pair jobs CPU (s) | peak RSS (MB) | pair jobs (of all) | joint (s) | "
          "ceiling (s) | accepted | sharing >= 200 m both ways: accepted | no-street pairs accepted | wrong accepted | "
          "links dropped (never worse) | stretches dropped (of tested) | mean over linked: dead reckoning / after / after, component / ceiling / ceiling, streets (m) | after / ceiling | after / ceiling, streets |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        m = r["ate_mean_linked"]
        pair_cpu = "-" if r["pairs_cpu_s"] is None else f"{r['pairs_cpu_s']:.0f}"
        print(f"| {r['sessions']} | {r['workers']} | {r['wall_s']:.0f} | {r['cpu_s']:.0f} | {pair_cpu} | {r['peak_rss_mb']:.0f} | "
              f"{r['pairs']} ({r['pair_jobs_all']}) | {r['joint_s']:.0f} | {r['ceiling_s']:.0f} | {r['accepted_pairs']} | "
              f"{r['of_them_accepted_200m']} of {r['pairs_sharing_200m']} | "
              f"{r['of_them_accepted']} of {r['pairs_sharing_no_street']} | {len(r['wrong_accepted'])} | "
              f"{len(r['never_worse_dropped'])} | {len(r['stretches_dropped'])} ({r['stretches_tested']}) | "
              f"{_means(m)} |")
    print()
    print("ATE per session (m): dead reckoning / after (alone) / after (component) / ceiling (alone) / ceiling, streets (alone)")
    for r in rows:
        print(f"N={r['sessions']} workers={r['workers']}: " + ", ".join(
            f"{s} {v['dead_reckoning']:.1f} / {v['after']:.1f} / {v['after_component']:.1f} / {v['ceiling']:.1f} / "
            f"{v['ceiling_streets']:.1f}"
            for s, v in r["ate_m"].items()))
    if args.json:
        write_json(args.json, {"seed": args.seed, "descriptor_dim": args.descriptor_dim, "runs": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
