"""Where a method loses against the ceiling on its own C: its gap to that ceiling per cause, over
the task files of finished benchmark runs.

    PYTHONPATH=src python benchmarks/own_ceiling_loss.py LABEL=DIR [LABEL=DIR ...] [--method robust]
        [--out FILE]

Each DIR is a run of ``deformap bench --run DIR`` whose task files carry
``diagnostics.ceiling_true_c_by_front_end`` (deformap.experiment.own_ceilings). Per task the gap is
the ceiling on the method's own front-end's C minus its F@1 (negative where the method beats the
ceiling), attributed to the first cause that applies, as the loss table of SPEC section 10 does
but splitting its "retrieval": ``thin C`` (fewer than 5 true pairs in C), ``no true seed`` (C holds
5 or more true pairs, none of the seeds is true), ``generation`` (oracle F below 0.9),
``ranking`` (oracle above F@1 by more than 0.1), ``other``. The gaps of a scenario's tasks sum to
its ceiling minus its F@1 (both means times the task count), so the columns say where the share of
the ceiling goes. Printed per run and scenario, with the tasks per cause and the mean own-C
ceiling of the no-true-seed tasks.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from deformap.atomic import write_json

CAUSES = ("thin C", "no true seed", "generation", "ranking", "other")
MIN_TRUE_PAIRS = 5
GOOD_ORACLE_F = 0.9
RANKING_GAP = 0.1


def task_cause(result: dict[str, Any], method: str) -> tuple[str, float | None, float]:
    """(cause, own-C ceiling, F@1) of one task result for ``method``."""
    entry = result["methods"][method]
    diag = result.get("diagnostics") or {}
    front_end = entry["front_end"]
    ceiling = (diag.get("ceiling_true_c_by_front_end") or {}).get(front_end)
    facts = (diag.get("correspondences") or {}).get(front_end) or {}
    f1 = float(entry["f_measure"]["1"])
    oracle = float((diag.get("oracle") or {}).get(method, f1))
    if facts.get("true_pairs", 0) < MIN_TRUE_PAIRS:
        cause = "thin C"
    elif facts.get("true_seeds", 0) == 0:
        cause = "no true seed"
    elif oracle < GOOD_ORACLE_F:
        cause = "generation"
    elif oracle - f1 > RANKING_GAP:
        cause = "ranking"
    else:
        cause = "other"
    return cause, ceiling, f1


def loss_rows(label: str, bench_dir: Path, method: str) -> list[dict[str, Any]]:
    """One row per scenario of a run (see the module docstring)."""
    manifest = json.loads((bench_dir / "manifest.json").read_text())
    by_scenario: dict[str, list[dict[str, Any]]] = {}
    for task in manifest["tasks"]:
        result = json.loads((bench_dir / "tasks" / f"{task['id']}.json").read_text())
        if method in result["methods"]:
            by_scenario.setdefault(task["scenario"], []).append(result)
    rows = []
    for scenario, results in by_scenario.items():
        gap = dict.fromkeys(CAUSES, 0.0)
        count = dict.fromkeys(CAUSES, 0)
        no_seed_ceilings = []
        ceilings, f1s, missing = [], [], 0
        for r in results:
            cause, ceiling, f1 = task_cause(r, method)
            if ceiling is None:
                missing += 1
                continue
            gap[cause] += (ceiling - f1) / len(results)
            count[cause] += 1
            ceilings.append(ceiling)
            f1s.append(f1)
            if cause == "no true seed":
                no_seed_ceilings.append(ceiling)
        mean_c = sum(ceilings) / len(ceilings) if ceilings else None
        mean_f = sum(f1s) / len(f1s) if f1s else None
        rows.append({"build": label, "scenario": scenario, "tasks": len(results), "tasks_without_ceiling": missing,
                     "f_at_1": mean_f, "own_ceiling": mean_c,
                     "share": None if not mean_c or mean_f is None else mean_f / mean_c,
                     "gap": gap, "tasks_per_cause": count,
                     "no_true_seed_mean_ceiling": (sum(no_seed_ceilings) / len(no_seed_ceilings)
                                                   if no_seed_ceilings else None)})
    return rows


def markdown(rows: list[dict[str, Any]], method: str) -> str:
    def f(v: Any, spec: str = ".3f") -> str:
        return "-" if v is None else format(v, spec)

    head = ["build", "scenario", "tasks", f"{method} F@1", "own-C ceiling", "share",
            *[f"gap: {c} (tasks)" for c in CAUSES], "own ceiling of no-true-seed tasks"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["build"], r["scenario"], str(r["tasks"]), f(r["f_at_1"]), f(r["own_ceiling"]), f(r["share"], ".2f")]
        cells += [f"{r['gap'][c]:+.3f} ({r['tasks_per_cause'][c]})" for c in CAUSES]
        cells.append(f(r["no_true_seed_mean_ceiling"]))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="LABEL=DIR of a finished `deformap bench --run DIR`")
    parser.add_argument("--method", default="robust")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args(argv)
    rows: list[dict[str, Any]] = []
    for spec in args.runs:
        label, sep, folder = spec.partition("=")
        if not sep:
            parser.error(f"run {spec!r}: expected LABEL=DIR")
        try:
            rows += loss_rows(label, Path(folder), args.method)
        except (OSError, json.JSONDecodeError, KeyError) as exc:
            print(f"error: {folder}: cannot read the run's task files ({exc})", file=sys.stderr)
            return 2
    print(markdown(rows, args.method), end="")
    if args.out:
        write_json(args.out, {"method": args.method, "rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
