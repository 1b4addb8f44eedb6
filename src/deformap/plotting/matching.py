"""A matching figure like the paper's Fig. 1: the best hypothesis's merged map and, where ground
truth exists, the ground-truth alignment beside it.

Reference in red, query in orange, constraints as blue lines (a large circle at the seed
constraint, small circles at the constraints added by deformation).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from deformap import scoring
from deformap.maps import Map

REFERENCE_COLOUR = "tab:red"
QUERY_COLOUR = "tab:orange"
CONSTRAINT_COLOUR = "tab:blue"


def _draw(ax, q_xy, r_xy, constraints, title, constraint_ok=None) -> None:
    ax.plot(r_xy[:, 0], r_xy[:, 1], color=REFERENCE_COLOUR, lw=1.5, label="reference")
    ax.plot(q_xy[:, 0], q_xy[:, 1], color=QUERY_COLOUR, lw=1.5, label="query")
    for i, (q, r) in enumerate(np.asarray(constraints, dtype=np.int64).reshape(-1, 2)):
        ok = True if constraint_ok is None else bool(constraint_ok[i])
        style = dict(color=CONSTRAINT_COLOUR if ok else "0.5", lw=1.0, ls="-" if ok else "--")
        ax.plot([q_xy[q, 0], r_xy[r, 0]], [q_xy[q, 1], r_xy[r, 1]], **style)
        size = 10 if i == 0 else 4
        for x, y in (q_xy[q], r_xy[r]):
            ax.plot(x, y, "o", mfc="none", mec=style["color"], ms=size, mew=1.2)
    ax.set_title(title, fontsize=10)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, lw=0.3)


def plot_match(path: str | Path, query: Map, reference: Map, merged_query: np.ndarray | None,
               merged_reference: np.ndarray | None, constraints: np.ndarray, title: str,
               radius_m: float = 10.0) -> None:
    """Write the figure to ``path`` (PNG, PDF or SVG by its extension). Without merged poses only the ground-truth panel is drawn.

    In the ground-truth panel a constraint is blue when its two poses are within ``radius_m`` in
    ground truth (a true correspondence), grey and dashed when not.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from deformap.plotting import save_figure

    has_gt = query.ground_truth is not None and reference.ground_truth is not None
    panels = int(merged_query is not None) + int(has_gt)
    if panels == 0:
        raise ValueError("nothing to plot: no merged poses and no ground truth")
    fig, axes = plt.subplots(1, panels, figsize=(5.5 * panels, 5.0), squeeze=False)
    k = 0
    if merged_query is not None and merged_reference is not None:
        _draw(axes[0, k], merged_query[:, :2], merged_reference[:, :2], constraints, title)
        axes[0, k].legend(loc="best", fontsize=8)
        k += 1
    if has_gt:
        ok = scoring.consistent(query.ground_truth, reference.ground_truth, constraints, radius_m)
        _draw(axes[0, k], query.ground_truth[:, :2], reference.ground_truth[:, :2], constraints,
              f"ground truth ({int(ok.sum())}/{len(ok)} constraints true)", ok)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
