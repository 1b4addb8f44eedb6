"""One table over several finished benchmark runs: every method's F@1 and F@10 side by side with
the ceilings, per build and scenario, and our method's lead and share of the ceiling.

    PYTHONPATH=src python benchmarks/summary_table.py LABEL=DIR [LABEL=DIR ...] [--ours robust]
        [--anchors multiple,pcm,gnc] [--out FILE]

Each DIR is a benchmark run by ``deformap bench --run DIR`` (it reads ``DIR/results.json``, whose
``scenarios.<scenario>`` hold the method means and the ``diagnostics`` of docs/baselines.md).
Printed per build and scenario: F@1 of every method that ran (F@10 in brackets), the ceilings
(all true pairs of the configured front-end's C as loops; all ground-truth correspondences as
loops), ``lead`` = our F@1 minus the best anchor's, ``of ceiling`` = our F@1 over the
configured true-pairs-of-C ceiling, ``own ceiling`` = the ceiling on our own front-end's C (label
in brackets) and ``of own ceiling`` our F@1 over it (runs whose diagnostics carry
``ceiling_own_c``; else "-"), and our median
CPU seconds per task (the method alone, one core, retrieval excluded). ``--out`` writes the same
numbers as JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from deformap.atomic import write_json


def build_rows(label: str, results: dict[str, Any], ours: str, anchors: list[str]) -> list[dict[str, Any]]:
    """One row per scenario of a finished run's ``results.json`` (see the module docstring)."""
    rows = []
    for scenario, block in results.get("scenarios", {}).items():
        methods = block.get("methods", {})
        diagnostics = block.get("diagnostics", {})
        f1 = {m: e["f_measure"]["1"] for m, e in methods.items()}
        f10 = {m: e["f_measure"].get("10") for m, e in methods.items()}
        present = [a for a in anchors if a in f1]
        best_anchor = max(present, key=lambda a: f1[a]) if present else None
        ceiling = diagnostics.get("ceiling_true_c")
        row: dict[str, Any] = {
            "build": label, "scenario": scenario, "tasks": block.get("tasks"), "f_at_1": f1, "f_at_10": f10,
            "ceiling_true_c": ceiling, "ceiling_ground_truth": diagnostics.get("ceiling_ground_truth"),
            "best_anchor": best_anchor,
        }
        if ours in f1:
            row["lead"] = None if best_anchor is None else f1[ours] - f1[best_anchor]
            row["of_ceiling"] = f1[ours] / ceiling if ceiling else None
            # the fair share: against the ceiling on our own front-end's C (own_ceilings; runs since issue 23)
            own = (diagnostics.get("ceiling_own_c") or {}).get(ours) or {}
            row["own_front_end"] = own.get("front_end")
            row["ceiling_own_c"] = own.get("ceiling")
            row["of_own_ceiling"] = own.get("share")
            row["f10_gap"] = None if f10[ours] is None else f1[ours] - f10[ours]
            row["median_cpu_seconds"] = methods[ours].get("median_method_cpu_seconds")
        rows.append(row)
    return rows


def _fmt(value: Any, spec: str = ".3f") -> str:
    return "-" if value is None else format(value, spec)


def markdown(rows: list[dict[str, Any]], ours: str) -> str:
    """The rows as one Markdown table, methods in the order of the first row."""
    methods = list(rows[0]["f_at_1"]) if rows else []
    head = ["build", "scenario", *methods, "ceiling: true pairs of C", "ceiling: ground truth",
            f"{ours} lead", f"{ours} / ceiling", f"{ours}'s own C: ceiling", f"{ours} / own ceiling",
            f"{ours} F@1 - F@10", f"{ours} CPU s (median)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [r["build"], r["scenario"]]
        cells += [f"{_fmt(r['f_at_1'].get(m))} ({_fmt(r['f_at_10'].get(m), '.2f')})" for m in methods]
        cells += [_fmt(r["ceiling_true_c"]), _fmt(r["ceiling_ground_truth"]), _fmt(r.get("lead"), "+.3f"),
                  _fmt(r.get("of_ceiling"), ".2f"),
                  "-" if r.get("ceiling_own_c") is None else f"{r['ceiling_own_c']:.3f} ({r['own_front_end']})",
                  _fmt(r.get("of_own_ceiling"), ".2f"), _fmt(r.get("f10_gap"), "+.3f"),
                  _fmt(r.get("median_cpu_seconds"), ".2f")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="LABEL=DIR of a finished `deformap bench --run DIR`")
    parser.add_argument("--ours", default="robust")
    parser.add_argument("--anchors", default="multiple,pcm,gnc")
    parser.add_argument("--out", type=Path)
    args = parser.parse_args(argv)
    rows: list[dict[str, Any]] = []
    for spec in args.runs:
        label, sep, folder = spec.partition("=")
        if not sep:
            parser.error(f"run {spec!r}: expected LABEL=DIR")
        path = Path(folder) / "results.json"
        try:
            results = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            print(f"error: {path}: cannot read the run's results ({exc})", file=sys.stderr)
            return 2
        rows += build_rows(label, results, args.ours, [a for a in args.anchors.split(",") if a])
    print(markdown(rows, args.ours), end="")
    if args.out:
        write_json(args.out, {"ours": args.ours, "anchors": args.anchors.split(","), "rows": rows})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
