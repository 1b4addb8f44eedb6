"""Figure of the synthetic campus: the road network in grey and each session's true route in colour."""

from __future__ import annotations

from pathlib import Path

SESSION_COLOURS = ("tab:green", "tab:purple", "tab:blue", "tab:cyan")
"""Colours of the four sessions, in session order (the paper's Fig. H uses green, purple, blue, light blue)."""


def plot_world(world: object, path: str | Path, title: str | None = None) -> Path:
    """Write a PNG of ``world`` (a :class:`deformap.synthetic.world.World`) to ``path``.

    Roads are grey; each session's ground-truth route (world frame, metres) is drawn in its own
    colour (later sessions thinner, on top) with its start (circle) and end (square) marked; axes are equal and in metres.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from deformap.plotting import save_figure

    roads = world.roads  # type: ignore[attr-defined]
    sessions = world.sessions  # type: ignore[attr-defined]
    fig, ax = plt.subplots(figsize=(10, 8), dpi=120)
    for k, road in enumerate(roads.roads):
        ax.plot(road.points[:, 0], road.points[:, 1], color="0.85", lw=9, solid_capstyle="round",
                zorder=1, label="roads" if k == 0 else None)
    n = max(len(sessions), 1)
    for k, (name, session) in enumerate(sessions.items()):
        gt = session.ground_truth
        colour = SESSION_COLOURS[k % len(SESSION_COLOURS)]
        label = f"{name}: {len(session)} poses, {session.length_m() / 1000:.2f} km"
        # Later sessions are drawn thinner on top, so shared streets show every session's colour.
        width = 1.2 + 4.8 * (n - 1 - k) / max(n - 1, 1)
        ax.plot(gt[:, 0], gt[:, 1], color=colour, lw=width, zorder=2 + k, label=label,
                solid_capstyle="butt")
        ax.plot(gt[0, 0], gt[0, 1], marker="o", color=colour, ms=7, mec="k", zorder=10)
        ax.plot(gt[-1, 0], gt[-1, 1], marker="s", color=colour, ms=6, mec="k", zorder=10)
        # An arrow a little after the start shows the driving direction.
        i = min(40, len(gt) - 1)
        ax.annotate("", xy=(gt[i, 0], gt[i, 1]), xytext=(gt[max(i - 15, 0), 0], gt[max(i - 15, 0), 1]),
                    arrowprops={"arrowstyle": "->", "color": colour, "lw": 1.5}, zorder=10)
    nodes = roads.nodes
    ax.scatter(nodes[:, 0], nodes[:, 1], s=12, color="0.55", zorder=1.5, label="road junctions")
    # Legend keys for the markers (drawn once, off the data), so the figure explains itself.
    ax.plot([], [], ls="none", marker="o", color="white", mec="k", ms=7, label="start of a session")
    ax.plot([], [], ls="none", marker="s", color="white", mec="k", ms=6, label="end of a session")
    ax.plot([], [], color="k", lw=0, marker=r"$\rightarrow$", ms=12, label="driving direction")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"synthetic campus (seed {world.seed}): ground-truth routes")  # type: ignore[attr-defined]
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False)
    pad = 40.0
    lo, hi = nodes.min(axis=0) - pad, nodes.max(axis=0) + pad
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.grid(True, color="0.93", lw=0.5)
    fig.tight_layout()
    target = Path(path)
    save_figure(fig, target, dpi=120)
    plt.close(fig)
    return target
