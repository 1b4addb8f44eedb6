"""Timing of the re-ranking: each method per task, time per graph solve, solves counted.

    PYTHONPATH=src python benchmarks/rerank.py --data demo --tasks 3 --json out/bench_rerank.json
    PYTHONPATH=src python benchmarks/rerank.py --data roads --tasks 3 --compare-solvers

``--data demo`` draws the demo's tasks from the synthetic campus (real retrieval);
``--data roads`` uses L-shaped and straight road pairs of ``--length`` metres from
``deformap.testing.roads`` with exhaustive retrieval (no dependency on the world or retrieval).
``--compare-solvers`` re-solves every child graph of a multiple run (same constraints, same
initial values) with each optimizer x ordering x linear solver and reports time per solve,
iterations, failures and the final error: the measurement behind the default solver.
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from pathlib import Path

import numpy as np

from deformap.config import Config
from deformap.methods import method_names, run_method
from deformap.posegraph import MergedPoseGraph


def road_tasks(count: int, length_m: float, seed: int):
    from deformap.testing.correspondences import brute_force
    from deformap.testing.roads import road_pair

    out = []
    for i in range(count):
        rp = road_pair(length_m, shape="l" if i % 2 == 0 else "straight", query_range=(0.1, 0.8),
                       query_shift_m=0.3, descriptor_noise=0.2, seed=seed + i)
        out.append((f"road{i}", rp.query, rp.reference, brute_force(rp.query, rp.reference)))
    return out


def demo_tasks(count: int, seed: int, config: Config):
    from deformap.demo import select_tasks
    from deformap.retrieval import retrieve
    from deformap.synthetic.world import build_world

    world = build_world(seed=seed)  # the built-in campus (its own WorldConfig)
    return [(t.query.name + " vs " + t.reference.name, t.query, t.reference, retrieve(t.query, t.reference, config))
            for t in select_tasks(world.sessions, count, seed, config)]


def time_methods(tasks, config: Config) -> dict:
    rows = []
    for name, q, r, c in tasks:
        for method in method_names():
            t0 = time.perf_counter()
            res = run_method(method, q, r, c, config)
            seconds = time.perf_counter() - t0
            rows.append({"task": name, "poses": len(q) + len(r), "correspondences": int(len(c.pairs)),
                         "method": method, "seconds": seconds, "hypotheses": len(res), "solves": res.solves,
                         "solve_seconds": res.solve_seconds, "failed": res.failed,
                         "ms_per_solve": 1e3 * res.solve_seconds / res.solves if res.solves else None})
    return {"rows": rows}


def compare_solvers(tasks, config: Config) -> dict:
    combos = list(itertools.product(("gauss-newton", "levenberg-marquardt"), ("COLAMD", "METIS"),
                                    ("MULTIFRONTAL_CHOLESKY", "SEQUENTIAL_CHOLESKY", "MULTIFRONTAL_QR")))
    stats = {c: {"seconds": [], "iterations": [], "failed": [], "final_error": []} for c in combos}
    for _, q, r, c in tasks:
        # The jobs: every child of a multiple run solved with Levenberg-Marquardt (the safe choice),
        # each with its parent's solution as initial values.
        res = run_method("multiple", q, r, c, config.replace(solver_optimizer="levenberg-marquardt"))
        by_index = {h.index: h for h in res}
        jobs = [(by_index[h.parent], h) for h in res if h.parent is not None and by_index[h.parent].values is not None]
        for combo in combos:
            optimizer, ordering, linear = combo
            graph = MergedPoseGraph(q, r, config.replace(solver_optimizer=optimizer), ordering=ordering,
                                    linear_solver=linear)
            for parent, kid in jobs:
                o = graph.solve(kid.constraints, parent.values)
                s = stats[combo]
                s["seconds"].append(o.seconds)
                s["iterations"].append(o.iterations)
                s["failed"].append(o.failed)
                s["final_error"].append(o.final_error)
    out = []
    for (optimizer, ordering, linear), s in stats.items():
        ok = [e for e, f in zip(s["final_error"], s["failed"]) if f is None]
        out.append({"optimizer": optimizer, "ordering": ordering, "linear_solver": linear, "solves": len(s["seconds"]),
                    "ms_per_solve_mean": 1e3 * float(np.mean(s["seconds"])),
                    "ms_per_solve_median": 1e3 * float(np.median(s["seconds"])),
                    "iterations_mean": float(np.mean(s["iterations"])), "iterations_max": int(np.max(s["iterations"])),
                    "failed": sum(f is not None for f in s["failed"]),
                    "failure_reasons": sorted({f.split(":")[0] for f in s["failed"] if f}),
                    "final_error_mean_of_converged": float(np.mean(ok)) if ok else None})
    return {"solvers": out}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", choices=("roads", "demo"), default="roads")
    ap.add_argument("--tasks", type=int, default=3)
    ap.add_argument("--length", type=float, default=900.0, help="road length (m) for --data roads")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--compare-solvers", action="store_true")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    config = Config()
    tasks = road_tasks(args.tasks, args.length, args.seed) if args.data == "roads" else demo_tasks(args.tasks, args.seed, config)
    result = {"data": args.data, "tasks": len(tasks), "seed": args.seed, "config": config.to_dict()}
    result.update(compare_solvers(tasks, config) if args.compare_solvers else time_methods(tasks, config))
    if args.compare_solvers:
        print(f"{'optimizer':20s} {'ordering':8s} {'linear solver':22s} {'ms/solve':>9s} {'median':>7s} "
              f"{'iter':>5s} {'max':>4s} {'failed':>6s} {'error':>8s}")
        for s in result["solvers"]:
            err = s["final_error_mean_of_converged"]
            print(f"{s['optimizer']:20s} {s['ordering']:8s} {s['linear_solver']:22s} {s['ms_per_solve_mean']:9.1f} "
                  f"{s['ms_per_solve_median']:7.1f} {s['iterations_mean']:5.2f} {s['iterations_max']:4d} "
                  f"{s['failed']:6d} {err if err is None else round(err, 4)!s:>8s} {','.join(s['failure_reasons'])}")
    else:
        print(f"{'task':28s} {'poses':>6s} {'|C|':>6s} {'method':9s} {'s/task':>7s} {'hyp':>4s} {'solves':>6s} "
              f"{'ms/solve':>8s} {'failed':>6s}")
        for r in result["rows"]:
            ms = "-" if r["ms_per_solve"] is None else f"{r['ms_per_solve']:.1f}"
            print(f"{r['task'][:28]:28s} {r['poses']:6d} {r['correspondences']:6d} {r['method']:9s} "
                  f"{r['seconds']:7.2f} {r['hypotheses']:4d} {r['solves']:6d} {ms:>8s} {r['failed']:6d}")
        solves = sum(r["solves"] for r in result["rows"])
        total = sum(r["solve_seconds"] for r in result["rows"])
        result["ms_per_solve_overall"] = 1e3 * total / solves if solves else None
        print(f"all: {solves} solves, {result['ms_per_solve_overall']:.1f} ms per solve")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
