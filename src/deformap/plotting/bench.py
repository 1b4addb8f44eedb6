"""Benchmark figures: per-task F@1 (the paper's Figs. D and E), its x axis naming the session
pairs, and a paged gallery of example tasks (one per session pair), each row one panel per method
plus the ground truth (the paper's Fig. B for its three methods), axes in metres, with a legend.

The functions take task results (the benchmark's per-task JSON records) and arrays; they load
no files."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from deformap.plotting import save_figure  # noqa: E402

METHOD_STYLE = {"naive": ("tab:gray", "o"), "single": ("tab:blue", "s"), "multiple": ("tab:red", "^")}
"""The paper's three methods keep their colours across figures; other methods take the next free ones."""
_MORE_COLOURS = ("tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan", "black")
_MORE_MARKERS = ("D", "v", "P", "X", "<", ">", "*")
QUERY_COLOUR = "tab:orange"
REFERENCE_COLOUR = "firebrick"
LINK_COLOUR = "tab:blue"


def method_styles(methods: Sequence[str]) -> dict[str, tuple[str, str]]:
    """(colour, marker) per method: the paper's three fixed, the others in turn."""
    out: dict[str, tuple[str, str]] = {}
    k = 0
    for m in methods:
        if m in METHOD_STYLE:
            out[m] = METHOD_STYLE[m]
        else:
            out[m] = (_MORE_COLOURS[k % len(_MORE_COLOURS)], _MORE_MARKERS[k % len(_MORE_MARKERS)])
            k += 1
    return out


def plot_per_task_f1(results: list[dict[str, Any]], scenario: str, path: Path, methods: Sequence[str]) -> Path:
    """One point per task and method: F-measure of the top-ranked hypothesis (F@1)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(9, 3.6))
    x = np.arange(len(results))
    for method, (colour, marker) in method_styles(methods).items():
        y = [r["methods"][method]["f_measure"]["1"] for r in results if method in r["methods"]]
        if len(y) == len(results):
            ax.scatter(x, y, s=16, c=colour, marker=marker, label=method, alpha=0.8)
    pairs = [(r["task"].get("query_session"), r["task"].get("reference_session")) for r in results]
    starts = [k for k in range(len(pairs)) if k == 0 or pairs[k] != pairs[k - 1]]
    for k in starts[1:]:
        ax.axvline(k - 0.5, color="0.85", lw=0.8, zorder=0)
    ends = starts[1:] + [len(pairs)]
    ax.set_xticks([(a + b - 1) / 2 for a, b in zip(starts, ends)])
    ax.set_xticklabels([f"{pairs[a][0]}->{pairs[a][1]}" for a in starts], fontsize=7,
                       rotation=30 if len(starts) > 6 else 0, ha="right" if len(starts) > 6 else "center")
    ax.set_xlim(-0.5, max(len(pairs), 1) - 0.5)
    ax.set_xlabel("tasks by session pair (query session -> reference session)")
    ax.set_ylabel("F-measure of the top hypothesis")
    ax.set_ylim(-0.03, 1.22)  # headroom for the legend above the points
    ax.set_yticks([0.0, 0.2, 0.4, 0.6, 0.8, 1.0])
    ax.set_title(f'Map-matching quality per task ("{scenario} map" scenario)')
    ax.legend(loc="upper center", ncol=min(len(methods), 6), fontsize=8, frameon=False)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


GALLERY_TASKS_PER_PAGE = 3
"""Tasks (rows) per gallery page; a benchmark with more session pairs gets more pages."""
LINK_EVERY = 10
"""Every 10th pose correspondence is drawn as a link, so the panels stay readable."""


def gallery_legend_handles() -> list[Any]:
    """Legend entries shared by every gallery panel."""
    from matplotlib.lines import Line2D

    return [
        Line2D([], [], color=REFERENCE_COLOUR, lw=1.2, label="reference map"),
        Line2D([], [], color=QUERY_COLOUR, lw=1.2, label="query map"),
        Line2D([], [], color=LINK_COLOUR, lw=0.8, alpha=0.6, label=f"pose correspondences (every {LINK_EVERY}th)"),
        Line2D([], [], color="black", lw=0, marker="o", mfc="none", ms=9, label="seed constraint"),
        Line2D([], [], color="black", lw=0, marker="o", mfc="none", ms=4, label="constraints added by deformation"),
    ]


def _draw(ax: Any, q: np.ndarray, r: np.ndarray, corr: np.ndarray, title: str,
          constraints: np.ndarray | None = None) -> None:
    """One panel: both maps (metres, the reference's first-pose frame), every 10th correspondence
    link, and the hypothesis's constraints (seed large, added small)."""
    ax.plot(r[:, 0], r[:, 1], color=REFERENCE_COLOUR, lw=1.2)
    ax.plot(q[:, 0], q[:, 1], color=QUERY_COLOUR, lw=1.2)
    qi = np.flatnonzero(corr >= 0)[::LINK_EVERY]
    if qi.size:
        seg_x = np.stack([q[qi, 0], r[corr[qi], 0]])
        seg_y = np.stack([q[qi, 1], r[corr[qi], 1]])
        ax.plot(seg_x, seg_y, color=LINK_COLOUR, lw=0.7, alpha=0.6)
    if constraints is not None and len(constraints):
        c = np.asarray(constraints, dtype=np.int64).reshape(-1, 2)
        for k, (qi_, ri_) in enumerate(c):
            size = 9 if k == 0 else 4
            ax.plot([q[qi_, 0], r[ri_, 0]], [q[qi_, 1], r[ri_, 1]], color="black", lw=0.8)
            ax.plot([q[qi_, 0], r[ri_, 0]], [q[qi_, 1], r[ri_, 1]], "o", mfc="none", mec="black", ms=size, mew=1.0)
    ax.set_title(title, fontsize=9, pad=3)
    ax.set_aspect("equal", adjustable="datalim")
    ax.tick_params(labelsize=7)
    ax.grid(True, lw=0.3, color="0.85")


def pick_gallery(results: list[dict[str, Any]], count: int | None = None) -> list[dict[str, Any]]:
    """One task per session pair (the first of each), in manifest order; all pairs unless
    ``count`` caps them (then further tasks fill up when there are fewer pairs than ``count``)."""
    seen: set[tuple[Any, Any]] = set()
    out = []
    for r in results:
        key = (r["task"].get("query_session"), r["task"].get("reference_session"))
        if key in seen:
            continue
        seen.add(key)
        out.append(r)
        if count is not None and len(out) == count:
            break
    if count is not None and len(out) < count:  # fewer session pairs than panels: fill with further tasks
        out += [r for r in results if r not in out][: count - len(out)]
    return out


def _task_title(r: dict[str, Any], seed: Any) -> str:
    t = r["task"]
    return (f"task {r.get('id', t.get('id'))}: query session {t.get('query_session')} -> reference session "
            f"{t.get('reference_session')} ({t.get('scenario')} scenario, "
            f"{t.get('query_poses', '?')} / {t.get('reference_poses', '?')} poses, build seed {seed})")


def plot_gallery(results: list[dict[str, Any]], ground_truth: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]],
                 path: Path, methods: Sequence[str], seed: Any = None,
                 tasks_per_page: int = GALLERY_TASKS_PER_PAGE) -> list[Path]:
    """Example tasks, one row each: one panel per method (its top hypothesis) and the ground truth.

    Axes are in metres in the frame of the reference map's first pose. Each panel's title gives
    the method, F@1, the top hypothesis's score and its number of constraints added by
    deformation; each row names the task, its sessions and scenario and the build seed. With more
    than ``tasks_per_page`` tasks the gallery is paged: ``path`` for the first page, then
    ``<stem>_2<suffix>``, ``<stem>_3<suffix>``, ...; returns the pages written.

    Args:
        results: task results, as many as ``ground_truth`` (see :func:`pick_gallery`).
        ground_truth: per task (query poses, reference poses, correspondences): the ground-truth
            poses, (Q, 3) and (R, 3), both in the frame of the reference's first pose, and the
            ground-truth correspondence vector (Q,) (reference index or -1).
        methods: the methods to draw, in panel order.
        seed: the benchmark's build seed (shown in the row titles).
    """
    from deformap.plotting.matching import score_note

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    items = list(zip(results, ground_truth))
    pages = [items[i:i + tasks_per_page] for i in range(0, len(items), tasks_per_page)] or [[]]
    cols = len(methods) + 1
    written = []
    for number, page in enumerate(pages, start=1):
        rows = max(len(page), 1)
        fig = plt.figure(figsize=(3.1 * cols, 3.5 * rows + 1.3))
        parts = fig.subfigures(rows + 2, 1, height_ratios=[0.35] + [3.5] * rows + [0.9], squeeze=False)[:, 0]
        parts[0].suptitle(f"Example tasks, page {number} of {len(pages)}: the top hypothesis of each method, "
                          "then the ground truth (one task per session pair)", fontsize=11, y=0.5, va="center")
        for sub, (r, (q_gt, r_gt, gt_corr)) in zip(parts[1:-1], page):
            axes = np.ravel(sub.subplots(1, cols))
            sub.subplots_adjust(top=0.76, bottom=0.14, left=0.06, right=0.98, wspace=0.3)
            sub.suptitle(_task_title(r, seed), fontsize=9.5, x=0.01, y=0.985, ha="left", va="top", fontweight="bold")
            for ax, method in zip(axes[:-1], methods):
                entry = r["methods"].get(method, {})
                top = entry.get("top")
                if top is None:
                    ax.set_title(f"{method}: no hypothesis", fontsize=9)
                    ax.set_axis_off()
                    continue
                added = max(len(top.get("constraints", [])) - 1, 0)
                score = top.get("score")
                shown = "-" if score is None else f"{score:g}"
                _draw(ax, np.asarray(top["merged_query"]), np.asarray(top["merged_reference"]),
                      np.asarray(top["correspondences"], dtype=np.int64),
                      f"{method}: F@1 {entry['f_measure']['1']:.2f}\nscore {shown}, {added} added",
                      np.asarray(top.get("constraints", []), dtype=np.int64))
            true_links = int((np.asarray(gt_corr) >= 0).sum())
            _draw(axes[-1], q_gt, r_gt, np.asarray(gt_corr, dtype=np.int64),
                  f"ground truth\n{true_links} true correspondences")
            axes[0].set_ylabel("y [m]", fontsize=8)
            for ax in axes:
                ax.set_xlabel("x [m]", fontsize=8)
        radius = None
        for r, _ in page:
            radius = (r.get("config") or {}).get("match_radius_m", radius)
        parts[-1].legend(handles=gallery_legend_handles(), loc="upper center", ncol=5, fontsize=8.5, frameon=False)
        if radius is not None:
            parts[-1].text(0.5, 0.35, score_note(float(radius)), ha="center", va="bottom", fontsize=8, color="0.25")
        target = path if number == 1 else path.with_name(f"{path.stem}_{number}{path.suffix}")
        save_figure(fig, target, dpi=90)
        plt.close(fig)
        written.append(target)
    return written
