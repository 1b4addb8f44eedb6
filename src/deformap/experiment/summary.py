"""Means over tasks and the one P/R/F table writer (demo, benchmark report, command line).

>>> row = {"precision": {"1": 0.5}, "recall": {"1": 0.25}, "f_measure": {"1": 1 / 3},
...        "hypotheses_per_task": 10.0, "seconds_per_task": 0.5}
>>> print(prf_table([("naive", row)], (1,)), end="")
| method | P@1 | R@1 | F@1 | hyp./task | s/task |
|---|---|---|---|---|---|
| naive | 0.50 | 0.25 | 0.33 | 10 | 0.50 |
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from deformap.evaluation import TopXSummary, mean_summaries

MEASURES = (("P", "precision"), ("R", "recall"), ("F", "f_measure"))
"""Column prefix and result key of the three quality measures, in table order."""


def _summary(entry: Mapping[str, Any]) -> TopXSummary:
    return TopXSummary(
        precision={k: float(v) for k, v in entry["precision"].items()},
        recall={k: float(v) for k, v in entry["recall"].items()},
        f_measure={k: float(v) for k, v in entry["f_measure"].items()},
    )


def _mean(values: list[float]) -> float:
    return float(np.mean(values)) if values else 0.0


def method_means(results: Sequence[Mapping[str, Any]], methods: Sequence[str]) -> dict[str, dict[str, Any]]:
    """Per method, the mean over task results (records of the task runner) of P, R and F at each X,
    and of hypotheses, seconds, solves and failed solves per task."""
    out: dict[str, dict[str, Any]] = {}
    for m in methods:
        entries = [r["methods"][m] for r in results]
        solves = [e.get("solves", 0) for e in entries]
        solve_seconds = float(np.sum([e.get("solve_seconds", 0.0) for e in entries]))
        out[m] = {
            **(mean_summaries([_summary(e) for e in entries]).to_dict() if entries else {}),
            "hypotheses_per_task": _mean([e["hypotheses"] for e in entries]),
            "seconds_per_task": _mean([e["seconds"] for e in entries]),
            "solves_per_task": _mean(solves),
            "seconds_per_solve": solve_seconds / sum(solves) if sum(solves) else 0.0,
            "failed_per_task": _mean([e.get("failed", 0) for e in entries]),
        }
        cpu = [e["method_cpu_seconds"] for e in entries if "method_cpu_seconds" in e]
        if cpu:
            out[m]["median_method_cpu_seconds"] = float(np.median(cpu))
    return out


def _cell(value: Any, fmt: str) -> str:
    return "" if value is None else format(value, fmt)


def prf_table(rows: Sequence[tuple[str, Mapping[str, Any]]], top_x: Sequence[int | str]) -> str:
    """The P/R/F table in Markdown: one row per (label, entry), P, R and F at each X, then
    hypotheses and seconds per task (wall, retrieval included), and, where any entry has it, the
    median CPU seconds of the method alone (blank where an entry lacks a value, or lacks an X)."""
    xs = [str(x) for x in top_x]
    cpu = any("median_method_cpu_seconds" in entry for _, entry in rows)
    head = ["method"] + [f"{p}@{x}" for p, _ in MEASURES for x in xs] + ["hyp./task", "s/task"]
    head += ["method CPU s (median)"] if cpu else []
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, entry in rows:
        cells = [label] + [_cell(entry.get(key, {}).get(x), ".2f") for _, key in MEASURES for x in xs]
        cells += [_cell(entry.get("hypotheses_per_task"), ".0f"), _cell(entry.get("seconds_per_task"), ".2f")]
        cells += [_cell(entry.get("median_method_cpu_seconds"), ".2f")] if cpu else []
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
