"""Timing of the re-ranking: per method, seconds per task, graph solves, ms per solve, the ratio
to a bare gtsam solve of the same graphs, and the share of each stage; optionally side by side
with another checkout of deformap (the same tasks, interleaved, in one run).

    PYTHONPATH=src python benchmarks/rerank.py --data demo --tasks 3 --json out/bench_rerank.json
    PYTHONPATH=src python benchmarks/rerank.py --data roads --tasks 3 --compare-solvers
    PYTHONPATH=src python benchmarks/rerank.py --bench out/bench --tasks 0 --methods multiple \
        --baseline-src ../base/src --json out/rerank_vs_base.json

``--data demo`` draws the demo's tasks from the synthetic campus (real retrieval);
``--data roads`` uses L-shaped and straight road pairs of ``--length`` metres from
``deformap.testing.roads`` with exhaustive retrieval (no dependency on the world or retrieval);
``--bench DIR`` takes the tasks of a built benchmark (``deformap bench --build DIR``), ``--tasks``
of them spread evenly over the manifest (0: all).

Stages (exclusive wall time, measured by wrapping the functions the methods call): ``graph``
(building the shared factors), ``seeds`` (rigid seeds), ``values`` (initial values), ``solve``
(graph solves), ``poses`` (reading poses back), ``scoring`` (score and pose correspondences),
``next`` (the next-constraint rule), ``other`` (the method's own bookkeeping). The bare-gtsam
ratio re-solves up to ``--ratio-sample`` of each method's graphs per task, from the same initial
values, with ``gtsam.GaussNewtonOptimizer(...).optimize()`` (the same iteration cap) and divides
the time the method spent on those solves by gtsam's.

``--baseline-src DIR`` runs the same tasks with the deformap sources in DIR (e.g. a worktree of
an older commit) in a second worker process; both workers run single-threaded BLAS, one task at a
time, alternating (baseline, then this checkout, per task), so machine load hits both alike. The
comparison reports the speed-up per method, how many tasks have the same ranked constraint sets
(every hypothesis, in rank order) and the mean F@1 of both. ``--compare-solvers`` re-solves every
child graph of a multiple run with each optimizer x ordering x linear solver of gtsam (the
measurement behind gtsam's settings).

``--baseline-linear-solver NAME`` (with ``--baseline-src``) adds a third worker: the baseline's
sources again, with gtsam's linear solver switched to NAME (e.g. ``SEQUENTIAL_CHOLESKY`` for the
default ``MULTIFRONTAL_CHOLESKY``). The Gauss-Newton iterates are mathematically the same, only
their roundoff differs, so how often the baseline agrees with itself this way is the most any
other exact solver can be expected to agree with it (the "roundoff floor" of the comparison).
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

STAGES = ("graph", "seeds", "values", "solve", "poses", "scoring", "next", "other")


# -- tasks ------------------------------------------------------------------------------------


def road_tasks(count: int, length_m: float, seed: int):
    from deformap.testing.correspondences import brute_force
    from deformap.testing.roads import road_pair

    out = []
    for i in range(count):
        rp = road_pair(length_m, shape="l" if i % 2 == 0 else "straight", query_range=(0.1, 0.8),
                       query_shift_m=0.3, descriptor_noise=0.2, seed=seed + i)
        out.append((f"road{i}", rp.query, rp.reference, brute_force(rp.query, rp.reference)))
    return out


def demo_tasks(count: int, seed: int, config):
    from deformap.demo import select_tasks
    from deformap.retrieval import retrieve
    from deformap.synthetic.world import build_world

    world = build_world(seed=seed)  # the built-in campus (its own WorldConfig)
    return [(t.query.name + " vs " + t.reference.name, t.query, t.reference, retrieve(t.query, t.reference, config))
            for t in select_tasks(world.sessions, count, seed, config)]


def bench_task_records(bench_dir: Path, count: int) -> list[dict]:
    """``count`` task records of a built benchmark, spread evenly over its manifest (0: all)."""
    manifest = json.loads((bench_dir / "manifest.json").read_text())
    tasks = manifest["tasks"]
    if count and count < len(tasks):
        tasks = [tasks[int(i)] for i in np.linspace(0, len(tasks) - 1, count).round()]
    return tasks


# -- the worker: works on this checkout and on older ones (only long-standing APIs) ------------


def _load_map(path: Path):
    try:
        from deformap.io.map import read_map
    except ImportError:  # older layouts
        from deformap.mapfile import load_map as read_map
    return read_map(path)


def _config_from(values: dict):
    """A Config from a manifest's config, keeping only the fields this checkout knows."""
    import dataclasses

    from deformap.config import Config

    known = {f.name for f in dataclasses.fields(Config)}
    kept = {k: v for k, v in values.items() if k in known}
    if "retrieval" in values and "retrieval" not in known and "brute_force_retrieval" in known:
        kept["brute_force_retrieval"] = values["retrieval"] == "exact"
    return Config.from_dict(kept)


def _quality(query, reference, h, config):
    """A hypothesis's quality against ground truth; a failed solve finds nothing (every true
    correspondence missed), as the benchmark judges it."""
    from deformap.evaluation import Quality, evaluate_hypothesis, ground_truth_correspondences

    if h.merged_query is None or h.merged_reference is None:
        gt = ground_truth_correspondences(query.ground_truth, reference.ground_truth, config.match_radius_m)
        return Quality(tp=0, fp=0, fn=int((gt >= 0).sum()))
    return evaluate_hypothesis(query.ground_truth, reference.ground_truth, h.merged_query, h.merged_reference,
                               h.correspondences, config.match_radius_m)


def _front_end_config(method: str, config):
    """The config a method's retrieval runs with: its registered front-end where it has one."""
    try:
        from deformap.methods import get_method
    except ImportError:
        return config
    front_end = getattr(get_method(method), "front_end", None)
    if front_end is None or not hasattr(config, "retrieval"):
        return config
    return config.replace(retrieval=front_end(config))


class _Stages:
    """Exclusive wall time per stage, by wrapping functions wherever deformap modules hold them."""

    def __init__(self) -> None:
        self.seconds = dict.fromkeys(STAGES, 0.0)
        self._stack: list[float] = []
        self.solves: list[tuple] = []  # (graph, constraints, initial, seconds) of every solve
        self._undo: list[tuple] = []

    def _wrap(self, stage: str, fn, record_solve: str = ""):
        stages = self

        def wrapper(*args, **kwargs):
            stages._stack.append(0.0)
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                elapsed = time.perf_counter() - t0
                inner = stages._stack.pop()
                stages.seconds[stage] += elapsed - inner
                if stages._stack:
                    stages._stack[-1] += elapsed
                if record_solve == "one":
                    stages.solves.append((args[0], args[1], args[2], elapsed))
                elif record_solve == "many" and getattr(args[0], "chain", None) is not None:
                    # A batch: each job gets its share of the time (gtsam's path records its solves).
                    jobs = list(args[1])
                    stages.solves.extend((args[0], c, v, elapsed / max(1, len(jobs))) for c, v in jobs)

        return wrapper

    def install(self) -> None:
        import deformap.hypotheses as hyp
        from deformap.posegraph import MergedPoseGraph

        targets = [("seeds", hyp.rigid_seed), ("scoring", hyp.score_merged), ("next", hyp.next_constraint)]
        for stage, fn in targets:
            wrapped = self._wrap(stage, fn)
            for name, module in list(sys.modules.items()):
                if name.startswith("deformap") and module is not None:
                    for attr, value in list(vars(module).items()):
                        if value is fn:
                            self._undo.append((module, attr, value))
                            setattr(module, attr, wrapped)
        for stage, attr, record in (("graph", "__init__", ""), ("solve", "solve", "one"),
                                    ("solve", "solve_many", "many"), ("values", "values_from_poses", ""),
                                    ("poses", "poses_from_values", "")):
            fn = getattr(MergedPoseGraph, attr, None)
            if fn is None:  # an older checkout
                continue
            self._undo.append((MergedPoseGraph, attr, fn))
            setattr(MergedPoseGraph, attr, self._wrap(stage, fn, record))

    def uninstall(self) -> None:
        for owner, attr, value in reversed(self._undo):
            setattr(owner, attr, value)
        self._undo.clear()


def _bare_gtsam_seconds(solves: list[tuple], sample: int) -> tuple[float, float, int]:
    """(the method's seconds, bare gtsam seconds, count) over up to ``sample`` of its solves."""
    import gtsam

    if not solves or sample <= 0:
        return 0.0, 0.0, 0
    picks = [solves[int(i)] for i in np.unique(np.linspace(0, len(solves) - 1, min(sample, len(solves))).round())]
    ours = bare = 0.0
    for graph, constraints, initial, seconds in picks:
        factors = graph.graph_with(constraints)
        if not isinstance(initial, gtsam.Values):
            q, r = graph.poses_from_values(initial)
            initial = graph.gtsam_values(q, r) if hasattr(graph, "gtsam_values") else graph.values_from_poses(q, r)
        params = gtsam.GaussNewtonParams()
        params.setMaxIterations(graph.max_iterations)
        t0 = time.perf_counter()
        try:
            gtsam.GaussNewtonOptimizer(factors, initial, params).optimize()
        except RuntimeError:
            pass  # an indeterminate system: the time spent still counts
        bare += time.perf_counter() - t0
        ours += seconds
    return ours, bare, len(picks)


def run_one(name: str, query, reference, retrieval, config, methods, ratio_sample: int, evaluate: bool) -> dict:
    """Every method on one task: seconds, solves, stage seconds, bare-gtsam ratio, ranked sets, F.

    ``retrieval``: one result, or a function of a config giving the result for its front-end.
    """
    from deformap.methods import run_method

    quality = _quality if evaluate else None
    correspondences = retrieval(config) if callable(retrieval) else retrieval
    out = {"task": name, "poses": len(query) + len(reference), "correspondences": int(len(correspondences.pairs)),
           "methods": {}}
    for method in methods:
        method_retrieval = retrieval(_front_end_config(method, config)) if callable(retrieval) else retrieval
        stages = _Stages()
        stages.install()
        try:
            t0 = time.perf_counter()
            res = run_method(method, query, reference, method_retrieval, config)
            seconds = time.perf_counter() - t0
        finally:
            stages.uninstall()
        stages.seconds["other"] = max(0.0, seconds - sum(v for k, v in stages.seconds.items() if k != "other"))
        ours, bare, sampled = _bare_gtsam_seconds(stages.solves, ratio_sample)
        iterations = sum(int(h.solve_iterations) for h in res)
        entry = {
            "seconds": seconds, "hypotheses": len(res), "solves": int(res.solves),
            "solve_seconds": float(res.solve_seconds), "failed": int(res.failed), "iterations": iterations,
            "ms_per_solve": 1e3 * res.solve_seconds / res.solves if res.solves else None,
            "stage_seconds": stages.seconds,
            "ratio_to_bare_gtsam": ours / bare if bare > 0 else None, "ratio_sample": sampled,
            "ranked_constraints": [np.asarray(h.constraints).reshape(-1, 2).tolist() for h in res],
        }
        if quality is not None:
            from deformap.evaluation import top_x_means

            qualities = [quality(query, reference, h, config) for h in list(res)[: max(config.top_x)]]
            entry["f_measure"] = top_x_means(qualities, config.top_x).to_dict()["f_measure"]
        out["methods"][method] = entry
    return out


LINEAR_SOLVER_ENV = "DEFORMAP_RERANK_LINEAR_SOLVER"


def _switch_linear_solver(name: str) -> None:
    """Make gtsam's linear solver ``name`` the default of every merged pose graph this worker builds
    (the keyword default of ``MergedPoseGraph``; present in every checkout since the gtsam path)."""
    from deformap.posegraph import MergedPoseGraph

    defaults = MergedPoseGraph.__init__.__kwdefaults__
    if not defaults or "linear_solver" not in defaults:
        raise SystemExit("--baseline-linear-solver: this checkout's MergedPoseGraph has no linear_solver keyword")
    defaults["linear_solver"] = name


def worker_main() -> None:
    """Read one JSON job per line on stdin, answer one JSON result per line on stdout."""
    from deformap.retrieval import retrieve

    if os.environ.get(LINEAR_SOLVER_ENV):
        _switch_linear_solver(os.environ[LINEAR_SOLVER_ENV])

    for line in sys.stdin:
        job = json.loads(line)
        bench = Path(job["bench"])
        task = job["task"]
        config = _config_from(job["config"])
        query, reference = _load_map(bench / task["query"]), _load_map(bench / task["reference"])
        retrievals: dict[str, object] = {}
        retrieval_s: dict[str, float] = {}

        def retrieval_for(cfg, query=query, reference=reference, retrievals=retrievals, retrieval_s=retrieval_s):
            key = str(getattr(cfg, "retrieval", "default"))
            if key not in retrievals:  # once per front-end, outside the methods' time
                t0 = time.perf_counter()
                retrievals[key] = retrieve(query, reference, cfg)
                retrieval_s[key] = time.perf_counter() - t0
            return retrievals[key]

        result = run_one(task["id"], query, reference, retrieval_for, config, job["methods"], job["ratio_sample"], True)
        result["retrieval_seconds"] = retrieval_s
        result["scenario"] = task.get("scenario")
        result["pairs"] = np.asarray(retrieval_for(config).pairs).reshape(-1, 2).tolist()
        sys.stdout.write(json.dumps(result) + "\n")
        sys.stdout.flush()


class _Worker:
    def __init__(self, src: Path, linear_solver: str | None = None) -> None:
        env = {**os.environ, "PYTHONPATH": str(src), "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
               "MKL_NUM_THREADS": "1"}
        env.pop(LINEAR_SOLVER_ENV, None)
        if linear_solver:
            env[LINEAR_SOLVER_ENV] = linear_solver
        self.proc = subprocess.Popen([sys.executable, __file__, "--worker"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, text=True, env=env)

    def run(self, job: dict) -> dict:
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write(json.dumps(job) + "\n")
        self.proc.stdin.flush()
        line = self.proc.stdout.readline()
        if not line:
            raise RuntimeError(f"worker exited with {self.proc.wait()}")
        return json.loads(line)

    def close(self) -> None:
        if self.proc.stdin:
            self.proc.stdin.close()
        self.proc.wait()


# -- summaries ----------------------------------------------------------------------------------


def summarise(results: list[dict], methods) -> dict:
    """Per method: mean seconds per task, solves per task, ms per solve, bare-gtsam ratio, shares."""
    out = {}
    for m in methods:
        rows = [r["methods"][m] for r in results if m in r["methods"]]
        if not rows:
            continue
        seconds = sum(r["seconds"] for r in rows)
        solves = sum(r["solves"] for r in rows)
        solve_s = sum(r["solve_seconds"] for r in rows)
        stage = {k: sum(r["stage_seconds"][k] for r in rows) for k in STAGES}
        ratios = [r["ratio_to_bare_gtsam"] for r in rows if r["ratio_to_bare_gtsam"] is not None]
        out[m] = {"tasks": len(rows), "seconds_per_task": seconds / len(rows), "solves_per_task": solves / len(rows),
                  "ms_per_solve": 1e3 * solve_s / solves if solves else None,
                  "iterations_per_solve": sum(r["iterations"] for r in rows) / solves if solves else None,
                  "ratio_to_bare_gtsam": float(np.median(ratios)) if ratios else None,
                  "share": {k: v / seconds if seconds else 0.0 for k, v in stage.items()},
                  "failed_per_task": sum(r["failed"] for r in rows) / len(rows)}
        if all("f_measure" in r for r in rows):
            out[m]["f1"] = float(np.mean([r["f_measure"]["1"] for r in rows]))
    return out


def print_summary(title: str, summary: dict) -> None:
    print(title)
    print(f"{'method':9s} {'s/task':>7s} {'solves':>7s} {'ms/solve':>8s} {'iter':>5s} {'x gtsam':>7s} "
          + " ".join(f"{k:>7s}" for k in STAGES))
    for m, s in summary.items():
        ms = "-" if s["ms_per_solve"] is None else f"{s['ms_per_solve']:.2f}"
        it = "-" if s["iterations_per_solve"] is None else f"{s['iterations_per_solve']:.2f}"
        ratio = "-" if s["ratio_to_bare_gtsam"] is None else f"{s['ratio_to_bare_gtsam']:.2f}"
        print(f"{m:9s} {s['seconds_per_task']:7.3f} {s['solves_per_task']:7.1f} {ms:>8s} {it:>5s} {ratio:>7s} "
              + " ".join(f"{100 * s['share'][k]:6.1f}%" for k in STAGES))


def compare(baseline: list[dict], current: list[dict], methods) -> dict:
    """Speed-up, same ranked constraint sets and F@1 per method, overall and per scenario."""
    out = {}
    for m in methods:
        pairs = [(b, c) for b, c in zip(baseline, current) if m in b["methods"] and m in c["methods"]]
        if not pairs:
            continue
        entry = {}
        for scope in ["all"] + sorted({c.get("scenario") or "-" for _, c in pairs}):
            sel = [(b, c) for b, c in pairs if scope == "all" or (c.get("scenario") or "-") == scope]
            bs = sum(b["methods"][m]["seconds"] for b, _ in sel)
            cs = sum(c["methods"][m]["seconds"] for _, c in sel)
            same = sum(b["methods"][m]["ranked_constraints"] == c["methods"][m]["ranked_constraints"] for b, c in sel)
            same_pairs = sum(b["pairs"] == c["pairs"] for b, c in sel)
            entry[scope] = {
                "tasks": len(sel), "baseline_seconds_per_task": bs / len(sel), "seconds_per_task": cs / len(sel),
                "speedup": bs / cs if cs else None, "same_ranked_constraints": same / len(sel),
                "same_retrieval_pairs": same_pairs / len(sel),
                "baseline_f1": float(np.mean([b["methods"][m]["f_measure"]["1"] for b, _ in sel])),
                "f1": float(np.mean([c["methods"][m]["f_measure"]["1"] for _, c in sel])),
                "different": [c["task"] for b, c in sel
                              if b["methods"][m]["ranked_constraints"] != c["methods"][m]["ranked_constraints"]],
            }
        out[m] = entry
    return out


def print_comparison(comparison: dict, title: str = "baseline vs this checkout") -> None:
    print(f"side by side ({title}, same tasks, interleaved)")
    print(f"{'method':9s} {'scope':10s} {'tasks':>5s} {'base s':>7s} {'s/task':>7s} {'speedup':>7s} "
          f"{'same sets':>9s} {'same C':>6s} {'base F@1':>8s} {'F@1':>6s}")
    for m, scopes in comparison.items():
        for scope, e in scopes.items():
            print(f"{m:9s} {scope:10s} {e['tasks']:5d} {e['baseline_seconds_per_task']:7.3f} {e['seconds_per_task']:7.3f} "
                  f"{e['speedup']:7.2f} {100 * e['same_ranked_constraints']:8.1f}% {100 * e['same_retrieval_pairs']:5.0f}% "
                  f"{e['baseline_f1']:8.4f} {e['f1']:6.4f}")


def time_methods(tasks, config, methods, ratio_sample: int) -> dict:
    rows, results = [], []
    for name, q, r, c in tasks:
        result = run_one(name, q, r, c, config, methods, ratio_sample, evaluate=False)
        results.append(result)
        for method, e in result["methods"].items():
            rows.append({"task": name, "poses": result["poses"], "correspondences": result["correspondences"],
                         "method": method, **{k: v for k, v in e.items() if k != "ranked_constraints"}})
    return {"rows": rows, "summary": summarise(results, methods)}


def compare_solvers(tasks, config) -> dict:
    from deformap.methods import run_method
    from deformap.posegraph import MergedPoseGraph

    combos = list(itertools.product(("gauss-newton", "levenberg-marquardt"), ("COLAMD", "METIS"),
                                    ("MULTIFRONTAL_CHOLESKY", "SEQUENTIAL_CHOLESKY", "MULTIFRONTAL_QR")))
    stats = {c: {"seconds": [], "iterations": [], "failed": [], "final_error": []} for c in combos}
    for _, q, r, c in tasks:
        # The jobs: every child of a multiple run solved with Levenberg-Marquardt (the safe choice),
        # each with its parent's solution as initial values.
        res = run_method("multiple", q, r, c, config.replace(solver_optimizer="levenberg-marquardt", solver="gtsam"))
        by_index = {h.index: h for h in res}
        jobs = [(by_index[h.parent], h) for h in res if h.parent is not None and by_index[h.parent].values is not None]
        for combo in combos:
            optimizer, ordering, linear = combo
            graph = MergedPoseGraph(q, r, config.replace(solver_optimizer=optimizer, solver="gtsam"), ordering=ordering,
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
    ap.add_argument("--bench", type=Path, default=None, help="a built benchmark's folder (its tasks are used)")
    ap.add_argument("--tasks", type=int, default=3, help="tasks (with --bench: spread over the manifest; 0: all)")
    ap.add_argument("--methods", default=None, help="comma-separated methods (default: every registered one)")
    ap.add_argument("--length", type=float, default=900.0, help="road length (m) for --data roads")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--ratio-sample", type=int, default=10, help="solves per task and method re-solved by bare gtsam")
    ap.add_argument("--baseline-src", type=Path, default=None,
                    help="with --bench: the src folder of another deformap checkout, run side by side")
    ap.add_argument("--baseline-linear-solver", default=None,
                    help="with --baseline-src: also run the baseline with this gtsam linear solver "
                         "(e.g. SEQUENTIAL_CHOLESKY), its roundoff floor")
    ap.add_argument("--compare-solvers", action="store_true")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    if args.worker:
        worker_main()
        return
    from deformap.config import Config
    from deformap.methods import method_names

    methods = tuple(args.methods.split(",")) if args.methods else tuple(method_names())
    if args.bench is not None:
        result = run_bench(args, methods)
    else:
        config = Config()
        tasks = (road_tasks(args.tasks, args.length, args.seed) if args.data == "roads"
                 else demo_tasks(args.tasks, args.seed, config))
        result = {"data": args.data, "tasks": len(tasks), "seed": args.seed, "config": config.to_dict()}
        if args.compare_solvers:
            result.update(compare_solvers(tasks, config))
            print_solvers(result)
        else:
            result.update(time_methods(tasks, config, methods, args.ratio_sample))
            print_rows(result)
            print_summary("per method (this checkout)", result["summary"])
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + "\n")


def run_bench(args, methods) -> dict:
    """Tasks of a built benchmark in worker processes: this checkout, and the baseline's if given."""
    here = Path(__file__).resolve().parents[1] / "src"
    manifest = json.loads((args.bench / "manifest.json").read_text())
    records = bench_task_records(args.bench, args.tasks)
    current = _Worker(here)
    baseline = _Worker(args.baseline_src.resolve()) if args.baseline_src else None
    roundoff = (_Worker(args.baseline_src.resolve(), args.baseline_linear_solver)
                if args.baseline_src and args.baseline_linear_solver else None)
    results: dict[str, list[dict]] = {"current": [], "baseline": [], "baseline_roundoff": []}
    started = time.perf_counter()
    try:
        for i, task in enumerate(records):
            job = {"bench": str(args.bench.resolve()), "task": task, "config": manifest.get("config", {}),
                   "methods": list(methods), "ratio_sample": args.ratio_sample}
            if baseline is not None:
                results["baseline"].append(baseline.run(job))
            if roundoff is not None:
                results["baseline_roundoff"].append(roundoff.run(job))
            results["current"].append(current.run(job))
            line = " ".join(f"{m} {results['current'][-1]['methods'][m]['seconds']:.2f}s" for m in methods)
            if baseline is not None:
                line += " | baseline " + " ".join(f"{m} {results['baseline'][-1]['methods'][m]['seconds']:.2f}s"
                                                  for m in methods)
            print(f"[{i + 1}/{len(records)}] {task['id']}: {line}", flush=True)
    finally:
        for worker in (current, baseline, roundoff):
            if worker is not None:
                worker.close()
    out = {"bench": str(args.bench), "tasks": len(records), "methods": list(methods),
           "wall_seconds": time.perf_counter() - started, "config": manifest.get("config", {}),
           "summary": summarise(results["current"], methods)}
    print_summary("per method (this checkout)", out["summary"])
    if baseline is not None:
        out["baseline_src"] = str(args.baseline_src)
        out["baseline_summary"] = summarise(results["baseline"], methods)
        print_summary("per method (baseline)", out["baseline_summary"])
        out["comparison"] = compare(results["baseline"], results["current"], methods)
        print_comparison(out["comparison"])
    if roundoff is not None:
        out["baseline_linear_solver"] = args.baseline_linear_solver
        out["roundoff_floor"] = compare(results["baseline"], results["baseline_roundoff"], methods)
        print_comparison(out["roundoff_floor"], f"baseline vs baseline with {args.baseline_linear_solver}")
        out["roundoff_vs_current"] = compare(results["baseline_roundoff"], results["current"], methods)
        print_comparison(out["roundoff_vs_current"],
                         f"baseline with {args.baseline_linear_solver} vs this checkout")
    out["results"] = results
    return out


def print_solvers(result: dict) -> None:
    print(f"{'optimizer':20s} {'ordering':8s} {'linear solver':22s} {'ms/solve':>9s} {'median':>7s} "
          f"{'iter':>5s} {'max':>4s} {'failed':>6s} {'error':>8s}")
    for s in result["solvers"]:
        err = s["final_error_mean_of_converged"]
        print(f"{s['optimizer']:20s} {s['ordering']:8s} {s['linear_solver']:22s} {s['ms_per_solve_mean']:9.1f} "
              f"{s['ms_per_solve_median']:7.1f} {s['iterations_mean']:5.2f} {s['iterations_max']:4d} "
              f"{s['failed']:6d} {err if err is None else round(err, 4)!s:>8s} {','.join(s['failure_reasons'])}")


def print_rows(result: dict) -> None:
    print(f"{'task':28s} {'poses':>6s} {'|C|':>6s} {'method':9s} {'s/task':>7s} {'hyp':>4s} {'solves':>6s} "
          f"{'ms/solve':>8s} {'failed':>6s}")
    for r in result["rows"]:
        ms = "-" if r["ms_per_solve"] is None else f"{r['ms_per_solve']:.1f}"
        print(f"{r['task'][:28]:28s} {r['poses']:6d} {r['correspondences']:6d} {r['method']:9s} "
              f"{r['seconds']:7.2f} {r['hypotheses']:4d} {r['solves']:6d} {ms:>8s} {r['failed']:6d}")
    solves = sum(r["solves"] for r in result["rows"])
    total = sum(r["solve_seconds"] for r in result["rows"])
    result["ms_per_solve_overall"] = 1e3 * total / solves if solves else None
    overall = "-" if result["ms_per_solve_overall"] is None else f"{result['ms_per_solve_overall']:.1f}"
    print(f"all: {solves} solves, {overall} ms per solve")


if __name__ == "__main__":
    main()
