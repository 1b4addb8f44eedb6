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


def plot_merged_sessions(poses: dict[str, NDArray[np.float64]], path: str | Path, title: str | None = None) -> Path:
    """Every session's merged trajectory (common frame, metres), one colour per session."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 8), dpi=110)
    cmap = plt.get_cmap("tab20" if len(poses) > 10 else "tab10")
    for k, (name, p) in enumerate(poses.items()):
        colour = cmap(k % cmap.N)
        ax.plot(p[:, 0], p[:, 1], color=colour, lw=1.4, label=f"{name} ({len(p)} poses)")
        ax.plot(p[0, 0], p[0, 1], marker="o", color=colour, mec="k", ms=6)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m), frame of the first session")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"{len(poses)} sessions in the merged frame (circle: start)")
    ax.legend(fontsize=7, loc="best", ncol=2 if len(poses) > 8 else 1)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    try:
        return _save(fig, path)
    finally:
        plt.close(fig)


def plot_session_graph(names: Sequence[str], pairs: Sequence[dict[str, Any]], path: str | Path) -> Path:
    """Sessions on a circle; a line per unordered pair of sessions with an accepted direction
    (width: consistent loops), a dashed grey one per pair tried and rejected both ways; a
    session's own accepted revisits as a ring on its node."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(names)
    angle = 2 * np.pi * np.arange(n) / max(n, 1) + np.pi / 2
    xy = {name: (np.cos(a), np.sin(a)) for name, a in zip(names, angle)}
    loops: dict[frozenset[str], int] = {}
    tried: set[frozenset[str]] = set()
    self_ok: set[str] = set()
    for p in pairs:
        key = frozenset((p["query"], p["reference"]))
        if p["query"] == p["reference"]:
            if p["accepted"]:
                self_ok.add(p["query"])
            continue
        tried.add(key)
        if p["accepted"]:
            loops[key] = loops.get(key, 0) + int(p.get("consistent_loops") or 0)
    fig, ax = plt.subplots(figsize=(7, 7), dpi=110)
    top = max(loops.values(), default=1)
    for key in tried:
        a, b = sorted(key)
        (x0, y0), (x1, y1) = xy[a], xy[b]
        if key in loops:
            ax.plot([x0, x1], [y0, y1], color="tab:blue", lw=1.0 + 5.0 * loops[key] / top, zorder=2)
            ax.text((x0 + x1) / 2, (y0 + y1) / 2, str(loops[key]), fontsize=7, color="tab:blue", zorder=4)
        else:
            ax.plot([x0, x1], [y0, y1], color="0.8", lw=0.6, ls="--", zorder=1)
    for name in names:
        x, y = xy[name]
        ax.scatter([x], [y], s=600, color="white", edgecolors="tab:green" if name in self_ok else "k",
                   linewidths=3 if name in self_ok else 1, zorder=5)
        ax.text(x, y, name, ha="center", va="center", fontsize=8, zorder=6)
    ax.set_title("session graph: accepted pairs (blue, loops), rejected (dashed);\n"
                 "green ring: own revisits accepted", fontsize=9)
    ax.set_xlim(-1.3, 1.3)
    ax.set_ylim(-1.3, 1.3)
    ax.set_aspect("equal")
    ax.axis("off")
    fig.tight_layout()
    try:
        return _save(fig, path)
    finally:
        plt.close(fig)
