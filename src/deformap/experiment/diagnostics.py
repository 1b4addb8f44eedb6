"""Per-task diagnostics: extra facts about one judged task, computed by the task runner.

A diagnostic is a function of the live :class:`~deformap.experiment.runner.JudgedTask` (its maps,
each front-end's retrieval, each method's ranked hypotheses and their qualities) returning a
JSON-ready value; it is registered once and its value lands in every task result under
``diagnostics[name]``::

    @register_diagnostic("correspondences_in_range")
    def in_range(judged): ...

Diagnostics are computed in the worker, beside the methods, so they may read anything the task
had in memory without it being written to disk.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from deformap.experiment.runner import JudgedTask

TaskDiagnostic = Callable[["JudgedTask"], Any]

_DIAGNOSTICS: dict[str, TaskDiagnostic] = {}


def register_diagnostic(name: str) -> Callable[[TaskDiagnostic], TaskDiagnostic]:
    """Decorator registering a per-task diagnostic under ``name``; returns the function unchanged."""
    if name in _DIAGNOSTICS:
        raise ValueError(f"diagnostic {name!r} is already registered")

    def decorate(function: TaskDiagnostic) -> TaskDiagnostic:
        _DIAGNOSTICS[name] = function
        return function

    return decorate


def unregister_diagnostic(name: str) -> None:
    """Remove a registered diagnostic (for tests)."""
    _DIAGNOSTICS.pop(name, None)


def diagnostic_names() -> tuple[str, ...]:
    """The registered diagnostics, in registration order."""
    return tuple(_DIAGNOSTICS)


def compute_diagnostics(judged: JudgedTask) -> dict[str, Any]:
    """Every registered diagnostic of one judged task, by name."""
    return {name: function(judged) for name, function in _DIAGNOSTICS.items()}


@register_diagnostic("correspondence_precision")
def correspondence_precision(judged: JudgedTask) -> dict[str, float | None]:
    """Per front-end: the fraction of the image correspondences C within D in ground truth."""
    from deformap.retrieval import ground_truth_precision

    task = judged.input
    return {name: ground_truth_precision(task.query.ground_truth, task.reference.ground_truth, r.pairs,
                                         task.config.match_radius_m)
            for name, r in judged.retrievals.items()}


# The diagnostics of where accuracy is lost (oracle, ceilings, loss attribution) register themselves.
from deformap.experiment import accuracy  # noqa: E402,F401
from deformap.experiment import own_ceilings  # noqa: E402,F401
