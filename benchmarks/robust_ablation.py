"""Ablation of the robust method: each ingredient switched off in turn, on a built benchmark.

For every task of a benchmark built by ``deformap bench --build DIR``, retrieval runs once (the
front-end robust runs on, ``robust_retrieval`` of the manifest's config, or the one
``--retrieval`` names) and the robust method runs once per variant (a few config fields
changed); each variant's top-X F-measure means per scenario and its median seconds per task
(process CPU time of the method alone, retrieval excluded: one core) are printed as a table and
written as JSON.

    PYTHONPATH=src python benchmarks/robust_ablation.py out/bench-s1 [--variants full,no-augment]
        [--retrieval paper|exact|sequence|...] [--tasks N] [--out FILE] [--compare DIR]

``--compare DIR`` prints, beside the variants, the other methods' F@1 / F@10 and seconds per task
read from the task files ``DIR/tasks/<id>.json`` of ``deformap bench --run`` on the same build
(matched by task id; the task files' seconds include their shared retrieval).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from deformap.assessment import ranked_qualities
from deformap.atomic import write_json
from deformap.config import RETRIEVAL_FRONT_ENDS, Config
from deformap.evaluation import top_x_means
from deformap.experiment.build import load_manifest
from deformap.io.map import read_map
from deformap.methods.robust import robust, robust_front_end
from deformap.retrieval import retrieve

VARIANTS: dict[str, dict[str, Any]] = {
    "full": {},
    "no-consistency": {"robust_consistency": False},
    "no-residual-gate": {"robust_residual_gate": False},
    "no-augment": {"robust_augment_rounds": 0},
    "score-support": {"robust_score": "support"},
    "score-paper": {"robust_score": "paper"},
    "not-distinct": {"robust_distinct": False},
    "no-score-ratio": {"robust_min_score_ratio": 0.0},
    "no-evidence-test": {"robust_evidence_alpha": 0.0},
    "no-alternative-cut": {"robust_min_score_ratio": 0.0, "robust_evidence_alpha": 0.0},
    "loop-3m": {"robust_loop_sigma_xy_m": 3.0},
    "iterations-100": {"robust_max_iterations": None},
    "neighbourhood-cycle": {"robust_neighbourhood_order": "cycle"},
}
"""Each variant: the config fields it changes from the manifest's config."""


def run(bench: Path, variants: list[str], limit: int | None, front_end: str | None = None) -> dict[str, Any]:
    manifest = load_manifest(bench)
    base = Config.from_dict(manifest.get("config", {}))
    # Retrieval as the benchmark runs robust: its own front-end (robust_retrieval), unless named.
    base = base.replace(retrieval=front_end if front_end is not None else robust_front_end(base))
    rows: dict[str, list[dict[str, Any]]] = {v: [] for v in variants}
    configs = {v: base.replace(**VARIANTS[v]) for v in variants}
    for n, task in enumerate(manifest["tasks"]):
        if limit is not None and n >= limit:
            break
        query, reference = read_map(bench / task["query"]), read_map(bench / task["reference"])
        retrieval = retrieve(query, reference, base)
        for v in variants:
            t0 = time.process_time()
            ranked = robust(query, reference, retrieval, configs[v])
            seconds = time.process_time() - t0
            qualities = ranked_qualities(query, reference, list(ranked)[: max(base.top_x)], configs[v])
            f = top_x_means(qualities, base.top_x).f_measure
            rows[v].append({"id": task["id"], "scenario": task["scenario"], "f": {str(k): f[k] for k in f},
                            "hypotheses": len(ranked), "seconds": seconds})
        print(f"{n + 1}/{len(manifest['tasks'])} {task['id']}", file=sys.stderr, flush=True)
    out: dict[str, Any] = {"bench": str(bench), "seed": manifest.get("seed"), "data": manifest.get("data"),
                           "retrieval": base.retrieval, "variants": {}}
    for v in variants:
        per = {}
        for scenario in ("uncertain", "precise"):
            sel = [r for r in rows[v] if r["scenario"] == scenario]
            if sel:
                per[scenario] = {
                    "tasks": len(sel),
                    "f_measure": {str(x): float(np.mean([r["f"][str(x)] for r in sel])) for x in base.top_x},
                    "median_seconds": float(np.median([r["seconds"] for r in sel])),
                    "hypotheses_per_task": float(np.mean([r["hypotheses"] for r in sel])),
                }
        out["variants"][v] = {"changes": VARIANTS[v], "scenarios": per, "tasks": rows[v]}
    return out


def table(result: dict[str, Any]) -> str:
    lines = ["| variant | scenario | F@1 | F@10 | hyp./task | median s/task |", "|---|---|---|---|---|---|"]
    for v, entry in result["variants"].items():
        for scenario, s in entry["scenarios"].items():
            f = s["f_measure"]
            lines.append(f"| {v} | {scenario} | {f['1']:.3f} | {f['10']:.3f} | {s['hypotheses_per_task']:.1f} | "
                         f"{s['median_seconds']:.3f} |")
    return "\n".join(lines)


def compared(result: dict[str, Any], other: Path) -> str:
    """Side-by-side table: each method of ``other``'s task files on the tasks of ``result``."""
    ids = {r["id"]: r["scenario"] for r in next(iter(result["variants"].values()))["tasks"]}
    per: dict[tuple[str, str], list[tuple[float, float, float]]] = {}
    for task_id, scenario in ids.items():
        path = other / "tasks" / f"{task_id}.json"
        if not path.exists():
            continue
        for name, m in json.loads(path.read_text())["methods"].items():
            per.setdefault((name, scenario), []).append(
                (m["f_measure"]["1"], m["f_measure"]["10"], m["seconds"]))
    for v, entry in result["variants"].items():
        for r in entry["tasks"]:
            per.setdefault((f"robust ({v})", r["scenario"]), []).append((r["f"]["1"], r["f"]["10"], r["seconds"]))
    lines = ["| method | scenario | tasks | F@1 | F@10 | median s/task |", "|---|---|---|---|---|---|"]
    for (name, scenario), vals in sorted(per.items(), key=lambda kv: (kv[0][1] != "uncertain", kv[0][1])):
        a = np.array(vals)
        lines.append(f"| {name} | {scenario} | {len(vals)} | {a[:, 0].mean():.3f} | {a[:, 1].mean():.3f} | "
                     f"{np.median(a[:, 2]):.3f} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("bench", type=Path, help="a benchmark folder from `deformap bench --build`")
    parser.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated variant names")
    parser.add_argument("--retrieval", default=None, choices=RETRIEVAL_FRONT_ENDS,
                        help="front-end of every task's retrieval (default: robust's own, robust_retrieval)")
    parser.add_argument("--tasks", type=int, default=None, help="only the first N tasks of the manifest")
    parser.add_argument("--compare", type=Path, default=None,
                        help="a `bench --run` folder of the same build whose task files hold other methods")
    parser.add_argument("--out", type=Path, default=None, help="JSON output (default: BENCH/robust_ablation.json)")
    args = parser.parse_args()
    variants = [v for v in args.variants.split(",") if v]
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        parser.error(f"unknown variant(s) {', '.join(unknown)}; choose from {', '.join(VARIANTS)}")
    result = run(args.bench, variants, args.tasks, args.retrieval)
    out = args.out or args.bench / "robust_ablation.json"
    write_json(out, result)
    print(table(result))
    if args.compare is not None:
        print()
        print(compared(result, args.compare))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
