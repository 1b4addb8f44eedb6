"""Task functions that fail on purpose, importable by worker processes (tests of the runner's
error handling: a function defined in a test module may not be importable in a worker)."""

from __future__ import annotations

from deformap.errors import MapFileError


def raise_map_error(task: object) -> dict:
    """Fail like a corrupt map file named after ``task``."""
    raise MapFileError(f"maps/{task}.npz", "descriptors", "truncated archive")


def raise_unpicklable(task: object) -> dict:
    """Fail with an exception whose class cannot be pickled (defined in a function)."""
    class Local(Exception):
        pass

    raise Local(f"task {task} went wrong")
