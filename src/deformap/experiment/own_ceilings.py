"""Each method judged against the ceiling on its own C (issue 23, "fair ceilings").

``ceiling_true_c`` (:mod:`deformap.experiment.accuracy`) is the F of the merged graph solved with
every true pair of the *configured* front-end's C as a loop. A method on another front-end (robust
on ``sequence``) has another C, and its share of that ceiling says little. This module adds, per
task, the same ceiling for every front-end the task ran (``ceiling_true_c_by_front_end``:
``{front_end: F}``, dict-valued, so ``--methods X --resume`` adds X's front-end beside the others),
and over a scenario's tasks, per method, the mean ceiling on its own front-end's C and its F@1's
share of it.

Aggregate keys (beside :func:`deformap.experiment.accuracy.aggregate_diagnostics`' ones):
``ceiling_true_c_by_front_end`` (mean per front-end over the tasks that have it), ``ceiling_own_c``
(per method: ``{"front_end", "ceiling", "f_at_1", "share", "tasks_without_ceiling"}``, share = mean
F@1 / mean ceiling on that C over the tasks with a ceiling: a ceiling whose solve failed is left
out with its task, and counted; None when the ceiling is 0 or some task was run before its
front-end's ceiling existed).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from deformap.experiment import accuracy  # a module: its names are read at call time (import order)
from deformap.experiment.diagnostics import register_diagnostic

if TYPE_CHECKING:
    from deformap.experiment.judged import JudgedTask

BY_FRONT_END = "ceiling_true_c_by_front_end"
OWN = "ceiling_own_c"


@register_diagnostic(BY_FRONT_END)
def ceiling_true_c_by_front_end(judged: JudgedTask) -> dict[str, float | None]:
    """Per front-end the task ran: F with every true pair of its C as a loop (None: the solve failed)."""
    task = judged.input
    out: dict[str, float | None] = {}
    for name, retrieval in judged.retrievals.items():
        pairs = np.asarray(retrieval.pairs, dtype=np.int64).reshape(-1, 2)  # sorted by descriptor distance
        out[name] = accuracy.ceiling_f(task.query, task.reference,
                                       pairs[accuracy.true_pairs(task.query, task.reference, pairs, task.config)], task.config)
    return out


def own_ceilings(results: Sequence[Mapping[str, Any]], methods: Sequence[str]) -> dict[str, Any]:
    """The aggregate keys of the module docstring over one scenario's task results (``{}`` when no
    result carries ``ceiling_true_c_by_front_end``: a run before it existed)."""
    per_task = [(r.get("diagnostics") or {}).get(BY_FRONT_END) for r in results]
    if not results or all(d is None for d in per_task):
        return {}
    front_ends = sorted({fe for d in per_task if d for fe in d})
    by_fe: dict[str, float | None] = {}
    for fe in front_ends:
        values = [d[fe] for d in per_task if d and d.get(fe) is not None]
        by_fe[fe] = float(np.mean(values)) if values else None
    own: dict[str, dict[str, Any]] = {}
    for m in methods:
        entries = [r["methods"].get(m) for r in results]
        if any(e is None for e in entries):
            continue
        fes = {e.get("front_end") for e in entries}
        fe = fes.pop() if len(fes) == 1 else None
        f1s = [float(e["f_measure"]["1"]) for e in entries]
        # a task run before this front-end's ceiling existed: no fair share; a ceiling whose solve
        # failed (None): left out of the mean with its task's F@1, and counted
        complete = fe is not None and all(d is not None and fe in d for d in per_task)
        kept = [(d[fe], f) for d, f in zip(per_task, f1s) if complete and d[fe] is not None]  # type: ignore[index]
        ceiling = float(np.mean([c for c, _ in kept])) if kept else None
        f1_kept = float(np.mean([f for _, f in kept])) if kept else None
        own[m] = {"front_end": fe, "ceiling": ceiling, "f_at_1": float(np.mean(f1s)),
                  "share": f1_kept / ceiling if ceiling and f1_kept is not None else None,
                  "tasks_without_ceiling": sum(d is None or fe is None or d.get(fe) is None for d in per_task)}
    return {BY_FRONT_END: by_fe, OWN: own}


def own_ceilings_markdown(diag: Mapping[str, Any]) -> str:
    """The per-front-end ceilings and each method's share of its own as Markdown ('' without them)."""
    by_fe, own = diag.get(BY_FRONT_END), diag.get(OWN)
    if not by_fe or not own:
        return ""

    def f(v: float | None, spec: str = ".3f") -> str:
        return "-" if v is None else format(v, spec)

    lines = ["Ceiling per front-end (mean F with all true pairs of that front-end's C as loops): "
             + ", ".join(f"{fe} **{f(v)}**" for fe, v in by_fe.items()) + ".", "",
             "| method | front-end (its C) | F@1 | ceiling on its own C | share of it |", "|---|---|---|---|---|"]
    for m, e in own.items():
        missing = f" ({e['tasks_without_ceiling']} task(s) without it)" if e["tasks_without_ceiling"] else ""
        lines.append(f"| {m} | {e['front_end'] or 'mixed'} | {f(e['f_at_1'])} | {f(e['ceiling'])}{missing} | "
                     f"{f(e['share'], '.2f')} |")
    return "\n".join(lines) + "\n"
