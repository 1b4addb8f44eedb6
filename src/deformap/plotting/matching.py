"""A matching figure like the paper's Fig. 1: the best hypothesis's merged map and, where ground
truth exists, the ground-truth alignment beside it.

Reference in red, query in orange, constraints as blue lines (a large circle at the seed
constraint, small circles at the constraints added by deformation); a legend says so, and what the
score in the title counts.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from deformap import scoring
from deformap.maps import Map

REFERENCE_COLOUR = "tab:red"
QUERY_COLOUR = "tab:orange"
CONSTRAINT_COLOUR = "tab:blue"
FALSE_COLOUR = "black"
"""A constraint whose two poses are not within the match radius in ground truth."""


SEED_MARKER_SIZE = 10
ADDED_MARKER_SIZE = 4


def score_note(radius_m: float) -> str:
    """What a hypothesis's score is, for a figure's legend (:func:`deformap.hypotheses.score_merged`)."""
    return (f"score = image correspondences (retrieved pairs) whose two poses lie within D = {radius_m:g} m "
            "of each other in the merged map")


def legend_handles(with_false: bool = False) -> list:
    """Legend entries of a matching panel: the maps, the seed and the added constraints."""
    from matplotlib.lines import Line2D

    handles = [
        Line2D([], [], color=REFERENCE_COLOUR, lw=1.5, label="reference map"),
        Line2D([], [], color=QUERY_COLOUR, lw=1.5, label="query map"),
        Line2D([], [], color=CONSTRAINT_COLOUR, lw=1.0, marker="o", mfc="none", ms=SEED_MARKER_SIZE,
               label="seed constraint (large circles)"),
        Line2D([], [], color=CONSTRAINT_COLOUR, lw=1.0, marker="o", mfc="none", ms=ADDED_MARKER_SIZE,
               label="constraints added by deformation (small circles)"),
    ]
    if with_false:
        handles.append(Line2D([], [], color=FALSE_COLOUR, lw=1.6, ls=(0, (4, 2)), marker="x", ms=6, mew=1.6,
                              label="false constraint: not true in ground truth (black, dashed, crosses)"))
    return handles


def _draw(ax, q_xy, r_xy, constraints, title, constraint_ok=None) -> None:
    ax.plot(r_xy[:, 0], r_xy[:, 1], color=REFERENCE_COLOUR, lw=1.5)
    ax.plot(q_xy[:, 0], q_xy[:, 1], color=QUERY_COLOUR, lw=1.5)
    for i, (q, r) in enumerate(np.asarray(constraints, dtype=np.int64).reshape(-1, 2)):
        ok = True if constraint_ok is None else bool(constraint_ok[i])
        # False constraints in black, thicker, dashed, with crosses and on top: told apart from the
        # true (blue, circles) at a glance even where many overlap.
        style = (dict(color=CONSTRAINT_COLOUR, lw=0.9, ls="-", zorder=3) if ok
                 else dict(color=FALSE_COLOUR, lw=1.6, ls=(0, (4, 2)), zorder=5))
        ax.plot([q_xy[q, 0], r_xy[r, 0]], [q_xy[q, 1], r_xy[r, 1]], **style)
        size = SEED_MARKER_SIZE if i == 0 else ADDED_MARKER_SIZE
        for x, y in (q_xy[q], r_xy[r]):
            if ok:
                ax.plot(x, y, "o", mfc="none", mec=style["color"], ms=size, mew=1.2, zorder=style["zorder"])
            else:
                ax.plot(x, y, "x", color=style["color"], ms=size + 2, mew=1.6, zorder=style["zorder"])
    ax.set_title(title, fontsize=10)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, lw=0.3)


def plot_match(path: str | Path, query: Map, reference: Map, merged_query: np.ndarray | None,
               merged_reference: np.ndarray | None, constraints: np.ndarray, title: str,
               radius_m: float = 10.0) -> None:
    """Write the figure to ``path`` (PNG, PDF or SVG by its extension). Without merged poses only the ground-truth panel is drawn.

    Where the maps have ground truth, a constraint is blue (circles) when its two poses are within
    ``radius_m`` in ground truth (a true correspondence), black, dashed and crossed when not, in
    both panels.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from deformap.plotting import save_figure

    has_gt = query.ground_truth is not None and reference.ground_truth is not None
    panels = int(merged_query is not None) + int(has_gt)
    if panels == 0:
        raise ValueError("nothing to plot: no merged poses and no ground truth")
    fig, axes = plt.subplots(1, panels, figsize=(5.5 * panels, 6.2), squeeze=False)
    # Which constraints are true, where ground truth tells: marked in both panels.
    ok = scoring.consistent(query.ground_truth, reference.ground_truth, constraints, radius_m) if has_gt else None
    k = 0
    if merged_query is not None and merged_reference is not None:
        _draw(axes[0, k], merged_query[:, :2], merged_reference[:, :2], constraints,
              f"{title}\nmerged map ({query.name} onto {reference.name}, reference frame)", ok)
        k += 1
    if has_gt:
        _draw(axes[0, k], query.ground_truth[:, :2], reference.ground_truth[:, :2], constraints,
              f"ground truth ({int(ok.sum())}/{len(ok)} constraints true within {radius_m:g} m)", ok)
    fig.legend(handles=legend_handles(with_false=has_gt), loc="lower center", ncol=3, fontsize=8, frameon=False,
               bbox_to_anchor=(0.5, 0.035))
    fig.text(0.5, 0.01, score_note(radius_m), ha="center", va="bottom", fontsize=8, color="0.25")
    fig.tight_layout(rect=(0, 0.12, 1, 1))
    save_figure(fig, path, dpi=110)
    plt.close(fig)
