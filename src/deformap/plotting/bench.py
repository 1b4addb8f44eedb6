"""Benchmark figures: per-task F@1 (the paper's Figs. D and E) and a 3x3 gallery of tasks, each
drawn as one panel per method plus the ground truth (the paper's Fig. B for its three methods).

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
    for k in range(1, len(pairs)):
        if pairs[k] != pairs[k - 1]:
            ax.axvline(k - 0.5, color="0.85", lw=0.8, zorder=0)
    ax.set_xlabel("task (grouped by session pair)")
    ax.set_ylabel("F-measure of the top hypothesis")
    ax.set_ylim(-0.03, 1.22)  # headroom for the legend above the points
    ax.set_yticks([0.0, 0.2, 0.4, 0.6, 0.8, 1.0])
    ax.set_title(f'Map-matching quality per task ("{scenario} map" scenario)')
    ax.legend(loc="upper center", ncol=min(len(methods), 6), fontsize=8, frameon=False)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def _draw(ax: Any, q: np.ndarray, r: np.ndarray, corr: np.ndarray, title: str) -> None:
    ax.plot(r[:, 0], r[:, 1], color=REFERENCE_COLOUR, lw=1.0)
    ax.plot(q[:, 0], q[:, 1], color=QUERY_COLOUR, lw=1.0)
    qi = np.flatnonzero(corr >= 0)[::10]  # every 10th link keeps the panel readable
    if qi.size:
        seg_x = np.stack([q[qi, 0], r[corr[qi], 0]])
        seg_y = np.stack([q[qi, 1], r[corr[qi], 1]])
        ax.plot(seg_x, seg_y, color=LINK_COLOUR, lw=0.8, alpha=0.9)
    ax.set_title(title, fontsize=6, pad=2)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xticks([])
    ax.set_yticks([])


def pick_gallery(results: list[dict[str, Any]], count: int = 9) -> list[dict[str, Any]]:
    """One task per session pair (the first of each), up to ``count``, in manifest order."""
    seen: set[tuple[Any, Any]] = set()
    out = []
    for r in results:
        key = (r["task"].get("query_session"), r["task"].get("reference_session"))
        if key in seen:
            continue
        seen.add(key)
        out.append(r)
        if len(out) == count:
            break
    if len(out) < count:  # fewer session pairs than panels: fill with further tasks
        out += [r for r in results if r not in out][: count - len(out)]
    return out


def plot_gallery(results: list[dict[str, Any]], ground_truth: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray]],
                 path: Path, methods: Sequence[str]) -> Path:
    """3x3 tasks, each as one panel per method (its top hypothesis) and one of the ground truth.

    Args:
        results: task results, as many as ``ground_truth`` (see :func:`pick_gallery`).
        ground_truth: per task (query poses, reference poses, correspondences): the ground-truth
            poses, (Q, 3) and (R, 3), both in the frame of the reference's first pose, and the
            ground-truth correspondence vector (Q,) (reference index or -1).
        methods: the methods to draw, in panel order.
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    panels = len(methods) + 1
    cols = math.ceil(math.sqrt(panels))
    rows = math.ceil(panels / cols)
    fig = plt.figure(figsize=(12, 12 * rows / cols))
    cells = fig.subfigures(3, 3, wspace=0.02, hspace=0.02)
    for cell, r, (q_gt, r_gt, gt_corr) in zip(np.ravel(cells), results, ground_truth):
        axes = np.ravel(cell.subplots(rows, cols))
        for ax, method in zip(axes[: len(methods)], methods):
            top = r["methods"].get(method, {}).get("top")
            if top is None:
                ax.set_axis_off()
                continue
            f1 = r["methods"][method]["f_measure"]["1"]
            _draw(ax, np.asarray(top["merged_query"]), np.asarray(top["merged_reference"]),
                  np.asarray(top["correspondences"], dtype=np.int64), f"{method} F={f1:.2f}")
        _draw(axes[len(methods)], q_gt, r_gt, gt_corr, "ground truth")
        for ax in axes[panels:]:
            ax.set_axis_off()
        t = r["task"]
        cell.suptitle(f"query:{t.get('query_session')}, ref:{t.get('reference_session')}", fontsize=8, y=0.02, va="bottom")
    for cell in np.ravel(cells)[len(results):]:
        cell.set_facecolor("white")
    save_figure(fig, path, dpi=100)
    plt.close(fig)
    return path
