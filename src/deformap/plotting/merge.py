"""Figures of a multi-session merge: the sessions in the merged frame, and the session graph.

Both take plain arrays and dicts (no file reading) and write a PNG atomically.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray


def _save(fig: Any, path: str | Path) -> Path:
    from deformap.atomic import atomic_open

    with atomic_open(path, "wb") as handle:
        fig.savefig(handle, format="png")
    return Path(path)


COMPONENT_GAP = 0.15
"""Gap between two unlinked components' drawings, as a share of the widest one's extent."""


def plot_merged_sessions(poses: dict[str, NDArray[np.float64]], path: str | Path, title: str | None = None,
                         components: Sequence[Sequence[str]] | None = None) -> Path:
    """Every session's merged trajectory (metres), one colour per session.

    ``components``: the groups of linked sessions (``merge.json``'s ``joint.components``). The
    first is drawn in the common frame (the first session's); every other one has its own frame,
    unrelated to the first, so it is shifted to the right of the previous one, boxed and labelled
    ("component k, own frame"), never drawn over it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    components = [list(c) for c in (components or [list(poses)])]
    fig, ax = plt.subplots(figsize=(9 + 2.5 * (len(components) - 1), 8), dpi=110)
    cmap = plt.get_cmap("tab20" if len(poses) > 10 else "tab10")
    colour = {name: cmap(k % cmap.N) for k, name in enumerate(poses)}
    spans = [np.ptp(np.concatenate([poses[n][:, 0] for n in c])) for c in components]
    gap = COMPONENT_GAP * max(max(spans), 1.0)
    right = None
    for k, component in enumerate(components):
        xy = np.concatenate([poses[n][:, :2] for n in component])
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        shift = np.zeros(2) if right is None else np.array([right + gap - lo[0], 0.0])
        for name in component:
            p = poses[name][:, :2] + shift
            ax.plot(p[:, 0], p[:, 1], color=colour[name], lw=1.4, label=f"{name} ({len(p)} poses)")
            ax.plot(p[0, 0], p[0, 1], marker="o", color=colour[name], mec="k", ms=6)
        if len(components) > 1:
            ax.add_patch(Rectangle(lo + shift - 0.02 * gap, *(hi - lo + 0.04 * gap), fill=False, ls=":", ec="0.4"))
            label = "component 0 (common frame)" if k == 0 else f"component {k} (own frame, not linked)"
            ax.text(lo[0] + shift[0], hi[1] + 0.05 * gap, label + ": " + ", ".join(component), fontsize=8, va="bottom")
        right = hi[0] + shift[0]
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m), frame of the first session" + ("; other components shifted" if len(components) > 1 else ""))
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"{len(poses)} sessions in the merged frame, {len(components)} component(s) (circle: start)")
    ax.legend(fontsize=7, loc="best", ncol=2 if len(poses) > 8 else 1)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    try:
        return _save(fig, path)
    finally:
        plt.close(fig)


def plot_session_graph(names: Sequence[str], pairs: Sequence[dict[str, Any]], path: str | Path) -> Path:
    """Sessions on a circle; a line per unordered pair of sessions with an accepted direction
    (width: loops the joint solve kept), labelled "kept / dropped" loops in a white box at the
    line's middle; red when the never-worse check dropped the link; a dashed grey one per pair
    tried and rejected both ways; a session's own accepted revisits as a green ring with their
    counts under its name. Pairs never tried (not selected by the fleet index) have no line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(names)
    angle = 2 * np.pi * np.arange(n) / max(n, 1) + np.pi / 2
    xy = {name: (np.cos(a), np.sin(a)) for name, a in zip(names, angle)}
    kept: dict[frozenset[str], int] = {}
    dropped: dict[frozenset[str], int] = {}
    vetoed: set[frozenset[str]] = set()
    tried: set[frozenset[str]] = set()
    self_counts: dict[str, tuple[int, int]] = {}
    for p in pairs:
        key = frozenset((p["query"], p["reference"]))
        k_, d_ = int(p.get("joint_kept", p.get("consistent_loops") or 0) or 0), int(p.get("joint_dropped") or 0)
        if p["query"] == p["reference"]:
            if p["accepted"]:
                self_counts[p["query"]] = (k_, d_)
            continue
        tried.add(key)
        if p["accepted"]:
            kept[key] = kept.get(key, 0) + k_
            dropped[key] = dropped.get(key, 0) + d_
            if p.get("never_worse"):
                vetoed.add(key)
    fig, ax = plt.subplots(figsize=(8, 8), dpi=110)
    top = max(kept.values(), default=1) or 1
    for key in sorted(tried, key=sorted):
        a, b = sorted(key)
        (x0, y0), (x1, y1) = xy[a], xy[b]
        if key in kept:
            colour = "tab:red" if key in vetoed else "tab:blue"
            ax.plot([x0, x1], [y0, y1], color=colour, lw=1.0 + 5.0 * kept[key] / top, zorder=2, alpha=0.8,
                    ls=":" if key in vetoed and not kept[key] else "-")
            label = "dropped (never worse)" if key in vetoed and not kept[key] else f"{kept[key]} / {dropped[key]}"
            ax.text((x0 + x1) / 2, (y0 + y1) / 2, label, fontsize=7, color=colour,
                    ha="center", va="center", zorder=4,
                    bbox=dict(boxstyle="round,pad=0.15", fc="white", ec=colour, lw=0.5))
        else:
            ax.plot([x0, x1], [y0, y1], color="0.8", lw=0.6, ls="--", zorder=1)
    for name in names:
        x, y = xy[name]
        ok = name in self_counts
        ax.scatter([x], [y], s=700, color="white", edgecolors="tab:green" if ok else "k",
                   linewidths=3 if ok else 1, zorder=5)
        ax.text(x, y, name, ha="center", va="center", fontsize=8, zorder=6)
        if ok:
            ax.text(1.17 * x, 1.17 * y, f"{self_counts[name][0]} / {self_counts[name][1]}", ha="center", va="center",
                    fontsize=7, color="tab:green", zorder=6)
    ax.set_title("session graph: accepted pairs (blue; label: loops kept / dropped by the joint solve),\n"
                 "dropped by the never-worse check (red), rejected (dashed); green ring: own revisits", fontsize=9)
    ax.set_xlim(-1.35, 1.35)
    ax.set_ylim(-1.35, 1.35)
    ax.set_aspect("equal")
    ax.axis("off")
    fig.tight_layout()
    try:
        return _save(fig, path)
    finally:
        plt.close(fig)
