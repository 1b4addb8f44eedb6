"""Figures (matplotlib, Agg backend): one module per kind of figure. Plotting never feeds back
into computation.

Every figure is written atomically (:func:`save_figure`) in the format its file name's extension
names (:data:`FIGURE_FORMATS`); an unknown extension is bad input, never PNG bytes under a PDF name.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from deformap.errors import OutputError

FIGURE_FORMATS = ("png", "pdf", "svg")
"""Figure formats by file extension (lower case)."""


def figure_format(path: str | os.PathLike[str]) -> str:
    """The figure format of ``path`` from its extension, or an :class:`OutputError`."""
    suffix = Path(path).suffix.lower().lstrip(".")
    if suffix not in FIGURE_FORMATS:
        shown = f"'.{suffix}'" if suffix else "no extension"
        raise OutputError(f"{path}: unknown figure format ({shown}); name the file .png, .pdf or .svg")
    return suffix


def save_figure(fig: Any, path: str | os.PathLike[str], dpi: int = 110) -> Path:
    """Write a matplotlib figure to ``path`` atomically, in the format of its extension."""
    from deformap.atomic import atomic_open

    fmt = figure_format(path)
    target = Path(path)
    with atomic_open(target, "wb") as handle:
        fig.savefig(handle, format=fmt, dpi=dpi)
    return target
